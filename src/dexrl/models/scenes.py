"""Scenes: a hand placed by its palm frame, plus objects, sensors, lights and cameras (MjSpec).

The hand's ``palm`` site is put at the world origin with its frame equal to the world frame,
so in every scene x is the hand's transverse axis (little → thumb), y its longitudinal axis
(wrist → fingers) and z the palm normal (up for an upward-facing hand).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from dexrl.models import hands as hands_mod
from dexrl.models.hands import HandSpec

OBJECT_BODY = "object"
OBJECT_JOINT = "object_free"
TARGET_BODY = "target"


def _mat2quat(mat: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(mat).reshape(9))
    return q


# Every attribute of an attached element that holds a name of the hand's elements: the element's
# own name and its references to others (all prefixed by ``MjSpec.attach``). Default-class
# references (``childclass``, ``classname``) are left out on purpose: see :func:`attach_hand`.
_NAME_FIELDS: dict[str, tuple[str, ...]] = {
    "actuators": ("name", "target", "refsite", "slidersite"),
    "bodies": ("name",),
    "cameras": ("name", "targetbody"),
    "equalities": ("name", "name1", "name2"),
    "excludes": ("name", "bodyname1", "bodyname2"),
    "flexes": ("name", "material", "vertbody", "nodebody"),
    "frames": ("name",),
    "geoms": ("name", "meshname", "material", "hfieldname"),
    "hfields": ("name",),
    "joints": ("name",),
    "keys": ("name",),
    "lights": ("name", "targetbody", "texture"),
    "materials": ("name", "textures"),
    "meshes": ("name", "material"),
    "numerics": ("name",),
    "pairs": ("name", "geomname1", "geomname2"),
    "plugins": ("name",),
    "sensors": ("name", "objname", "refname"),
    "sites": ("name", "material", "meshname"),
    "skins": ("name", "material", "bodyname"),
    "tendons": ("name", "material"),
    "texts": ("name",),
    "textures": ("name",),
    "tuples": ("name", "objname"),
}


def _strip_prefix(spec: mujoco.MjSpec, prefix: str) -> None:
    """Remove ``prefix`` from every element name and name reference of ``spec`` that has it."""
    for kind, fields in _NAME_FIELDS.items():
        for el in getattr(spec, kind):
            for f in fields:
                v = getattr(el, f)
                if isinstance(v, str):
                    if v.startswith(prefix):
                        setattr(el, f, v.removeprefix(prefix))
                else:  # a string vector (a material's textures, a tuple's objects, ...)
                    names = list(v)
                    if any(n.startswith(prefix) for n in names):
                        setattr(el, f, [n.removeprefix(prefix) for n in names])


# what a tendon holds besides its name and path: every settable attribute of MjsTendon
_TENDON_ATTRS = tuple(
    k
    for k, d in vars(mujoco.MjsTendon).items()
    if isinstance(d, property) and d.fset is not None and k != "name"
)


def _tendon_path(tendon: mujoco.MjsTendon, prefix: str) -> list[tuple]:
    """A tendon's wraps as (kind, target name without ``prefix``, parameter)."""
    path = []
    for w in tendon.path:
        target = w.target
        if isinstance(target, mujoco.MjsJoint):
            path.append(("joint", target.name.removeprefix(prefix), w.coef))
        elif isinstance(target, mujoco.MjsSite):
            path.append(("site", target.name.removeprefix(prefix), None))
        elif isinstance(target, mujoco.MjsGeom):
            side = w.sidesite.name.removeprefix(prefix) if w.sidesite is not None else ""
            path.append(("geom", target.name.removeprefix(prefix), side))
        elif w.type == mujoco.mjtWrap.mjWRAP_PULLEY:
            path.append(("pulley", "", w.divisor))
        else:
            raise ValueError(f"tendon '{tendon.name}': cannot copy a wrap of type {w.type}")
    return path


