"""Hands, chosen by name: procedural hands built from a DoA table, and Menagerie hands.

A hand is described by a :class:`HandSpec` (fingers, joints, actuators, couplings, fingertip
sites, palm frame, DoA per finger, joint limits) and built into a fresh ``mujoco.MjSpec`` by
:meth:`HandSpec.mjspec`.

Procedural hands copy the kinematics of the Menagerie Shadow hand
(``menagerie/shadow_hand/right_hand.xml``: link offsets, joint axes and ranges, masses,
actuator gains), with capsule links in place of its meshes and without its wrist. A DoA table
chooses which of Shadow's joints exist (the others are rigid) and which actuator drives which
joints. One actuator driving several joints is a *coupling*: the first joint of the group is
the driver (the position actuator acts on it) and every other joint follows it through a
MuJoCo joint equality ``q_follower = coef * q_driver`` (SPEC.md §1 allows joint equalities
or fixed tendons; an equality makes "a coupled joint follows its driver" exact).

The palm frame, shared by every hand, is a site named ``palm`` with axes
x = transverse (little → thumb), y = longitudinal (wrist → fingers), z = palm normal (out of
the palm). Scenes place hands by this site.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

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

# ---------------------------------------------------------------------------------------------
# DoA tables
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Actuation:
    """One actuator: it drives ``joints[0]``; ``joints[i]`` follows as ``coefs[i] * joints[0]``."""

    joints: tuple[str, ...]
    coefs: tuple[float, ...]
    group: str
    """The finger (or ``palm``) whose DoA this actuator counts for."""

    @property
    def name(self) -> str:
        return f"A_{self.joints[0]}"


@dataclass(frozen=True)
class DoATable:
    """Which joints a procedural hand has, and how its actuators drive them."""

    name: str
    fingers: dict[str, tuple[str, ...]]
    actuators: tuple[Actuation, ...]

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(j for f in self.fingers.values() for j in f)

    def doa(self) -> dict[str, int]:
        out = {f: 0 for f in self.fingers}
        for a in self.actuators:
            out[a.group] = out.get(a.group, 0) + 1
        return out


class HandTableError(ValueError):
    """A DoA table that cannot be built (the message names the fault)."""


def _parse_actuator(raw: Any, group: str) -> Actuation:
    if isinstance(raw, str):
        raw = [raw]
    if isinstance(raw, Mapping):
        joints = raw.get("joints")
        coefs = raw.get("coefs")
    else:
        joints, coefs = raw, None
    if not isinstance(joints, Sequence) or isinstance(joints, str) or not joints:
        raise HandTableError(
            f"actuator {raw!r} in '{group}' must be a non-empty list of joint names "
            "or a mapping {joints: [...], coefs: [...]}"
        )
    joints = tuple(str(j) for j in joints)
    if coefs is None:
        coefs = (1.0,) * len(joints)
    coefs = tuple(float(c) for c in coefs)
    if len(coefs) != len(joints):
        raise HandTableError(
            f"actuator {list(joints)} in '{group}' has {len(coefs)} coefs for {len(joints)} joints"
        )
    if coefs[0] != 1.0:
        raise HandTableError(
            f"actuator {list(joints)} in '{group}': the driver's coef must be 1, got {coefs[0]}"
        )
    if any(c == 0 for c in coefs):
        raise HandTableError(f"actuator {list(joints)} in '{group}' has a zero coef")
    return Actuation(joints=joints, coefs=coefs, group=group)


def parse_table(data: Mapping[str, Any]) -> DoATable:
    """Validate a DoA table given as a mapping (e.g. loaded from YAML) and return it.

    Format::

        name: my-hand
        fingers:
          thumb: {joints: [THJ5, THJ4, THJ2, THJ1], actuators: [[THJ5], [THJ4], [THJ2, THJ1]]}
          index: {joints: [FFJ4, FFJ3, FFJ2, FFJ1], actuators: [[FFJ4], [FFJ3], [FFJ2, FFJ1]]}
        palm: {actuators: [{joints: [FFJ4, RFJ4], coefs: [1, 1]}]}

    An actuator lists the joints it drives; the first is the driver, the others follow it
    (``coefs`` default to 1). Refused, with the fault named: an unknown finger or joint, a
    joint listed twice, a joint coupled twice, a joint that no actuator drives, a finger with
    no actuation.
    """
    if not isinstance(data, Mapping):
        raise HandTableError(f"a DoA table must be a mapping, got {type(data).__name__}")
    unknown_keys = set(data) - {"name", "fingers", "palm"}
    if unknown_keys:
        raise HandTableError(
            f"unknown key(s) {sorted(unknown_keys)} in DoA table; allowed: name, fingers, palm"
        )
    name = str(data.get("name", "custom"))
    fingers_raw = data.get("fingers")
    if not isinstance(fingers_raw, Mapping) or not fingers_raw:
        raise HandTableError(f"DoA table '{name}' needs a non-empty 'fingers' mapping")
    fingers: dict[str, tuple[str, ...]] = {}
    actuators: list[Actuation] = []
    owner: dict[str, str] = {}
    for finger in FINGERS:  # canonical order, whatever the file's order
        if finger not in fingers_raw:
            continue
        entry = fingers_raw[finger] or {}
        joints = tuple(str(j) for j in entry.get("joints", ()))
        if not joints:
            raise HandTableError(f"finger '{finger}' lists no joints")
        for j in joints:
            if j not in FINGER_JOINTS[finger]:
                raise HandTableError(
                    f"unknown joint '{j}' for finger '{finger}'; valid: {list(FINGER_JOINTS[finger])}"
                )
            if j in owner:
                raise HandTableError(f"joint '{j}' is listed twice")
            owner[j] = finger
        # keep Shadow's proximal-to-distal order
        fingers[finger] = tuple(j for j in FINGER_JOINTS[finger] if j in joints)
        for raw in entry.get("actuators", ()):
            actuators.append(_parse_actuator(raw, finger))
    bad_fingers = sorted(set(fingers_raw) - set(FINGERS))
    if bad_fingers:
        raise HandTableError(f"unknown finger(s) {bad_fingers}; valid: {list(FINGERS)}")
    for raw in (data.get("palm") or {}).get("actuators", ()):
        actuators.append(_parse_actuator(raw, PALM))

    driven: dict[str, str] = {}
    for a in actuators:
        for j in a.joints:
            if j not in owner:
                raise HandTableError(
                    f"actuator {list(a.joints)} in '{a.group}' names unknown joint '{j}'; "
                    f"joints of this hand: {list(owner)}"
                )
            if j in driven:
                raise HandTableError(
                    f"joint '{j}' is coupled twice: in actuator {driven[j]} and {list(a.joints)}"
                )
            driven[j] = str(list(a.joints))
    for finger, joints in fingers.items():
        if not any(a.group == finger for a in actuators):
            raise HandTableError(f"finger '{finger}' has no actuation (no actuator listed)")
        for j in joints:
            if j not in driven:
                raise HandTableError(f"joint '{j}' of finger '{finger}' is driven by no actuator")
    # order actuators as their drivers appear in the hand
    order = {j: i for i, j in enumerate(j for f in fingers.values() for j in f)}
    actuators.sort(key=lambda a: order[a.joints[0]])
    return DoATable(name=name, fingers=fingers, actuators=tuple(actuators))


def load_table(path: str | os.PathLike[str]) -> DoATable:
    """Read and validate a DoA table from a YAML file (see :func:`parse_table`)."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise HandTableError(f"DoA table file '{p}' does not exist")
    with p.open() as fh:
        return parse_table(yaml.safe_load(fh))


