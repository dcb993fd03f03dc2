"""The grasping scene (docs/tasks/grasp.md): a UR5e on a table with a three-finger hand or a
two-finger gripper on its wrist, a fixed top-down RGB-D camera over a 0.448 × 0.448 m
workspace, and the objects of a scenario as free bodies.

Grippers: ``three-finger`` is Menagerie ``shadow_dexee`` (three 4-joint fingers, F0 opposing F1
and F2: the seed's F3 opposes F1 and F2, so F3 = ``F0`` here); ``two-finger`` is Menagerie
``robotiq_2f85`` (an 85 mm parallel gripper). Each is attached at the UR5e's
``attachment_site``, with a ``pinch`` site where its fingers close, which the grasp primitive
places on the grasp point.

Objects: every kind a primitive geom but the cone (a convex mesh of a cone). A scenario fixes
how many objects of each kind its scene has; the bodies are compiled once per scenario and
their poses are re-drawn at every reset (:mod:`dexrl.tasks.grasp`). An object that was
grasped, or falls off the table, is parked below the table out of sight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

OBJECT_KINDS = ("small-sphere", "large-sphere", "cone", "cube", "cuboid")

SCENARIOS: dict[str, tuple[tuple[str, int], ...]] = {
    "small-sphere": (("small-sphere", 3),),
    "large-sphere": (("large-sphere", 3),),
    "cone": (("cone", 3),),
    "cube": (("cube", 3),),
    "cuboid": (("cuboid", 3),),
    "mixed-spheres": (("small-sphere", 3), ("large-sphere", 3)),
    "mixed": (("cone", 3), ("small-sphere", 2), ("large-sphere", 1)),
    "clutter": (("small-sphere", 2), ("large-sphere", 2), ("cone", 2), ("cube", 2),
                ("cuboid", 2)),
}  # fmt: skip
"""Scenario → (object kind, count) of its scene. ``clutter`` drops 8–10 of its 10 objects
(the rest stay parked); the others drop them all."""

PARK_Z = -0.5
"""Height (m) of the floor below the table, where removed objects wait in a row."""


def park_pos(i: int) -> tuple[float, float, float]:
    """Where object ``i`` waits when it is not in the scene (on the floor, out of sight)."""
    return (-1.0 + 0.15 * i, 1.0, PARK_Z + 0.06)


@dataclass(frozen=True)
class Gripper:
    """How to drive one gripper and read its fingers."""

    model: str
    """Menagerie folder."""
    pinch: tuple[float, float, float]
    """The grasp point of the gripper, in its attachment frame (m): where the fingertips are
    with the fingers open (the primitive puts it ``grasp_depth`` below the surface)."""
    min_height: float
    """Lowest height (m) of the pinch point above the table (the closing fingers then reach
    down to the table, not into it)."""
    grasp_depth: float
    """How far (m) below the surface at the grasp point the pinch point goes."""
    open_ctrl: tuple[float, ...]
    """Actuator targets with the fingers open (in the gripper's actuator order)."""
    close_ctrl: tuple[float, ...]
    """Actuator targets that close the fingers (contact with the object stops them)."""
    fingers: dict[str, tuple[str, ...]]
    """Finger name → root bodies of the finger (their subtrees' geoms are the finger)."""
    opposing: str
    """The finger that opposes the others (a grasp needs it in contact)."""
    tips: dict[str, str]
    """Finger name → a site at its tip (for the finger distance)."""


def _dexee_ctrl(spread: float, j1: float, j2: float, j3: float) -> tuple[float, ...]:
    """DEX-EE targets (F0, F1, F2 × J0…J3): F1 and F2 turned by ``spread`` (J0) towards each
    other (at 0.2 their tips are 3 cm apart instead of 8, so that a cone or a small sphere
    cannot slip out between them), F0 straight."""
    return (0.0, j1, j2, j3, -spread, j1, j2, j3, spread, j1, j2, j3)


GRIPPERS: dict[str, Gripper] = {
    "three-finger": Gripper(
        model="shadow_dexee",
        pinch=(0.0, 0.0, 0.34),
        min_height=0.015,
        grasp_depth=0.045,
        # J1 < 0 swings a finger outwards (at J1 = 0 the fingertips have just crossed). Open
        # (J1 = −0.8): 157 mm between the tips, 0.34 m along the hand axis; closing (J1 → 0,
        # F1 and F2 turned towards each other) moves them inwards at about that height
        open_ctrl=_dexee_ctrl(0.2, -0.8, 0.0, 0.0),
        close_ctrl=_dexee_ctrl(0.2, 0.0, 0.0, 0.0),
        fingers={
            "F1": ("F1/finger_base",),
            "F2": ("F2/finger_base",),
            "F3": ("F0/finger_base",),
        },  # fmt: skip
        opposing="F3",
        tips={"F1": "F1/fingertip_site", "F2": "F2/fingertip_site", "F3": "F0/fingertip_site"},
    ),
    "two-finger": Gripper(
        model="robotiq_2f85",
        pinch=(0.0, 0.0, 0.145),
        min_height=0.015,
        grasp_depth=0.02,
        open_ctrl=(0.0,),
        close_ctrl=(255.0,),
        # each finger is a four-bar linkage: the driver chain and the spring-link chain (pad)
        fingers={
            "left": ("left_driver", "left_spring_link"),
            "right": ("right_driver", "right_spring_link"),
        },  # fmt: skip
        opposing="right",
        tips={"left": "left_pad", "right": "right_pad"},
    ),
}
"""``--gripper`` → :class:`Gripper`."""


@dataclass(frozen=True)
class GraspSceneConfig:
    """Table, workspace, camera, objects and physics of the grasping scene."""

    workspace_center: tuple[float, float] = (0.45, 0.0)
    """Centre of the workspace on the table (m), in front of the arm's base at the origin."""
    camera_height: float = 0.9
    """Height (m) of the top-down camera above the workspace centre."""
    camera_fovy: float = 40.0
    """Vertical field of view (degrees): at 0.9 m it sees 0.66 m across."""
    camera_resolution: int = 448
    """Width = height of the rendered RGB-D image (px): ~1.5 mm per px on the table."""
    small_sphere_radius: float = 0.03
    large_sphere_radius: float = 0.05
    """Wider (100 mm) than the 2F-85's 85 mm opening: a parallel gripper cannot close on it;
    narrower than the three-finger hand's 157 mm."""
    cone_radius: float = 0.035
    cone_height: float = 0.07
    cube_half: float = 0.025
    cuboid_half: tuple[float, float, float] = (0.02, 0.035, 0.025)
    masses: dict[str, float] = field(default_factory=lambda: {
        "small-sphere": 0.05, "large-sphere": 0.15, "cone": 0.06, "cube": 0.08, "cuboid": 0.1})  # fmt: skip
    """Object kind → mass (kg)."""
    friction: float = 1.0
    """Sliding friction of the objects and the table."""
    timestep: float = 0.002
    """Physics step (s)."""

    def __post_init__(self) -> None:
        for name in ("camera_height", "camera_fovy", "small_sphere_radius",
                     "large_sphere_radius", "cone_radius", "cone_height", "cube_half",
                     "friction", "timestep"):  # fmt: skip
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"GraspSceneConfig.{name} must be a finite number > 0, got {v}")
        if self.camera_resolution < 32:
            raise ValueError(f"camera_resolution must be >= 32, got {self.camera_resolution}")
        if set(self.masses) != set(OBJECT_KINDS) or min(self.masses.values()) <= 0:
            raise ValueError(f"masses must give every kind {OBJECT_KINDS} a mass > 0, "
                             f"got {self.masses}")  # fmt: skip