def _replace_tendon(spec: mujoco.MjSpec, old: mujoco.MjsTendon, path: list[tuple]) -> None:
    """Replace ``old`` by a copy (same attributes and default class) whose path is ``path``.

    A wrap's target is a name fixed when the wrap is made (MjsWrap has no setter), so the
    tendons of an attached spec still name the prefixed joints and sites: they are made anew.
    """
    new = spec.add_tendon(default=old.default())
    for k in _TENDON_ATTRS:
        setattr(new, k, getattr(old, k))
    name = old.name
    spec.delete(old)
    new.name = name
    for kind, target, prm in path:
        if kind == "joint":
            new.wrap_joint(target, prm)
        elif kind == "site":
            new.wrap_site(target)
        elif kind == "geom":
            new.wrap_geom(target, prm)
        else:
            new.wrap_pulley(prm)


def _absolute_asset_files(spec: mujoco.MjSpec) -> None:
    """Point ``spec``'s mesh, height-field, skin and texture files at absolute paths.

    Attached into a scene, a Menagerie hand's assets still compile (MuJoCo remembers the
    hand's folders), but the scene's XML would name them relative to the scene file
    (``file="forearm_0.obj"``) and not load. A file is only rewritten where it is found on disk.
    """
    base = Path(spec.modelfiledir or ".")
    for kinds, folder in (
        (("meshes", "hfields", "skins"), spec.compiler.meshdir),
        (("textures",), spec.compiler.texturedir),
    ):
        for kind in kinds:
            for el in getattr(spec, kind):
                if not el.file or Path(el.file).is_absolute():
                    continue
                name = Path(el.file).name if spec.strippath else el.file
                path = (base / (folder or "") / name).resolve()
                if path.is_file():
                    el.file = str(path)


def attach_hand(
    scene: mujoco.MjSpec,
    hand: HandSpec,
    *,
    palm_pos=(0.0, 0.0, 0.0),
    palm_quat=(1.0, 0.0, 0.0, 0.0),
) -> None:
    """Attach ``hand`` to ``scene`` so that its palm site lies at ``palm_pos``/``palm_quat``.

    The hand's elements keep their own names (those of the HandSpec), with no MuJoCo warning:
    an attach with an empty prefix prints "Attaching a spec with an empty prefix ..." on every
    call, so the hand is attached under the prefix ``"<hand name>/"``, which is then removed
    again from the names of its elements and from every reference to them (its tendons, whose
    wrap targets cannot be renamed, are made anew). Only the hand's default classes keep it
    (``shadow_hand/right_hand``, ``shadow-like/main``, ...): unprefixed, the hand's ``main``
    class would clash with the scene's own in the exported XML (what MuJoCo's warning is
    about); class names are not part of the compiled model.

    The scene's ``option``, ``visual`` and ``statistic`` stay the scene's, as before (Shadow's
    elliptic cones, say, are not carried over): the hand's are set to the scene's before the
    attach, which keeps the parent's values anyway, so that it reports no conflict either.
    """
    hspec = hand.mjspec()
    p, r = hands_mod.palm_pose(hspec, hand.palm_site)
    # T_world_root = T_world_palm * inv(T_root_palm)
    r_des = np.zeros(9)
    mujoco.mju_quat2Mat(r_des, np.asarray(palm_quat, dtype=float))
    r_des = r_des.reshape(3, 3)
    r_root = r_des @ r.T
    p_root = np.asarray(palm_pos) - r_root @ p
    frame = scene.worldbody.add_frame(pos=list(p_root), quat=list(_mat2quat(r_root)))
    _absolute_asset_files(hspec)
    hspec.option = scene.option
    hspec.visual = scene.visual
    hspec.stat = scene.stat
    prefix = f"{hand.name}/"
    n_tendons = len(scene.tendons)
    scene.attach(hspec, frame=frame, prefix=prefix)
    tendons = scene.tendons[n_tendons:]
    paths = [_tendon_path(t, prefix) for t in tendons]
    _strip_prefix(scene, prefix)
    for t, path in zip(tendons, paths, strict=True):
        _replace_tendon(scene, t, path)


