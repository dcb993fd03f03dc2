"""Downward-facing D'Claw-like hands of Visual Dexterity: three or four fingers of three joints.

The hand of the Visual Dexterity paper (Chen et al., 2023) is a D'Claw (ROBEL) scaled up:
identical fingers around a circular base, each with an abduction joint and two flexion joints,
driven by position servos. The gains are those of the paper's reference code: kp ≈ [2.77,
3.56, 3.56] N·m/rad, damping ≈ [0.27, 0.38, 0.38] N·m·s/rad and an effort limit of 2.6 N·m,
for [abduction, proximal flexion, distal flexion]. Link lengths, masses and ranges are our
reading of the paper's figures (a ~16 cm finger), documented in docs/tasks/visual-dexterity.md.

The model is built in the hand's own frame, as every dexrl hand: the ``palm`` site at the centre
of the base plate, its +z the palm normal, the fingers extending along +z at q = 0. A scene
mounts it upside down (:mod:`dexrl.models.visual_scene`). Finger ``f{i}`` sits at angle
``φ_i`` about the base; in its base body's frame x points radially outward and y tangentially.
``f{i}_j0`` turns about x (the finger swings sideways), ``f{i}_j1`` and ``f{i}_j2`` about −y
(positive flexion curls the tip toward the centre). The fingertip is a sphere
(``f{i}_tip_geom``), with a site ``f{i}_tip`` at its centre; soft fingertips are a scene option
(compliant contact parameters on those geoms).
"""

from __future__ import annotations

import math

import mujoco

from dexrl.models.anatomy import PALM_SITE

KP = (2.77, 3.56, 3.56)
"""Position gain of [abduction, proximal, distal] (N·m/rad), the reference code's."""
DAMPING = (0.27, 0.38, 0.38)
"""Joint damping of [abduction, proximal, distal] (N·m·s/rad), the reference code's."""
EFFORT = 2.6
"""Torque limit of every actuator (N·m), the reference code's."""
ARMATURE = 0.005
"""Reflected rotor inertia of each joint (kg·m²): servo-like, and it keeps 10 ms steps stable."""
FRICTIONLOSS = 0.02
"""Dry joint friction (N·m)."""
RANGES = ((-0.45, 0.45), (-0.6, 1.5), (-0.6, 1.7))
"""Joint ranges of [abduction, proximal, distal] (rad)."""
BASE_RADIUS = 0.05
"""Distance of each finger's base from the hand's centre (m)."""
LINKS = (0.025, 0.07, 0.07)
"""Lengths (m): base to the proximal joint, proximal link, distal link (to the tip centre)."""
TIP_RADIUS = 0.011
LINK_RADIUS = 0.01
MASSES = (0.03, 0.06, 0.045)

FINGER_ANGLES = {
    3: (90.0, 210.0, 330.0),
    4: (45.0, 135.0, 225.0, 315.0),
}
"""Finger positions about the base (degrees from the hand's +x axis)."""


def finger_names(n: int) -> tuple[str, ...]:
    return tuple(f"f{i}" for i in range(n))


def joint_names(n: int) -> tuple[str, ...]:
    return tuple(f"f{i}_j{k}" for i in range(n) for k in range(3))


def finger_base(n: int, i: int) -> tuple[float, float, float]:
    """Base position of finger ``i`` of an ``n``-finger hand, in the palm frame (m)."""
    phi = math.radians(FINGER_ANGLES[n][i])
    return (BASE_RADIUS * math.cos(phi), BASE_RADIUS * math.sin(phi), 0.0)