def scenario_objects(scenario: str) -> list[str]:
    """The object kinds of ``scenario``'s scene, one per body, in body order."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario '{scenario}'; valid: {', '.join(SCENARIOS)}")
    return [kind for kind, n in SCENARIOS[scenario] for _ in range(n)]


def object_half_height(kind: str, cfg: GraspSceneConfig) -> float:
    """Half the object's height when it rests on its base (m)."""
    return {
        "small-sphere": cfg.small_sphere_radius,
        "large-sphere": cfg.large_sphere_radius,
        "cone": cfg.cone_height / 2,
        "cube": cfg.cube_half,
        "cuboid": cfg.cuboid_half[2],
    }[kind]


def object_radius(kind: str, cfg: GraspSceneConfig) -> float:
    """The radius of the object's footprint on the table (m), for placing objects apart."""
    return {
        "small-sphere": cfg.small_sphere_radius,
        "large-sphere": cfg.large_sphere_radius,
        "cone": cfg.cone_radius,
        "cube": cfg.cube_half * math.sqrt(2),
        "cuboid": math.hypot(cfg.cuboid_half[0], cfg.cuboid_half[1]),
    }[kind]


def _cone_vertices(radius: float, height: float, n: int = 24) -> list[float]:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    base = np.stack([radius * np.cos(a), radius * np.sin(a), np.full(n, -height / 2)], 1)
    return np.concatenate([base, [[0.0, 0.0, height / 2]]]).ravel().tolist()


