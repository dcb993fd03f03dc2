"""The Visual Dexterity scene: a downward-facing hand over a table (or in the air), one object
body whose shape is chosen per world, a target marker and a depth camera.

Every shape of the object set (:mod:`dexrl.models.objects`) is compiled into the model as mesh
assets, and the object body carries :data:`~dexrl.models.objects.MAX_PARTS` mesh geoms
(``object_slot0`` …, :func:`dexrl.models.objects.add_object_slots`). Which
shape a world holds is a matter of per-world model fields (``geom_dataid``, the geoms' frames,
bounds and contact flags, the body's mass and inertia), written by the task through
:meth:`dexrl.sim.base.Sim.model_field` when a world is reset: one model, one batch, any mix of
objects, and no recompilation (docs/tasks/visual-dexterity.md §2). The target marker is a
mocap body with visual copies of the same geoms.

World frame: the table top is z = 0, the hand's centre is above the origin, the palm plate's
face ``hand_height`` above the table, its palm normal (the hand frame's +z) pointing down.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco

from dexrl.models import objects as objects_mod
from dexrl.models.hands import HandSpec
from dexrl.models.scenes import add_visuals, attach_hand, look_at

SETTINGS = ("table", "air")
OBJECT_BODY = "object"
TARGET_BODY = "target"
SUPPORT_BODY = "support"
TABLE_GEOM = "table"
CAMERA = "depth"
OBJECT_PREFIX = "object_"
"""Prefix of the object's mesh assets and geom slots (``object_slot0`` …)."""


@dataclass(frozen=True)
class VisualSceneConfig:
    """Scene parameters (docs/tasks/visual-dexterity.md §1)."""

    setting: str = "table"
    """"table": the object rests on a table under the hand (extrinsic dexterity); "air": no
    table, the object starts on a support that is withdrawn after ``support_steps`` control
    steps (the task moves it), so that the hand must hold it."""
    control_hz: float = 12.0
    """Control rate (the paper's 12 Hz)."""
    substeps: int = 8
    """Physics steps per control step: timestep = 1 / (12 · 8) ≈ 10.4 ms."""
    hand_height: float = 0.17
    """Height of the palm plate's face above the table (m): curling the fingers from the
    reset posture touches 15–16 of 16 objects lying on the table, 2 seeds × 2 hands (0.18 m:
    13–16; 0.19 m: 10–14). Straight fingers reach 5 mm above the table."""
    soft_tips: bool = False
    """Compliant fingertips: their contacts get ``soft_solref`` / ``soft_solimp`` (a soft,
    deep contact, the paper's soft fingertips); rigid (MuJoCo's defaults) otherwise."""
    soft_solref: tuple[float, float] = (0.03, 1.0)
    soft_solimp: tuple[float, float, float] = (0.5, 0.95, 0.008)
    object_seed: int = 0
    """Seed of the generated object set (:func:`dexrl.models.objects.object_set`)."""
    object_scales: tuple[float, ...] = (1.0,)
    """Scales each shape is compiled at (:func:`dexrl.models.objects.scaled`, mass × scale³).
    With randomisation on, a world draws one of them uniformly at each reset (the reference
    code's scale ×[0.95, 1.05], discretised: a mesh cannot be scaled per world); off, it shows
    the one closest to 1. Each scale adds the whole set's meshes to the model."""
    camera_pos: tuple[float, float, float] = (0.30, -0.24, 0.30)
    """Depth camera position (m, world); it looks at ``camera_lookat``."""
    camera_lookat: tuple[float, float, float] = (0.0, 0.0, 0.04)
    camera_fovy: float = 42.0
    """Vertical field of view (degrees)."""

    def __post_init__(self) -> None:
        if self.setting not in SETTINGS:
            raise ValueError(f"setting must be one of {SETTINGS}, got {self.setting!r}")
        if self.control_hz <= 0 or self.substeps < 1:
            raise ValueError("control_hz must be > 0 and substeps >= 1")
        if not 0.1 <= self.hand_height <= 0.4:
            raise ValueError(f"hand_height must be in [0.1, 0.4] m, got {self.hand_height}")
        if not self.object_scales or not all(0.5 <= f <= 2.0 for f in self.object_scales):
            raise ValueError(
                f"object_scales must be one or more factors in [0.5, 2], got {self.object_scales}"
            )
        if len(set(self.object_scales)) != len(self.object_scales):
            raise ValueError(f"object_scales must be distinct, got {self.object_scales}")
        if not 5 <= self.camera_fovy <= 120:
            raise ValueError(f"camera_fovy must be in [5, 120] degrees, got {self.camera_fovy}")


