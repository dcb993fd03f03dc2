"""The HiFun scene (docs/tasks/hifun.md): a Franka FR3 on a table with a Sharpa Wave right hand
on its flange, and one functional fixture per task in front of it.

The hand points down with its palm facing the fixture (world +x): its frame has z along the
fingers, x out of the palm and y toward the thumb, so that in the working pose hand z = world
−z, hand x = world +x and the thumb is on the world −y side. The end-effector frame of the
coordination policy is the ``grip`` site, in front of the palm where a closed hand holds
things, so that a rotation about its z axis turns a held knob about its own axis.

Fixtures (each a mocap body, so that a reset can move it, with one moving part on a joint):

- ``trigger-press``: a tool housing with a spring-loaded trigger on a slide joint, pressed
  along +x by the index and middle fingers; success past ``trigger_depth``.
- ``unscrew``: a chuck (a cylinder lying along y, held by a post) on a hinge with friction,
  wrapped by the fingers and turned about its own axis by the arm; success past
  ``unscrew_angle``.
- ``slot-retrieve``: a T-handle whose thin blade sits in a narrow slot, on a vertical slide
  joint with friction, hooked by the curled fingers and pulled up by the arm; success past
  ``retrieve_height``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from dexrl.models.grasp_scene import load_spec

TASKS = ("trigger-press", "unscrew", "slot-retrieve")
ARM_JOINTS = tuple(f"fr3_joint{i}" for i in range(1, 8))
HAND_PREFIX = "hand/"
GRIP_SITE = "hand/grip_site"
FIXTURE_BODY = "fixture"
PART_JOINT = "part_joint"
"""The fixture's moving part: trigger slide (m), knob hinge (rad) or handle slide (m)."""
FINGERTIPS = ("thumb", "index", "middle", "ring", "pinky")

GRIP_IN_HAND = (0.045, 0.0, 0.12)
"""The grip site in the hand frame (m): ~3 cm in front of the palm, at the proximal phalanges."""


@dataclass(frozen=True)
class HiFunSceneConfig:
    """Geometry and physics of the fixtures (m, rad, N·m)."""

    table_height: float = 0.0
    fixture_pos: tuple[float, float] = (0.55, 0.0)
    """Nominal fixture position on the table (x, y), in front of the arm's base."""
    trigger_stiffness: float = 30.0
    """N/m of the trigger's return spring."""
    trigger_depth: float = 0.008
    knob_radius: float = 0.016
    knob_friction: float = 0.05
    """Friction loss of the knob's hinge (N·m); the re-tightened chuck multiplies it."""
    unscrew_angle: float = 1.0
    handle_friction: float = 2.0
    """Friction loss of the handle's slide (N): more than its weight, so that it stays put."""
    retrieve_height: float = 0.12
    timestep: float = 0.002

    def __post_init__(self) -> None:
        for name in ("trigger_stiffness", "trigger_depth", "knob_radius", "knob_friction",
                     "unscrew_angle", "handle_friction", "retrieve_height", "timestep"):  # fmt: skip
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"HiFunSceneConfig.{name} must be a finite number > 0, got {v}")


def arm_with_hand(timestep: float = 0.002) -> mujoco.MjSpec:
    """The FR3 with the Sharpa Wave right hand on its flange (prefix ``hand/``), a ``grip``
    site and a touch sensor per fingertip, gravity-compensated; the hand's physics options
    are the scene's. (Call it before adding the fixture: every body it holds is
    compensated.)"""
    arm, hand = load_spec("franka_fr3"), load_spec("sharpa_wave")
    for spec in (arm, hand):
        spec.option.timestep = timestep
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = 10.0
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    root = hand.worldbody.first_body()
    root.add_site(name="grip_site", pos=list(GRIP_IN_HAND), size=[0.006, 0, 0],
                  rgba=[1, 0.5, 0, 0.5], group=4)  # fmt: skip
    hand.stat = arm.stat
    hand.visual = arm.visual
    for key in list(arm.keys):
        arm.delete(key)
    arm.attach(hand, site=arm.site("attachment_site"), prefix=HAND_PREFIX)
    # gravity compensation of the arm and the hand, as the FR3's controller does: without it
    # the position servos sag ~5 mm under the hand's 1.4 kg and the grip never reaches its target
    for body in arm.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    for f in FINGERTIPS:
        site = arm.site(f"{HAND_PREFIX}right_{f}_fingertip")
        site.size = [0.012, 0, 0]
        site.type = mujoco.mjtGeom.mjGEOM_SPHERE
        arm.add_sensor(name=f"touch_{f}", type=mujoco.mjtSensor.mjSENS_TOUCH,
                       objtype=mujoco.mjtObj.mjOBJ_SITE, objname=site.name)  # fmt: skip
    return arm


