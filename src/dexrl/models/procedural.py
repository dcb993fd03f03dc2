"""The procedural hand builder: a DoA table built into a ``mujoco.MjSpec``.

Procedural hands copy the kinematics of the Menagerie Shadow hand
(``menagerie/shadow_hand/right_hand.xml``: link offsets, joint axes and ranges, masses,
actuator gains), with capsule links in place of its meshes and without its wrist. A DoA table
(:mod:`dexrl.models.doa`) chooses which of Shadow's joints exist (the others are rigid) and
which actuator drives which joints. One actuator driving several joints is a *coupling*: the
first joint of the group is the driver (the position actuator acts on it) and every other
joint follows it through a MuJoCo joint equality ``q_follower = coef * q_driver``
(docs/tasks/reorient.md §1; of MuJoCo's two ways to couple joints, joint equalities and fixed
tendons, an equality makes "a coupled joint follows its driver" exact).

The palm body carries the shared ``palm`` site (:data:`~dexrl.models.anatomy.PALM_SITE`), by
which scenes place the hand. :func:`palm_frame_bases` and :data:`PALM_EXTENT` give the finger
bases and palm size in that site's frame, for the hand's
:class:`~dexrl.models.hands.HandSpec`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import mujoco

from dexrl.models.anatomy import JOINTS, PALM_SITE
from dexrl.models.doa import DoATable, HandTableError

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


PALM_EXTENT = (0.084, 0.098)
"""(width, length) of the procedural palm (m), in the palm frame."""


def palm_frame_bases() -> dict[str, tuple[float, float, float]]:
    """Finger → base position (m) in the palm frame, for every finger of the procedural hand."""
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
    return bases