def build_dclaw(num_fingers: int) -> mujoco.MjSpec:
    """The hand alone (its root body is the base; no free joint), as an MjSpec."""
    if num_fingers not in FINGER_ANGLES:
        raise ValueError(f"num_fingers must be one of {sorted(FINGER_ANGLES)}, got {num_fingers}")
    spec = mujoco.MjSpec()
    spec.modelname = f"dclaw-{num_fingers}"
    spec.compiler.degree = False
    base = spec.worldbody.add_body(name="claw_base")
    base.explicitinertial = True
    base.mass, base.ipos, base.inertia = 0.5, [0, 0, -0.01], [1e-3, 1e-3, 2e-3]
    base.add_geom(
        name="claw_plate",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[BASE_RADIUS + 0.02, 0.01, 0],
        pos=[0, 0, -0.01],
        rgba=[0.25, 0.25, 0.3, 1],
    )
    base.add_site(name=PALM_SITE, pos=[0, 0, 0], size=[0.005, 0, 0])
    grey = [0.75, 0.75, 0.78, 1]
    for i, f in enumerate(finger_names(num_fingers)):
        phi = math.radians(FINGER_ANGLES[num_fingers][i])
        fb = base.add_body(
            name=f"{f}_base",
            pos=list(finger_base(num_fingers, i)),
            quat=[math.cos(phi / 2), 0, 0, math.sin(phi / 2)],
        )
        chain = [fb]
        for k, (length, mass) in enumerate(zip(LINKS, MASSES, strict=True)):
            body = chain[-1] if k == 0 else chain[-1].add_body(name=f"{f}_link{k}")
            if k:
                body.pos = [0, 0, LINKS[k - 1]]
                chain.append(body)
            body.explicitinertial = True
            body.mass, body.ipos = mass, [0, 0, length / 2]
            i_t = mass * (length**2 / 12 + LINK_RADIUS**2 / 4)
            body.inertia = [i_t, i_t, mass * LINK_RADIUS**2 / 2]
            body.add_joint(
                name=f"{f}_j{k}",
                type=mujoco.mjtJoint.mjJNT_HINGE,
                axis=[1, 0, 0] if k == 0 else [0, -1, 0],
                range=list(RANGES[k]),
                damping=DAMPING[k],
                armature=ARMATURE,
                frictionloss=FRICTIONLOSS,
            )
            tip = k == 2
            body.add_geom(
                name=f"{f}_link{k}_geom",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[0, 0, 0, 0, 0, length - (TIP_RADIUS if tip else 0)],
                size=[LINK_RADIUS, 0, 0],
                rgba=grey,
            )
            if tip:
                body.add_geom(
                    name=f"{f}_tip_geom",
                    type=mujoco.mjtGeom.mjGEOM_SPHERE,
                    size=[TIP_RADIUS, 0, 0],
                    pos=[0, 0, length],
                    rgba=[0.9, 0.5, 0.2, 1],
                )
                body.add_site(name=f"{f}_tip", pos=[0, 0, length], size=[0.004, 0, 0])
    # the fingers' links never touch one another or the base plate's own parent
    for f in finger_names(num_fingers):
        spec.add_exclude(bodyname1="claw_base", bodyname2=f"{f}_base")
        spec.add_exclude(bodyname1="claw_base", bodyname2=f"{f}_link1")
    for j, name in enumerate(joint_names(num_fingers)):
        k = j % 3
        spec.add_actuator(
            name=f"{name}_act",
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            biastype=mujoco.mjtBias.mjBIAS_AFFINE,
            gainprm=[KP[k]] + [0] * 9,
            biasprm=[0, -KP[k], 0] + [0] * 7,
            ctrllimited=True,
            ctrlrange=list(RANGES[k]),
            forcelimited=True,
            forcerange=[-EFFORT, EFFORT],
        )
    return spec


def hand_spec(num_fingers: int):
    """The HandSpec of the ``num_fingers``-finger hand (``three-finger``, ``four-finger``)."""
    from dexrl.models.hands import HandSpec  # the registry module imports this one

    fingers = finger_names(num_fingers)
    joints = joint_names(num_fingers)
    return HandSpec(
        name=f"{'three' if num_fingers == 3 else 'four'}-finger",
        source="procedural",
        fingers=fingers,
        joints=joints,
        finger_joints={f: tuple(f"{f}_j{k}" for k in range(3)) for f in fingers},
        actuators=tuple(f"{j}_act" for j in joints),
        doa_per_finger={f: 3 for f in fingers},
        couplings=(),
        fingertips={f: f"{f}_tip" for f in fingers},
        joint_limits={j: RANGES[i % 3] for i, j in enumerate(joints)},
        palm_site=PALM_SITE,
        finger_bases={f: finger_base(num_fingers, i) for i, f in enumerate(fingers)},
        palm_extent=(2 * (BASE_RADIUS + 0.02), 2 * (BASE_RADIUS + 0.02)),
        builder=lambda: build_dclaw(num_fingers),
    )