def _same(*joints: str) -> list[str]:
    return list(joints)


PRESET_TABLES: dict[str, dict[str, Any]] = {
    # SPEC.md §1: 22 joints, 18 actuated; thumb 5; index, middle, ring 3 (J1+J2 coupled);
    # little 3 + palm/metacarpal 1.
    "shadow-like": {
        "name": "shadow-like",
        "fingers": {
            "thumb": {
                "joints": list(FINGER_JOINTS["thumb"]),
                "actuators": [["THJ5"], ["THJ4"], ["THJ3"], ["THJ2"], ["THJ1"]],
            },
            **{
                f: {
                    "joints": list(FINGER_JOINTS[f]),
                    "actuators": [[f"{p}J4"], [f"{p}J3"], [f"{p}J2", f"{p}J1"]],
                }
                for f, p in (("index", "FF"), ("middle", "MF"), ("ring", "RF"))
            },
            "little": {
                "joints": list(FINGER_JOINTS["little"]),
                "actuators": [["LFJ4"], ["LFJ3"], ["LFJ2", "LFJ1"]],
            },
        },
        "palm": {"actuators": [["LFJ5"]]},
    },
    # 20 joints (4 per finger), 13 actuated: thumb 3, index 3, middle 3, ring 2, little 2.
    "bice-like": {
        "name": "bice-like",
        "fingers": {
            "thumb": {
                "joints": ["THJ5", "THJ4", "THJ2", "THJ1"],
                "actuators": [["THJ5"], ["THJ4"], ["THJ2", "THJ1"]],
            },
            **{
                f: {
                    "joints": [f"{p}J4", f"{p}J3", f"{p}J2", f"{p}J1"],
                    "actuators": [[f"{p}J4"], [f"{p}J3"], [f"{p}J2", f"{p}J1"]],
                }
                for f, p in (("index", "FF"), ("middle", "MF"))
            },
            **{
                f: {
                    "joints": [f"{p}J4", f"{p}J3", f"{p}J2", f"{p}J1"],
                    "actuators": [[f"{p}J4"], [f"{p}J3", f"{p}J2", f"{p}J1"]],
                }
                for f, p in (("ring", "RF"), ("little", "LF"))
            },
        },
    },
    # 20 joints, 9 actuated: thumb 2, index 2, middle 2, ring 1, little 1, palm spread 1.
    # No opposable thumb: THJ5 (Shadow's opposition rotation) is rigid.
    "svh-like": {
        "name": "svh-like",
        "fingers": {
            "thumb": {
                "joints": ["THJ4", "THJ3", "THJ2", "THJ1"],
                "actuators": [
                    ["THJ4"],
                    {"joints": ["THJ1", "THJ2", "THJ3"], "coefs": [1.0, 0.4, 0.1]},
                ],
            },
            "index": {
                "joints": ["FFJ4", "FFJ3", "FFJ2", "FFJ1"],
                "actuators": [["FFJ3"], ["FFJ2", "FFJ1"]],
            },
            "middle": {
                "joints": ["MFJ3", "MFJ2", "MFJ1"],
                "actuators": [["MFJ3"], ["MFJ2", "MFJ1"]],
            },
            "ring": {
                "joints": ["RFJ4", "RFJ3", "RFJ2", "RFJ1"],
                "actuators": [["RFJ3", "RFJ2", "RFJ1"]],
            },
            "little": {
                "joints": ["LFJ5", "LFJ4", "LFJ3", "LFJ2", "LFJ1"],
                "actuators": [["LFJ3", "LFJ2", "LFJ1"]],
            },
        },
        "palm": {
            "actuators": [
                {"joints": ["FFJ4", "RFJ4", "LFJ4", "LFJ5"], "coefs": [1.0, 1.0, 1.0, 1.0]}
            ]
        },
    },
}