def _fixture(spec: mujoco.MjSpec, task: str, cfg: HiFunSceneConfig) -> None:
    """The fixture of ``task``: a mocap body at the table (its pose re-drawn at reset) with one
    moving part on :data:`PART_JOINT`, and a ``grip_target`` site where the grip site goes."""
    x, y = cfg.fixture_pos
    z0 = cfg.table_height
    base = spec.worldbody.add_body(name=FIXTURE_BODY, pos=[x, y, z0], mocap=True)
    box = mujoco.mjtGeom.mjGEOM_BOX
    grey, red = [0.6, 0.6, 0.65, 1], [0.8, 0.2, 0.2, 1]
    if task == "trigger-press":
        # a tool housing 10 cm tall on the table; the trigger sticks out toward −x at 16 cm
        base.add_geom(type=box, size=[0.04, 0.03, 0.11], pos=[0.04, 0, 0.11], rgba=grey)
        part = base.add_body(name="part", pos=[-0.0, 0.0, 0.17])
        part.add_joint(name=PART_JOINT, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0],
                       range=[0, 0.02], stiffness=cfg.trigger_stiffness, damping=0.5,
                       springref=0.0)  # fmt: skip
        part.add_geom(type=box, size=[0.012, 0.02, 0.008], pos=[-0.012, 0, 0], rgba=red,
                      mass=0.02)  # fmt: skip
        base.add_site(name="grip_target", pos=[-0.035, 0.0, 0.21], size=[0.005, 0, 0],
                      rgba=[0, 1, 0, 0.5], group=4)  # fmt: skip
    elif task == "unscrew":
        # a chuck lying along y (pinky side, +y, on a post), turned about its own axis
        r = cfg.knob_radius
        base.add_geom(type=box, size=[0.03, 0.015, 0.07], pos=[0, 0.065, 0.07], rgba=grey)
        part = base.add_body(name="part", pos=[0, 0.0, 0.12])
        part.add_joint(name=PART_JOINT, type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0],
                       frictionloss=cfg.knob_friction, damping=0.01, armature=1e-4)  # fmt: skip
        part.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, 0.05],
                      pos=[0, 0, 0], quat=[0.7071068, 0.7071068, 0, 0], rgba=red,
                      mass=0.05)  # fmt: skip
        # a white stripe along the chuck, so that its turn shows
        part.add_geom(type=box, size=[0.002, 0.045, 0.002], pos=[0, 0, r], rgba=[1, 1, 1, 1],
                      mass=0.001, contype=0, conaffinity=0)  # fmt: skip
        base.add_site(name="grip_target", pos=[-0.03, 0.0, 0.13], size=[0.005, 0, 0],
                      rgba=[0, 1, 0, 0.5], group=4)  # fmt: skip
    elif task == "slot-retrieve":
        # a block with a 6 mm slot along y; the handle's blade stands in it
        for side in (-1, 1):
            base.add_geom(type=box, size=[0.02, 0.04, 0.04], pos=[side * 0.023, 0, 0.04],
                          rgba=grey)  # fmt: skip
        base.add_geom(type=box, size=[0.045, 0.04, 0.005], pos=[0, 0, 0.005], rgba=grey)
        part = base.add_body(name="part", pos=[0, 0, 0.01])
        part.add_joint(name=PART_JOINT, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1],
                       range=[0, 0.2], frictionloss=cfg.handle_friction, damping=1.0)  # fmt: skip
        part.add_geom(type=box, size=[0.002, 0.025, 0.07], pos=[0, 0, 0.07], rgba=red,
                      mass=0.03)  # fmt: skip
        # the T-bar on top, along y, that the fingers hook under
        part.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[0.007, 0.03],
                      pos=[0, 0, 0.15], quat=[0.7071068, 0.7071068, 0, 0], rgba=red,
                      mass=0.02)  # fmt: skip
        base.add_site(name="grip_target", pos=[-0.03, 0.0, 0.175], size=[0.005, 0, 0],
                      rgba=[0, 1, 0, 0.5], group=4)  # fmt: skip
    else:
        raise ValueError(f"unknown HiFun task '{task}'; valid: {', '.join(TASKS)}")


def hifun_scene(task: str, cfg: HiFunSceneConfig | None = None) -> mujoco.MjSpec:
    """The scene of ``task``: table, FR3 + Sharpa Wave, the task's fixture."""
    cfg = cfg or HiFunSceneConfig()
    if task not in TASKS:
        raise ValueError(f"unknown HiFun task '{task}'; valid: {', '.join(TASKS)}")
    spec = arm_with_hand(cfg.timestep)
    spec.modelname = f"hifun_{task}"
    wb = spec.worldbody
    wb.add_light(pos=[0.5, 0.0, 1.5], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    wb.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.6, 0.6, 0.02],
                pos=[0.4, 0.0, cfg.table_height - 0.02], rgba=[0.55, 0.5, 0.45, 1])  # fmt: skip
    _fixture(spec, task, cfg)
    return spec


def working_rotation() -> np.ndarray:
    """The hand's rotation in the working pose (columns: hand x, y, z in world): palm facing
    +x, fingers down, thumb toward −y."""
    return np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
