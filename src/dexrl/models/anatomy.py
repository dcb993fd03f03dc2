"""Names shared by every hand, and the catalogue of Shadow's finger joints.

Every hand has the fingers of :data:`FINGERS` (or some of them); an actuator that belongs to
no single finger counts for the :data:`PALM` group. The palm frame, shared by every hand, is a
site named :data:`PALM_SITE` with axes x = transverse (little → thumb), y = longitudinal
(wrist → fingers), z = palm normal (out of the palm). Scenes place hands by this site.

:data:`JOINTS` and :data:`FINGER_JOINTS` list the finger joints of the Menagerie Shadow hand
(names without Menagerie's ``rh_`` prefix), from which DoA tables (:mod:`dexrl.models.doa`)
choose and procedural hands (:mod:`dexrl.models.procedural`) are built.
"""

from __future__ import annotations

from dataclasses import dataclass

FINGERS = ("thumb", "index", "middle", "ring", "little")
PALM = "palm"
PALM_SITE = "palm"

# ---------------------------------------------------------------------------------------------
# The catalogue of Shadow's finger joints (names without Menagerie's "rh_" prefix).
# Values are copied from menagerie/shadow_hand/right_hand.xml; Shadow's body frames have
# x = transverse, z = along the finger, -y = palm normal.
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Joint:
    axis: tuple[float, float, float]
    range: tuple[float, float]
    kp: float = 1.0
    force: float = 1.0


_KNUCKLE = dict(axis=(0, -1, 0), range=(-0.349066, 0.349066))
_PROXIMAL = dict(axis=(1, 0, 0), range=(-0.261799, 1.5708))
_MIDDLE_DISTAL = dict(axis=(1, 0, 0), range=(0.0, 1.5708), kp=0.5)

JOINTS: dict[str, _Joint] = {
    "THJ5": _Joint(axis=(0, 0, -1), range=(-1.0472, 1.0472), kp=0.4, force=3.0),
    "THJ4": _Joint(axis=(1, 0, 0), range=(0.0, 1.22173), force=2.0),
    "THJ3": _Joint(axis=(1, 0, 0), range=(-0.20944, 0.20944), kp=0.5),
    "THJ2": _Joint(axis=(0, -1, 0), range=(-0.698132, 0.698132), kp=1.5),
    "THJ1": _Joint(axis=(1, 0, 0), range=(-0.261799, 1.5708)),
    "LFJ5": _Joint(axis=(0.573576, 0, 0.819152), range=(0.0, 0.785398)),
}
for _p in ("FF", "MF", "RF", "LF"):
    _k = dict(_KNUCKLE)
    if _p in ("RF", "LF"):
        _k["axis"] = (0, 1, 0)
    JOINTS[f"{_p}J4"] = _Joint(**_k)
    JOINTS[f"{_p}J3"] = _Joint(**_PROXIMAL)
    JOINTS[f"{_p}J2"] = _Joint(**_MIDDLE_DISTAL)
    JOINTS[f"{_p}J1"] = _Joint(**_MIDDLE_DISTAL)

FINGER_JOINTS: dict[str, tuple[str, ...]] = {
    "thumb": ("THJ5", "THJ4", "THJ3", "THJ2", "THJ1"),
    "index": ("FFJ4", "FFJ3", "FFJ2", "FFJ1"),
    "middle": ("MFJ4", "MFJ3", "MFJ2", "MFJ1"),
    "ring": ("RFJ4", "RFJ3", "RFJ2", "RFJ1"),
    "little": ("LFJ5", "LFJ4", "LFJ3", "LFJ2", "LFJ1"),
}