# ---------------------------------------------------------------------------------------------
# HandSpec
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HandSpec:
    """What a learner and a task need to know of a hand; names are those of the built model."""

    name: str
    source: str
    """``procedural`` or ``menagerie``."""
    fingers: tuple[str, ...]
    joints: tuple[str, ...]
    """Every hinge joint of the hand (wrist joints included for Menagerie hands)."""
    finger_joints: dict[str, tuple[str, ...]]
    actuators: tuple[str, ...]
    doa_per_finger: dict[str, int]
    """Actuators counted per finger; a palm DoA (e.g. Shadow's LFJ5) under ``palm``."""
    couplings: tuple[tuple[str, str, float], ...]
    """(follower, driver, coef): the follower joint or tendon member moves with the driver."""
    fingertips: dict[str, str]
    """Finger → site at its tip."""
    joint_limits: dict[str, tuple[float, float]]
    palm_site: str = PALM_SITE
    finger_bases: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """Finger → base position in the palm frame (m), for the target-position rule."""
    palm_extent: tuple[float, float] = (0.09, 0.09)
    """(width, length) of the palm (m), in the palm frame."""
    builder: Callable[[], mujoco.MjSpec] | None = field(default=None, repr=False, compare=False)

    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def doa(self) -> int:
        return len(self.actuators)

    def mjspec(self) -> mujoco.MjSpec:
        """A fresh MjSpec of this hand alone (root body = the hand)."""
        if self.builder is None:
            raise RuntimeError(f"hand '{self.name}' has no builder")
        return self.builder()


# ---------------------------------------------------------------------------------------------
# Procedural builder
# ---------------------------------------------------------------------------------------------