def object_variants(cfg: VisualSceneConfig) -> list[objects_mod.ObjectShape]:
    """Every shape of the set at every scale of ``cfg.object_scales``, shape-major: variant
    ``v`` is shape ``v // len(scales)`` (``objects("all")`` order) at scale ``v % len(scales)``."""
    shapes = objects_mod.objects("all", seed=cfg.object_seed)
    return [objects_mod.scaled(s, f) for s in shapes for f in cfg.object_scales]


def palm_quat() -> list[float]:
    """The hand upside down: its +z (palm normal) along world −z (180° about x)."""
    return [0.0, 1.0, 0.0, 0.0]


def visual_scene(hand: HandSpec, cfg: VisualSceneConfig | None = None) -> mujoco.MjSpec:
    cfg = cfg or VisualSceneConfig()
    shapes = object_variants(cfg)
    scene = mujoco.MjSpec()
    scene.modelname = f"visual_reorient_{hand.name}_{cfg.setting}"
    scene.compiler.degree = False
    scene.option.timestep = 1.0 / (cfg.control_hz * cfg.substeps)
    scene.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    scene.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    add_visuals(scene, lookat=(0.0, 0.0, 0.06))  # the light and the `side` camera
    scene.worldbody.add_camera(
        name=CAMERA,
        pos=list(cfg.camera_pos),
        xyaxes=look_at(cfg.camera_pos, cfg.camera_lookat),
        fovy=cfg.camera_fovy,
    )
    if cfg.setting == "table":
        scene.worldbody.add_geom(
            name=TABLE_GEOM,
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[0.3, 0.3, 0.01],
            pos=[0, 0, -0.01],
            rgba=[0.55, 0.45, 0.35, 1],
            friction=[1.0, 0.005, 0.0001],
        )
    else:
        support = scene.worldbody.add_body(name=SUPPORT_BODY, mocap=True, pos=[0, 0, 0])
        support.add_geom(
            name="support_geom",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.025, 0.1, 0],
            pos=[0, 0, -0.1],
            rgba=[0.4, 0.4, 0.45, 1],
        )
    attach_hand(scene, hand, palm_pos=(0.0, 0.0, cfg.hand_height), palm_quat=palm_quat())
    if cfg.soft_tips:
        for f in hand.fingers:
            g = scene.geom(f"{f}_tip_geom")
            g.solref = list(cfg.soft_solref)
            g.solimp = list(cfg.soft_solimp) + [0.5, 2.0]
    # every shape's meshes and the object body's MAX_PARTS colliding geom slots
    body = scene.worldbody.add_body(name=OBJECT_BODY, pos=[0, 0, 0.05])
    body.add_freejoint(name="object_free")
    slots = objects_mod.add_object_slots(scene, body, shapes, prefix=OBJECT_PREFIX)
    for name in slots:
        g = scene.geom(name)
        g.condim = 4
        g.rgba = [0.2, 0.55, 0.85, 1.0]
    target = scene.worldbody.add_body(name=TARGET_BODY, mocap=True, pos=[0.16, 0.0, 0.05])
    first = scene.geom(slots[0])
    for k in range(objects_mod.MAX_PARTS):
        target.add_geom(
            name=f"target_g{k}",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=first.meshname,
            rgba=[0.2, 0.85, 0.3, 0.35],
            contype=0,
            conaffinity=0,
            group=2,
        )
    # contact sensors (data: the number of contacts found): object–table, fingertip–object
    found = 1 << int(mujoco.mjtConDataField.mjCONDATA_FOUND)
    if cfg.setting == "table":
        scene.add_sensor(name="object_table", type=mujoco.mjtSensor.mjSENS_CONTACT,
                         objtype=mujoco.mjtObj.mjOBJ_BODY, objname=OBJECT_BODY,
                         reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=TABLE_GEOM,
                         intprm=[found, 0, 1])  # fmt: skip
    for f in hand.fingers:
        scene.add_sensor(name=f"{f}_touch", type=mujoco.mjtSensor.mjSENS_CONTACT,
                         objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=f"{f}_tip_geom",
                         reftype=mujoco.mjtObj.mjOBJ_BODY, refname=OBJECT_BODY,
                         intprm=[found, 0, 1])  # fmt: skip
    return scene