def _add_object(spec: mujoco.MjSpec, i: int, kind: str, cfg: GraspSceneConfig) -> None:
    body = spec.worldbody.add_body(name=f"obj{i}", pos=list(park_pos(i)))
    body.add_freejoint(name=f"obj{i}_free")
    # condim 6 with rolling friction: a dropped sphere comes to rest instead of rolling away
    g = {"name": f"obj{i}_geom", "mass": cfg.masses[kind],
         "friction": [cfg.friction, 0.005, 0.001], "condim": 6}  # fmt: skip
    if kind in ("small-sphere", "large-sphere"):
        r = cfg.small_sphere_radius if kind == "small-sphere" else cfg.large_sphere_radius
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[r, 0, 0], **g)
    elif kind == "cube":
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[cfg.cube_half] * 3, **g)
    elif kind == "cuboid":
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=list(cfg.cuboid_half), **g)
    elif kind == "cone":
        mesh = spec.add_mesh(name=f"cone{i}", uservert=_cone_vertices(cfg.cone_radius,
                                                                       cfg.cone_height))  # fmt: skip
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mesh.name, **g)
    else:
        raise ValueError(f"unknown object kind '{kind}'; valid: {', '.join(OBJECT_KINDS)}")


def load_spec(name: str) -> mujoco.MjSpec:
    """The MjSpec of Menagerie model ``name`` with absolute asset paths (attachable)."""
    from dexrl.models import menagerie_files

    spec = mujoco.MjSpec.from_file(str(menagerie_files.model_xml(name)))
    from dexrl.models.scenes import _absolute_asset_files

    _absolute_asset_files(spec)
    return spec


def arm_with_gripper(gripper: Gripper, option: mujoco.MjOption | None = None) -> mujoco.MjSpec:
    """The UR5e with ``gripper`` on its wrist (prefix ``gripper/``) and the ``pinch`` site; the
    gripper's physics options give way to the scene's (no attach warning)."""
    arm = load_spec("universal_robots_ur5e")
    hand = load_spec(gripper.model)
    if option is None:
        option = mujoco.MjSpec().option
        option.timestep = 0.002
    for spec in (arm, hand):
        spec.option.timestep = option.timestep
        spec.option.cone = option.cone
        spec.option.impratio = option.impratio
        spec.option.noslip_iterations = option.noslip_iterations
        spec.option.noslip_tolerance = option.noslip_tolerance
        spec.option.integrator = option.integrator
    root = hand.worldbody.first_body()
    root.add_site(name="pinch_site", pos=list(gripper.pinch), size=[0.004, 0, 0],
                  rgba=[1, 0.5, 0, 0.5], group=4)  # fmt: skip
    hand.stat = arm.stat
    hand.visual = arm.visual
    arm.attach(hand, site=arm.site("attachment_site"), prefix="gripper/")
    return arm


def grasp_scene(gripper: str, scenario: str, cfg: GraspSceneConfig | None = None) -> mujoco.MjSpec:
    """The scene of ``gripper`` (``three-finger`` | ``two-finger``) and ``scenario`` (one body
    per object of :func:`scenario_objects`, parked below the table until a reset drops it)."""
    cfg = cfg or GraspSceneConfig()
    if gripper not in GRIPPERS:
        raise ValueError(f"unknown gripper '{gripper}'; valid: {', '.join(GRIPPERS)}")
    kinds = scenario_objects(scenario)
    option = mujoco.MjSpec().option
    option.timestep = cfg.timestep
    option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    option.impratio = 10.0
    option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec = arm_with_gripper(GRIPPERS[gripper], option)
    spec.modelname = f"grasp_{gripper}_{scenario}"
    spec.visual.global_.offwidth = max(640, cfg.camera_resolution)
    spec.visual.global_.offheight = max(480, cfg.camera_resolution)
    spec.visual.map.znear = 0.01
    wb = spec.worldbody
    wb.add_light(pos=[0.45, 0.0, 1.5], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    # the table top is z = 0; parked objects lie on the floor below it
    wb.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.5, 0.5, 0.02],
                pos=[cfg.workspace_center[0], cfg.workspace_center[1], -0.02],
                rgba=[0.55, 0.5, 0.45, 1], friction=[cfg.friction, 0.005, 0.0001])  # fmt: skip
    wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.1],
                pos=[0, 0, PARK_Z], rgba=[0.3, 0.3, 0.3, 1])  # fmt: skip
    cx, cy = cfg.workspace_center
    wb.add_camera(name="top", pos=[cx, cy, cfg.camera_height], quat=[1, 0, 0, 0],
                  fovy=cfg.camera_fovy)  # fmt: skip
    for i, kind in enumerate(kinds):
        _add_object(spec, i, kind, cfg)
    return spec


def home_qpos() -> np.ndarray:
    """The arm's pose between attempts (rad): turned to the side of the table (the base faces
    −x at a pan of 0, the workspace lies at +x), out of the camera's view of the workspace."""
    return np.array([math.pi / 2, -1.9, 1.9, -1.57, -1.57, 0.0])


READY_QPOS = (math.pi, -1.67, 1.33, -1.24, -1.57, -1.87)
"""An arm pose with the pinch above the workspace centre pointing down: the seed of every IK
solve (it picks the elbow-up branch)."""