# Link tables from Shadow: body → (parent, pos, quat, joint, inertial (mass, ipos, diag))
_FINGER_BASES = {
    "index": (0.033, 0.0, 0.095),
    "middle": (0.011, 0.0, 0.099),
    "ring": (-0.011, 0.0, 0.095),
}
_LF_METACARPAL = (-0.033, 0.0, 0.02071)
_LF_KNUCKLE_OFFSET = (0.0, 0.0, 0.06579)
_TH_BASE = (0.034, -0.00858, 0.029)
_TH_QUAT = (0.92388, 0.0, 0.382683, 0.0)
_PALM_CENTRE = (0.0, -0.012, 0.05)
# palm frame (x transverse, y longitudinal, z palm normal) in Shadow's palm frame
# (z longitudinal, -y palm normal): a +90 degree rotation about x.
_PALM_QUAT = (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)
_R = 0.009  # finger capsule radius (Shadow's collision capsules)


def _inertial(body: mujoco.MjsBody, mass: float, ipos: Sequence[float], diag: Sequence[float]):
    body.explicitinertial = True
    body.mass = mass
    body.ipos = list(ipos)
    body.inertia = list(diag)


def _add_joint(body: mujoco.MjsBody, name: str, present: set[str]) -> None:
    if name not in present:
        return
    j = JOINTS[name]
    body.add_joint(
        name=name,
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=list(j.axis),
        range=list(j.range),
        damping=0.05,
        armature=0.0002,
        frictionloss=0.01,
    )


def _capsule(body: mujoco.MjsBody, half: float, z: float, name: str = "", r: float = _R):
    return body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[r, half, 0],
        pos=[0, 0, z],
        rgba=[0.75, 0.75, 0.78, 1],
    )


def _finger_chain(parent: mujoco.MjsBody, finger: str, prefix: str, present: set[str]):
    """Knuckle → proximal → middle → distal of Shadow's index/middle/ring/little."""
    knuckle = parent.add_body(name=f"{finger}_knuckle")
    if finger == "little":
        knuckle.pos = list(_LF_KNUCKLE_OFFSET)
    else:
        knuckle.pos = list(_FINGER_BASES[finger])
    _inertial(knuckle, 0.008, (0, 0, 0), (3.2e-7, 2.6e-7, 2.6e-7))
    _add_joint(knuckle, f"{prefix}J4", present)
    knuckle.add_geom(
        name=f"{finger}_knuckle_geom",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[_R, _R, 0],
        quat=[1, 0, 1, 0],
        rgba=[0.5, 0.5, 0.55, 1],
    )
    prox = knuckle.add_body(name=f"{finger}_proximal")
    _inertial(prox, 0.03, (0, 0, 0.0225), (1e-5, 9.8e-6, 1.8e-6))
    _add_joint(prox, f"{prefix}J3", present)
    _capsule(prox, 0.02, 0.025)
    mid = prox.add_body(name=f"{finger}_middle", pos=[0, 0, 0.045])
    _inertial(mid, 0.017, (0, 0, 0.0125), (2.7e-6, 2.6e-6, 8.7e-7))
    _add_joint(mid, f"{prefix}J2", present)
    _capsule(mid, 0.0125, 0.0125)
    dist = mid.add_body(name=f"{finger}_distal", pos=[0, 0, 0.025])
    _inertial(dist, 0.013, (0, 0, 0.013), (1.28e-6, 1.12e-6, 5.3e-7))
    _add_joint(dist, f"{prefix}J1", present)
    _capsule(dist, 0.008, 0.012, name=f"{finger}_tip_geom", r=0.0085)
    dist.add_site(name=f"{finger}_tip", pos=[0, 0, 0.026], size=[0.004, 0, 0])
    return knuckle, prox