def add_touch_sensors(scene: mujoco.MjSpec, hand: HandSpec, radius: float = 0.016) -> list[str]:
    """A touch sensor (normal force in a sphere around the tip site) per fingertip."""
    names = []
    for finger, site_name in hand.fingertips.items():
        tip = scene.site(site_name)
        body = tip.parent
        zone = body.add_site(
            name=f"touch_zone_{finger}",
            pos=list(tip.pos),
            quat=list(tip.quat),
            size=[radius, 0, 0],
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            group=4,
            rgba=[1, 0, 0, 0.2],
        )
        scene.add_sensor(
            name=f"touch_{finger}",
            type=mujoco.mjtSensor.mjSENS_TOUCH,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=zone.name,
        )
        names.append(f"touch_{finger}")
    return names


def look_at(pos, target) -> list[float]:
    """MuJoCo camera ``xyaxes`` looking from ``pos`` at ``target`` (world z up)."""
    f = np.subtract(target, pos, dtype=float)
    f /= np.linalg.norm(f)
    x = np.cross(f, (0.0, 0.0, 1.0))
    x /= np.linalg.norm(x)
    return [*x.tolist(), *np.cross(x, f).tolist()]


def add_visuals(scene: mujoco.MjSpec, lookat=(0.0, 0.04, 0.02)) -> None:
    scene.visual.global_.offwidth = 640
    scene.visual.global_.offheight = 480
    scene.visual.headlight.ambient = [0.35, 0.35, 0.35]
    scene.visual.headlight.diffuse = [0.6, 0.6, 0.6]
    scene.worldbody.add_light(pos=[0, 0, 1.0], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    scene.worldbody.add_camera(
        name="side",
        pos=[lookat[0] + 0.35, lookat[1] - 0.25, lookat[2] + 0.3],
        xyaxes=[0.58, 0.81, 0, -0.45, 0.33, 0.83],
    )


@dataclass(frozen=True)
class ReorientSceneConfig:
    cube_size: float = 0.04
    """Cube side (m), the paper's (docs/tasks/reorient.md)."""
    cube_density: float = 567.0
    """kg/m³ (0.0363 kg for a 0.04 m cube), the paper's."""
    control_hz: float = 30.0
    substeps: int = 8
    """Physics steps per control step; timestep = 1 / (control_hz * substeps) = 4.2 ms at the
    defaults (MuJoCo Playground's dexterous tasks step at 10 ms; every hand here stays stable
    at 4.2 ms under random actions, and it halves the cost of a control step against 2 ms)."""


def reorient_scene(hand: HandSpec, cfg: ReorientSceneConfig | None = None) -> mujoco.MjSpec:
    """An upward-facing hand, a free cube above the palm and a mocap target marker."""
    cfg = cfg or ReorientSceneConfig()
    scene = mujoco.MjSpec()
    scene.modelname = f"reorient_{hand.name}"
    scene.compiler.degree = False
    scene.option.timestep = 1.0 / (cfg.control_hz * cfg.substeps)
    scene.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    attach_hand(scene, hand)
    half = cfg.cube_size / 2
    obj = scene.worldbody.add_body(name=OBJECT_BODY, pos=[0, 0, half + 0.01])
    obj.add_freejoint(name=OBJECT_JOINT)
    obj.add_geom(
        name="object_geom",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half, half, half],
        density=cfg.cube_density,
        rgba=[0.9, 0.5, 0.1, 1],
        condim=4,
        friction=[1.0, 0.005, 0.001],
    )
    target = scene.worldbody.add_body(name=TARGET_BODY, mocap=True, pos=[0, 0.0, 0.1])
    target.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half, half, half],
        contype=0,
        conaffinity=0,
        group=2,
        rgba=[0.1, 0.8, 0.2, 0.3],
    )
    add_touch_sensors(scene, hand)
    add_visuals(scene)
    return scene


def compile_scene(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile a scene. :func:`attach_hand` leaves MuJoCo nothing to warn about, so no warning
    is filtered here: one that shows up is news."""
    return spec.compile()
