"""The pen-spinning scene (an upright pen in a hand on its side) and its settled grasp
(docs/tasks/pen-spin.md)."""

from __future__ import annotations

import hashlib

import mujoco
import numpy as np

from dexrl.models import scenes
from dexrl.models.hands import HandSpec
from dexrl.tasks.pen_spin_config import (  # noqa: F401
    FINGERS,
    GRASPS,
    PALM_QUAT,
    PEN_BODY,
    PEN_GEOM,
    PEN_JOINT,
    PEN_SITES,
    TOUCH_NAMES,
    PenSceneConfig,
    grasp_ctrl_fraction,
)


# ---------------------------------------------------------------------------------- scene
def hand_key(hand: HandSpec) -> str:
    return "shadow_hand" if hand.source == "menagerie" else "shadow-like"


CONTACT_SLOTS = 8
"""Contact points each fingertip's contact sensor reports. A fingertip is one convex geom and
MuJoCo makes 1 to 4 contacts per geom pair (4 at most in 3000 random, deeply
penetrating poses of the Menagerie hand); 8 leaves room."""


def _contact_sensor(scene, name: str, tip_body: str) -> None:
    # intprm: (data fields as a bit mask, reduce, num). Each of the `num` slots holds
    # [found, pos x, y, z]: found = matches before truncation (0 in an empty slot), pos the
    # contact point (world frame); reduce 0 ("none"): the first matches in mjData.contact order
    fld = mujoco.mjtConDataField
    mask = (1 << int(fld.mjCONDATA_FOUND)) | (1 << int(fld.mjCONDATA_POS))
    scene.add_sensor(name=name, type=mujoco.mjtSensor.mjSENS_CONTACT,
                     objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=PEN_GEOM,
                     reftype=mujoco.mjtObj.mjOBJ_BODY, refname=tip_body,
                     intprm=[mask, 0, CONTACT_SLOTS])  # fmt: skip