def build_procedural(table: DoATable) -> mujoco.MjSpec:
    """Build a hand from a DoA table; see the module doc string."""
    spec = mujoco.MjSpec()
    spec.modelname = table.name
    spec.compiler.degree = False  # Shadow's values are radians
    present = set(table.joints)
    palm = spec.worldbody.add_body(name="palm_body")
    _inertial(palm, 0.3, (0, 0, 0.035), (3e-4, 3e-4, 1e-4))
    # Shadow's palm collision boxes (the two main plates and the thumb-side block)
    for size, pos in (
        ((0.031, 0.0035, 0.049), (0.011, 0.0085, 0.038)),
        ((0.018, 0.0085, 0.049), (-0.002, -0.0035, 0.038)),
        ((0.013, 0.0085, 0.005), (0.029, -0.0035, 0.082)),
        ((0.0105, 0.0135, 0.012), (0.0315, -0.0085, 0.001)),
        ((0.01, 0.012, 0.02), (-0.03, 0.0, 0.009)),
    ):
        palm.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=list(size),
            pos=list(pos),
            rgba=[0.2, 0.2, 0.25, 1],
        )
    palm.add_site(name=PALM_SITE, pos=list(_PALM_CENTRE), quat=list(_PALM_QUAT), size=[0.005, 0, 0])
    first_links: list[str] = []
    for finger, prefix in (("index", "FF"), ("middle", "MF"), ("ring", "RF")):
        if finger in table.fingers:
            k, p = _finger_chain(palm, finger, prefix, present)
            first_links += [k.name, p.name]
    if "little" in table.fingers:
        meta = palm.add_body(name="little_metacarpal", pos=list(_LF_METACARPAL))
        _inertial(meta, 0.03, (0, 0, 0.04), (1.638e-5, 1.45e-5, 4.272e-6))
        _add_joint(meta, "LFJ5", present)
        meta.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.011, 0.012, 0.025],
            pos=[0.002, 0, 0.033],
            rgba=[0.2, 0.2, 0.25, 1],
        )
        k, p = _finger_chain(meta, "little", "LF", present)
        first_links += [meta.name, k.name, p.name]
    if "thumb" in table.fingers:
        base = palm.add_body(name="thumb_base", pos=list(_TH_BASE), quat=list(_TH_QUAT))
        _inertial(base, 0.01, (0, 0, 0), (1.6e-7, 1.6e-7, 1.6e-7))
        _add_joint(base, "THJ5", present)
        base.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.013, 0, 0], rgba=[0.5, 0.5, 0.55, 1]
        )
        prox = base.add_body(name="thumb_proximal")
        _inertial(prox, 0.04, (0, 0, 0.019), (1.36e-5, 1.36e-5, 3.13e-6))
        _add_joint(prox, "THJ4", present)
        _capsule(prox, 0.009, 0.02, r=0.0105)
        hub = prox.add_body(name="thumb_hub", pos=[0, 0, 0.038])
        _inertial(hub, 0.005, (0, 0, 0), (1e-6, 1e-6, 3e-7))
        _add_joint(hub, "THJ3", present)
        hub.add_geom(
            type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.011, 0, 0], rgba=[0.5, 0.5, 0.55, 1]
        )
        mid = hub.add_body(name="thumb_middle")
        _inertial(mid, 0.02, (0, 0, 0.016), (5.1e-6, 5.1e-6, 1.21e-6))
        _add_joint(mid, "THJ2", present)
        _capsule(mid, 0.009, 0.012)
        dist = mid.add_body(name="thumb_distal", pos=[0, 0, 0.032], quat=[1, 0, 0, -1])
        _inertial(dist, 0.017, (0, 0, 0.0146), (2.38e-6, 2.28e-6, 1e-6))
        _add_joint(dist, "THJ1", present)
        _capsule(dist, 0.01, 0.014, name="thumb_tip_geom", r=0.0095)
        dist.add_site(name="thumb_tip", pos=[0, 0, 0.03], size=[0.004, 0, 0])
        first_links += [base.name, prox.name, hub.name]
        spec.add_exclude(bodyname1="thumb_proximal", bodyname2="thumb_middle")
    for b in first_links:
        spec.add_exclude(bodyname1="palm_body", bodyname2=b)
    # links that a rigid (absent) joint welds to their parent touch it at rest
    for f in ("index", "middle", "ring", "little"):
        if f in table.fingers:
            spec.add_exclude(bodyname1=f"{f}_knuckle", bodyname2=f"{f}_proximal")
    if "little" in table.fingers:
        spec.add_exclude(bodyname1="little_metacarpal", bodyname2="little_proximal")
    if "thumb" in table.fingers:
        spec.add_exclude(bodyname1="thumb_base", bodyname2="thumb_hub")

    for act in table.actuators:
        driver = act.joints[0]
        lo, hi = JOINTS[driver].range
        # the driver's range, narrowed so that every follower stays inside its own limits
        for j, c in zip(act.joints[1:], act.coefs[1:], strict=True):
            flo, fhi = sorted((JOINTS[j].range[0] / c, JOINTS[j].range[1] / c))
            lo, hi = max(lo, flo), min(hi, fhi)
        if lo >= hi:
            raise HandTableError(
                f"actuator {list(act.joints)}: no driver position keeps every follower in range"
            )
        spec.add_actuator(
            name=act.name,
            target=driver,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[JOINTS[driver].kp] + [0] * 9,
            biasprm=[0, -JOINTS[driver].kp, 0] + [0] * 7,
            ctrlrange=[lo, hi],
            ctrllimited=True,
            forcerange=[
                -JOINTS[driver].force * len(act.joints),
                JOINTS[driver].force * len(act.joints),
            ],
            forcelimited=True,
        )
        for j, c in zip(act.joints[1:], act.coefs[1:], strict=True):
            spec.add_equality(
                name=f"couple_{j}",
                type=mujoco.mjtEq.mjEQ_JOINT,
                name1=j,
                name2=driver,
                data=[0, c, 0, 0, 0] + [0] * 7,
                solref=[0.005, 1.0],
            )
    return spec


def _procedural_spec(table: DoATable) -> HandSpec:
    couplings = tuple(
        (j, a.joints[0], c) for a in table.actuators for j, c in zip(a.joints[1:], a.coefs[1:])
    )
    bases: dict[str, tuple[float, float, float]] = {}
    # finger bases in the palm frame: palm x = Shadow x, palm y = Shadow z, palm z = -Shadow y
    cx, cy, cz = _PALM_CENTRE

    def to_palm(p: Sequence[float]) -> tuple[float, float, float]:
        return (p[0] - cx, p[2] - cz, -(p[1] - cy))

    for f, p in _FINGER_BASES.items():
        bases[f] = to_palm(p)
    lf = [a + b for a, b in zip(_LF_METACARPAL, _LF_KNUCKLE_OFFSET)]
    bases["little"] = to_palm(lf)
    bases["thumb"] = to_palm(_TH_BASE)
    return HandSpec(
        name=table.name,
        source="procedural",
        fingers=tuple(table.fingers),
        joints=table.joints,
        finger_joints=dict(table.fingers),
        actuators=tuple(a.name for a in table.actuators),
        doa_per_finger=table.doa(),
        couplings=couplings,
        fingertips={f: f"{f}_tip" for f in table.fingers},
        joint_limits={j: JOINTS[j].range for j in table.joints},
        finger_bases={f: bases[f] for f in table.fingers},
        palm_extent=(0.084, 0.098),
        builder=lambda: build_procedural(table),
    )


# ---------------------------------------------------------------------------------------------
# Registry
# ---------------------------------------------------------------------------------------------

_REGISTRY: dict[str, Callable[[], HandSpec]] = {}
_CACHE: dict[str, HandSpec] = {}


class UnknownHandError(KeyError):
    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0])


def register(name: str, factory: Callable[[], HandSpec], *, overwrite: bool = False) -> None:
    """Register a hand under ``name``; ``factory`` builds its HandSpec on first use."""
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"hand '{name}' is already registered")
    _REGISTRY[name] = factory
    _CACHE.pop(name, None)


def register_table(table: DoATable | Mapping[str, Any] | str | os.PathLike[str]) -> HandSpec:
    """Register a procedural hand from a DoA table (a DoATable, a mapping or a YAML path)."""
    if isinstance(table, (str, os.PathLike)):
        table = load_table(table)
    elif not isinstance(table, DoATable):
        table = parse_table(table)
    hand = _procedural_spec(table)
    register(table.name, lambda: hand, overwrite=True)
    return hand


def names() -> list[str]:
    """Names of every registered hand."""
    from dexrl.models import menagerie  # noqa: F401  (registers the Menagerie hands)

    return list(_REGISTRY)


def get(name: str) -> HandSpec:
    """The HandSpec of a registered hand, or of a DoA table given as a ``.yaml`` path."""
    if name not in _REGISTRY and str(name).endswith((".yaml", ".yml")):
        return register_table(name)
    valid = names()
    if name not in _REGISTRY:
        raise UnknownHandError(f"unknown hand '{name}'; valid hands: {', '.join(valid)}")
    if name not in _CACHE:
        _CACHE[name] = _REGISTRY[name]()
    return _CACHE[name]


for _name, _table in PRESET_TABLES.items():
    register(_name, (lambda t=_table: _procedural_spec(parse_table(t))))


def palm_pose(spec: mujoco.MjSpec, site: str = PALM_SITE) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation matrix of ``site`` in a compiled copy of ``spec`` at q=0."""
    model = spec.copy().compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        raise ValueError(f"hand model has no site '{site}'")
    return data.site_xpos[sid].copy(), data.site_xmat[sid].reshape(3, 3).copy()