def pen_spin_scene(hand: HandSpec, cfg: PenSceneConfig) -> mujoco.MjSpec:
    """The pen-spinning scene: the hand on its side (:data:`PALM_QUAT`, palm site at the
    origin), the pen upright where the hand's grasp holds it (:data:`GRASPS`), its body z
    (the *start*) up, towards the index; sensors as the module doc of
    :mod:`dexrl.tasks.pen_spin` lists them."""
    scene = mujoco.MjSpec()
    scene.modelname = f"pen_spin_{hand.name}"
    scene.compiler.degree = False
    scene.option.timestep = cfg.timestep
    scene.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # elliptic friction cones with impratio 10 (MuJoCo's advice for grasping, and Menagerie's
    # Shadow scenes): with pyramidal cones and impratio 1 the held pen creeps down and tips
    # (shadow-like: 58° within 5 s); with these it stays within 2 mm and 4° over 20 s
    scene.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    scene.option.impratio = 10.0
    scenes.attach_hand(scene, hand, palm_quat=PALM_QUAT)
    r, h = cfg.pen_radius, cfg.pen_half_length
    pos = np.zeros(3)  # the grasp's pen position, palm frame → world (palm site at the origin)
    mujoco.mju_rotVecQuat(pos, np.asarray(GRASPS[hand_key(hand)].pen_pos), np.asarray(PALM_QUAT))
    pen = scene.worldbody.add_body(name=PEN_BODY, pos=list(pos))  # body z = world z: upright
    pen.add_freejoint(name=PEN_JOINT)
    pen.add_geom(name=PEN_GEOM, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[r, h, 0],
                 mass=cfg.pen_mass, rgba=[0.1, 0.3, 0.9, 1], condim=4,
                 friction=[cfg.friction, 0.005, 0.0001])  # fmt: skip
    pen.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.001, r * 0.5, h * 0.98],
                 pos=[r * 0.95, 0, 0], contype=0, conaffinity=0, mass=0,
                 rgba=[1, 1, 1, 1])  # a stripe, so that the twist shows in renders  # fmt: skip
    # start (body +z, top: index and thumb), middle, end (body −z, bottom: little): a third each
    third = 2 * h / 3
    for name, z in zip(PEN_SITES, (third, 0.0, -third), strict=True):
        pen.add_site(name=f"pen_{name}", type=mujoco.mjtGeom.mjGEOM_BOX,
                     size=[r * 1.6, r * 1.6, third / 2], pos=[0, 0, z], group=4,
                     rgba=[1, 0, 0, 0.1])  # fmt: skip
    scenes.add_touch_sensors(scene, hand, radius=cfg.touch_radius)
    for name in PEN_SITES:
        scene.add_sensor(name=f"touch_pen_{name}", type=mujoco.mjtSensor.mjSENS_TOUCH,
                         objtype=mujoco.mjtObj.mjOBJ_SITE, objname=f"pen_{name}")  # fmt: skip
    for kind, typ in (("pos", mujoco.mjtSensor.mjSENS_FRAMEPOS),
                      ("quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT),
                      ("axis", mujoco.mjtSensor.mjSENS_FRAMEZAXIS)):  # fmt: skip
        scene.add_sensor(name=f"pen_{kind}", type=typ, objtype=mujoco.mjtObj.mjOBJ_BODY,
                         objname=PEN_BODY)  # fmt: skip
    for f in FINGERS:
        _contact_sensor(scene, f"contact_{f}", scene.site(hand.fingertips[f]).parent.name)
    scenes.add_visuals(scene, lookat=tuple(pos))
    # facing the palm (world +y), a little above the pen
    scene.worldbody.add_camera(name="front", pos=[pos[0], pos[1] + 0.3, pos[2] + 0.05],
                               xyaxes=[-1, 0, 0, 0, -0.17, 0.98])  # fmt: skip
    return scene


def grasp_ctrl(model: mujoco.MjModel, key: str) -> np.ndarray:
    """ctrl [nu] of the grasp of hand ``key`` (:data:`GRASPS`) on ``model``."""
    rng = model.actuator_ctrlrange
    frac = np.array([grasp_ctrl_fraction(key, model.actuator(i).name) for i in range(model.nu)])
    return rng[:, 0] + frac * (rng[:, 1] - rng[:, 0])


def check_actuators(names, valid: list[str]) -> tuple[str, ...]:
    """Refuse unknown actuator names, naming them and listing the valid ones."""
    names = tuple(names)
    bad = [n for n in names if n not in valid]
    if bad:
        raise ValueError(f"unknown actuator(s) {bad}; valid actuators: {', '.join(valid)}")
    if not names:
        raise ValueError(f"actuators must name at least one; valid actuators: {', '.join(valid)}")
    if len(set(names)) != len(names):
        raise ValueError(f"actuators listed twice in {list(names)}")
    return names


_SETTLED: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def settled_start(model: mujoco.MjModel, ctrl: np.ndarray, cfg: PenSceneConfig):
    """The start state (qpos [nq], ctrl [nu]): a settled grasp, computed once per model and
    ctrl (cached).

    The pen is held where the scene placed it (upright in the hand) while the hand closes on it
    under ``ctrl`` for ``grasp_time``; then it is released and the grasp settles for
    ``settle_time``. From there a zero action keeps holding it upright for the whole episode
    (docs/tasks/pen-spin.md "Scene" gives how far it turns meanwhile).
    """
    size = mujoco.mj_sizeModel(model)
    buf = np.zeros(size, dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    key = (hashlib.sha1(buf.tobytes()).hexdigest(), ctrl.tobytes(), cfg.grasp_time,
           cfg.settle_time)  # fmt: skip
    if key not in _SETTLED:
        d = mujoco.MjData(model)
        j = model.joint(PEN_JOINT)
        qa, da = int(j.qposadr[0]), int(j.dofadr[0])
        d.ctrl[:] = ctrl
        held = d.qpos[qa : qa + 7].copy()
        for _ in range(max(1, int(round(cfg.grasp_time / model.opt.timestep)))):
            d.qpos[qa : qa + 7] = held
            d.qvel[da : da + 6] = 0
            mujoco.mj_step(model, d)
        mujoco.mj_step(model, d, nstep=max(1, int(round(cfg.settle_time / model.opt.timestep))))
        _SETTLED[key] = (d.qpos.copy(), d.ctrl.copy())
    return tuple(a.copy() for a in _SETTLED[key])


def palm_frame(model: mujoco.MjModel, site: str = "palm") -> tuple[np.ndarray, np.ndarray]:
    """(position [3], rotation [3, 3]) of the palm site; the hand is fixed, so once."""
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    sid = model.site(site).id
    return d.site_xpos[sid].copy(), d.site_xmat[sid].reshape(3, 3).copy()
