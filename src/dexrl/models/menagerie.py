"""Menagerie hands: Shadow, Allegro and LEAP loaded from MuJoCo Menagerie (registered on import).

Each hand is registered in :mod:`dexrl.models.hands` under its Menagerie folder name
(``shadow_hand``, ``wonik_allegro``, ``leap_hand``, each ``right_hand.xml``). Registering reads
no file: the model is looked up, parsed and measured when ``hands.get(name)`` first asks for it.

Where the model files come from, in this order:

1. ``$MENAGERIE_ROOT/<name>/right_hand.xml`` when ``MENAGERIE_ROOT`` is set (a Menagerie
   checkout, or any folder holding the model folders; the ``mujoco-menagerie`` package reads
   the same variable). When it is set, nothing else is tried.
2. The ``mujoco-menagerie`` package (``mujoco_menagerie.get(name).path()``), which downloads
   the model into its cache on first use.

Neither: :class:`MenagerieNotFoundError` (a ``FileNotFoundError``) says how to fix it.

What a Menagerie hand's HandSpec holds (names are the model's own, prefixes such as Shadow's
``rh_`` kept):

- ``joints``: every hinge joint in model order, Shadow's two wrist joints included;
  ``finger_joints`` maps each finger to the joints in its subtree, and joints in no finger
  (Shadow's wrist) to ``"wrist"``.
- ``doa_per_finger``: actuators counted by the finger of the joint they drive (for a tendon
  actuator, the tendon's first joint); wrist actuators under ``"wrist"``; Shadow's little
  metacarpal (``rh_LFJ5``) under ``"palm"``, as in the procedural hands.
- ``couplings``: ``(follower, driver, coef)`` from fixed tendons driven by an actuator (the
  first joint of the tendon is the driver, ``coef = c_follower / c_driver``) and from joint
  equalities. A Shadow tendon actuator sets the *sum* FFJ2 + FFJ1, so the coupling is
  under-actuated rather than exact.
- ``fingertips``: ``<finger>_tip`` sites added to each distal link at the end of its
  collision geoms (no model ships fingertip sites).
- a ``palm`` site added to the palm body with the shared palm frame (x transverse
  little → thumb, y wrist → fingers, z palm normal out of the grasping side), at the centre of
  the palm's collision geoms, on their grasping-side surface.
- ``finger_bases``: each finger's first link in the palm frame (for Shadow's little finger,
  its knuckle, since the metacarpal is a palm DoA: the same choice as the procedural hands).
- ``palm_extent``: (width, length) of the palm's collision geoms in the palm frame.

``HandSpec.builder`` returns a fresh ``mujoco.MjSpec`` parsed from the XML with those sites
added. Mesh paths resolve against the XML's folder, so the spec compiles from any working
directory and can be attached into a scene with
``scene.attach(hand.mjspec(), frame=scene.worldbody.add_frame(...), prefix="")`` (names stay
unchanged). The hand's ``<option>`` (e.g. Shadow's elliptic cones) is not carried by
``attach``; the scene sets its own.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from dexrl.models import hands

TIP_SITE = "{finger}_tip"
_FIX = (
    "set MENAGERIE_ROOT to a folder with a MuJoCo Menagerie checkout, "
    "or install mujoco-menagerie with internet access"
)


class MenagerieNotFoundError(FileNotFoundError):
    """A Menagerie model's files could not be found (the message says how to fix it)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True)
class _Model:
    """How to read one Menagerie hand (worked out from its XML; checked in the tests)."""

    name: str
    palm_body: str
    palm_x: tuple[float, float, float]
    """The palm frame's x axis (little → thumb) in the palm body's frame."""
    palm_y: tuple[float, float, float]
    """The palm frame's y axis (wrist → fingers) in the palm body's frame."""
    fingers: dict[str, str]
    """Finger → root body; the finger is that body's subtree."""
    bases: dict[str, str] = field(default_factory=dict)
    """Finger → body whose position is the finger's base, where not the root body."""
    palm_joints: tuple[str, ...] = ()
    """Joints inside a finger whose actuators count for the palm."""
    xml: str = "right_hand.xml"


MODELS: dict[str, _Model] = {
    # rh_palm: x little → thumb, z toward the fingers, -y out of the palm (fingers curl to -y).
    "shadow_hand": _Model(
        name="shadow_hand",
        palm_body="rh_palm",
        palm_x=(1, 0, 0),
        palm_y=(0, 0, 1),
        fingers={
            "thumb": "rh_thbase",
            "index": "rh_ffknuckle",
            "middle": "rh_mfknuckle",
            "ring": "rh_rfknuckle",
            "little": "rh_lfmetacarpal",
        },
        bases={"little": "rh_lfknuckle"},
        palm_joints=("rh_LFJ5",),
    ),
    # palm: z toward the fingers, +y toward the index/thumb side, +x out of the palm.
    "wonik_allegro": _Model(
        name="wonik_allegro",
        palm_body="palm",
        palm_x=(0, 1, 0),
        palm_y=(0, 0, 1),
        fingers={
            "thumb": "th_base",
            "index": "ff_base",
            "middle": "mf_base",
            "ring": "rf_base",
        },
    ),
    # palm: x toward the fingers, +y toward the index/thumb side, -z out of the palm.
    "leap_hand": _Model(
        name="leap_hand",
        palm_body="palm",
        palm_x=(0, 1, 0),
        palm_y=(1, 0, 0),
        fingers={
            "thumb": "th_mp",
            "index": "if_bs",
            "middle": "mf_bs",
            "ring": "rf_bs",
        },
    ),
}


# ---------------------------------------------------------------------------------------------
# Finding the files
# ---------------------------------------------------------------------------------------------


def menagerie_root() -> Path | None:
    """The folder named by ``MENAGERIE_ROOT``, or None when it is unset."""
    root = os.environ.get("MENAGERIE_ROOT")
    return Path(root).expanduser() if root else None


def _not_found(name: str, why: str) -> MenagerieNotFoundError:
    return MenagerieNotFoundError(
        f"MuJoCo Menagerie model '{name}' could not be found: {why}. To fix: {_FIX}."
    )


def model_xml(name: str, *, download: bool = True) -> Path:
    """Path of hand ``name``'s XML; ``download=False`` never lets mujoco-menagerie fetch it."""
    model = MODELS[name]
    root = menagerie_root()
    if root is not None:
        xml = root / name / model.xml
        if not xml.is_file():
            raise _not_found(name, f"MENAGERIE_ROOT={root} holds no {name}/{model.xml}")
        return xml
    try:
        import mujoco_menagerie as mm
    except ImportError:
        raise _not_found(
            name,
            "MENAGERIE_ROOT is unset and the mujoco-menagerie package is not installed",
        ) from None
    try:
        robot = mm.get(name)
        if not download and not mm.Cache().is_cached(robot):
            raise _not_found(name, "mujoco-menagerie has not downloaded it yet")
        folder = Path(robot.path(progress=None))
    except MenagerieNotFoundError:
        raise
    except Exception as e:  # MenagerieError, DownloadError, OSError: no network, no cache
        raise _not_found(name, f"mujoco-menagerie could not provide it ({e})") from e
    xml = folder / model.xml
    if not xml.is_file():
        raise _not_found(name, f"mujoco-menagerie's copy at {folder} has no {model.xml}")
    return xml


def available(name: str) -> bool:
    """Whether hand ``name``'s files are on disk now (never downloads)."""
    try:
        model_xml(name, download=False)
    except (MenagerieNotFoundError, KeyError):
        return False
    return True


# ---------------------------------------------------------------------------------------------
# Measuring a model
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Site:
    body: str
    name: str
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


def _build(xml: Path, sites: Iterable[_Site]) -> mujoco.MjSpec:
    spec = mujoco.MjSpec.from_file(str(xml))
    for s in sites:
        body = spec.body(s.body)
        if body is None:
            raise ValueError(f"{xml}: no body '{s.body}' to hold site '{s.name}'")
        body.add_site(name=s.name, pos=list(s.pos), quat=list(s.quat), size=[0.004, 0, 0])
    return spec


def _compiled(spec: mujoco.MjSpec) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    return model, data


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(model, obj, i) or ""


def _body_id(model: mujoco.MjModel, name: str) -> int:
    i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if i < 0:
        raise ValueError(f"the hand model has no body '{name}'")
    return i


def _subtree(model: mujoco.MjModel, root: int) -> list[int]:
    out = [root]
    for b in range(root + 1, model.nbody):  # children come after their parents
        if model.body_parentid[b] in out:
            out.append(b)
    return out


def _collision_geoms(model: mujoco.MjModel, bodies: Iterable[int]) -> list[int]:
    bodies = set(bodies)
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies]
    solid = [g for g in geoms if model.geom_contype[g] or model.geom_conaffinity[g]]
    return solid or geoms


def _geom_points(model: mujoco.MjModel, g: int) -> np.ndarray:
    """Points bounding geom ``g`` in its own frame: mesh vertices, else its AABB corners."""
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        m = model.geom_dataid[g]
        adr, n = model.mesh_vertadr[m], model.mesh_vertnum[m]
        return np.asarray(model.mesh_vert[adr : adr + n], dtype=float)
    centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return centre + signs * half


def _world_points(model: mujoco.MjModel, data: mujoco.MjData, g: int) -> np.ndarray:
    return data.geom_xpos[g] + _geom_points(model, g) @ data.geom_xmat[g].reshape(3, 3).T


def _palm_rotation(m: _Model) -> np.ndarray:
    x = np.asarray(m.palm_x, dtype=float)
    y = np.asarray(m.palm_y, dtype=float)
    return np.column_stack([x, y, np.cross(x, y)])  # columns: palm axes in the body frame


def _quat(rot: np.ndarray) -> tuple[float, float, float, float]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, rot.reshape(-1))
    return tuple(float(v) for v in q)


def _palm_site(m: _Model, model: mujoco.MjModel) -> tuple[_Site, tuple[float, float]]:
    """The palm site (in the palm body) and the palm extent, from the palm's collision geoms."""
    palm = _body_id(model, m.palm_body)
    rot = _palm_rotation(m)
    boxes = []  # per geom: its points in palm axes (origin = palm body origin)
    for g in _collision_geoms(model, [palm]):
        gr = np.zeros(9)
        mujoco.mju_quat2Mat(gr, model.geom_quat[g])
        pts = model.geom_pos[g] + _geom_points(model, g) @ gr.reshape(3, 3).T
        boxes.append(pts @ rot)
    if not boxes:
        raise ValueError(f"{m.name}: palm body '{m.palm_body}' has no geoms")
    allpts = np.concatenate(boxes)
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    centre = (lo + hi) / 2
    # the grasping surface: the outermost point along the normal of the geoms in the middle
    # half of the palm's length (ignores blocks at the wrist and at the knuckles)
    length = hi[1] - lo[1]
    middle = [b for b in boxes if abs(b.mean(axis=0)[1] - centre[1]) <= length / 4] or boxes
    surface = max(float(b[:, 2].max()) for b in middle)
    pos_body = rot @ np.array([centre[0], centre[1], surface])
    site = _Site(m.palm_body, hands.PALM_SITE, tuple(float(v) for v in pos_body), _quat(rot))
    return site, (float(hi[0] - lo[0]), float(length))


def _ray(model: mujoco.MjModel, data: mujoco.MjData, g: int, pnt, vec) -> float:
    pnt, vec = np.asarray(pnt, dtype=float), np.asarray(vec, dtype=float)
    if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
        return mujoco.mj_rayMesh(model, data, g, pnt, vec)
    return mujoco.mju_rayGeom(
        data.geom_xpos[g], data.geom_xmat[g], model.geom_size[g], pnt, vec, model.geom_type[g]
    )


def _tip_site(model: mujoco.MjModel, data: mujoco.MjData, finger: str, distal_joint: int) -> _Site:
    """A site on the far end of the distal link (the body of ``distal_joint`` and its welded
    children), measured at q = 0.

    The link's direction ``u`` runs from the distal joint to the centroid of its collision-geom
    points, less its component along the joint axis (a phalanx extends across its flexion
    axis). The tip lies on the line along ``u`` through the middle of the link's last 5 mm,
    where that line leaves the geoms (a ray cast back onto them).
    """
    body = model.jnt_bodyid[distal_joint]
    jointed = set(int(b) for b in model.jnt_bodyid)
    link = [body] + [b for b in _subtree(model, body)[1:] if b not in jointed]
    geoms = _collision_geoms(model, link)
    if not geoms:
        raise ValueError(f"distal link of '{finger}' has no geoms")
    owner = np.concatenate([np.full(len(_geom_points(model, g)), g) for g in geoms])
    pts = np.concatenate([_world_points(model, data, g) for g in geoms])
    anchor, v = data.xanchor[distal_joint], data.xaxis[distal_joint]
    u = pts.mean(axis=0) - anchor
    u -= (u @ v) * v
    u /= np.linalg.norm(u)
    w = np.cross(u, v)
    s = (pts - anchor) @ u
    end = pts[s >= s.max() - 0.005]
    cv = ((end @ v).min() + (end @ v).max()) / 2 - anchor @ v
    cw = ((end @ w).min() + (end @ w).max()) / 2 - anchor @ w
    start = anchor + (s.max() + 0.01) * u + cv * v + cw * w
    hits = [t for t in (_ray(model, data, g, start, -u) for g in geoms) if t >= 0]
    tip = start - min(hits) * u if hits else start - 0.01 * u
    holder = int(model.geom_bodyid[owner[np.argmax(s)]])
    local = data.xmat[holder].reshape(3, 3).T @ (tip - data.xpos[holder])
    return _Site(
        _name(model, mujoco.mjtObj.mjOBJ_BODY, holder),
        TIP_SITE.format(finger=finger),
        tuple(float(x) for x in local),
    )


def load(name: str) -> hands.HandSpec:
    """Build hand ``name``'s HandSpec from its Menagerie XML (uncached; ``hands.get`` caches)."""
    if name not in MODELS:
        raise KeyError(f"unknown Menagerie hand '{name}'; known: {', '.join(MODELS)}")
    m = MODELS[name]
    xml = model_xml(name)
    model, data = _compiled(mujoco.MjSpec.from_file(str(xml)))
    J = mujoco.mjtObj.mjOBJ_JOINT

    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    joints = tuple(_name(model, J, j) for j in hinges)
    finger_of: dict[int, str] = {}
    for finger, root in m.fingers.items():
        bodies = set(_subtree(model, _body_id(model, root)))
        for j in hinges:
            if model.jnt_bodyid[j] in bodies:
                finger_of[j] = finger
    fingers = tuple(f for f in hands.FINGERS if f in m.fingers)
    finger_joints = {
        f: tuple(_name(model, J, j) for j in hinges if finger_of.get(j) == f) for f in fingers
    }
    wrist = tuple(_name(model, J, j) for j in hinges if j not in finger_of)
    if wrist:
        finger_joints["wrist"] = wrist

    # actuators, the joint each one drives, couplings
    actuators: list[str] = []
    doa: dict[str, int] = {f: 0 for f in fingers}
    couplings: list[tuple[str, str, float]] = []
    for a in range(model.nu):
        actuators.append(_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a))
        trn, target = model.actuator_trntype[a], int(model.actuator_trnid[a, 0])
        if trn == mujoco.mjtTrn.mjTRN_JOINT:
            driver = target
        elif trn == mujoco.mjtTrn.mjTRN_TENDON:
            adr, num = model.tendon_adr[target], model.tendon_num[target]
            members = [
                (int(model.wrap_objid[w]), float(model.wrap_prm[w]))
                for w in range(adr, adr + num)
                if model.wrap_type[w] == mujoco.mjtWrap.mjWRAP_JOINT
            ]
            if not members:
                raise ValueError(f"{name}: actuator {actuators[-1]} drives a tendon with no joint")
            driver, c0 = members[0]
            for j, c in members[1:]:
                couplings.append((_name(model, J, j), _name(model, J, driver), c / c0))
        else:
            raise ValueError(
                f"{name}: actuator {actuators[-1]} drives neither a joint nor a tendon"
            )
        jname = _name(model, J, driver)
        group = "palm" if jname in m.palm_joints else finger_of.get(driver, "wrist")
        doa[group] = doa.get(group, 0) + 1
    for e in range(model.neq):  # joint equalities: q1 = c0 + c1 q2 + ...
        if model.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT and model.eq_obj2id[e] >= 0:
            couplings.append(
                (
                    _name(model, J, int(model.eq_obj1id[e])),
                    _name(model, J, int(model.eq_obj2id[e])),
                    float(model.eq_data[e, 1]),
                )
            )

    joint_limits = {
        _name(model, J, j): (
            (float(model.jnt_range[j, 0]), float(model.jnt_range[j, 1]))
            if model.jnt_limited[j]
            else (-np.inf, np.inf)
        )
        for j in hinges
    }

    # sites: palm frame and fingertips (distal joint = the finger's deepest joint)
    palm_site, extent = _palm_site(m, model)
    sites = [palm_site]
    fingertips: dict[str, str] = {}
    for f in fingers:
        js = [j for j in hinges if finger_of.get(j) == f]
        distal = max(js, key=lambda j: (len(_ancestors(model, model.jnt_bodyid[j])), j))
        tip = _tip_site(model, data, f, distal)
        sites.append(tip)
        fingertips[f] = tip.name
    sites_t = tuple(sites)

    def builder() -> mujoco.MjSpec:
        return _build(xml, sites_t)

    # finger bases in the palm frame, measured on the finished hand
    model2, data2 = _compiled(builder())
    sid = mujoco.mj_name2id(model2, mujoco.mjtObj.mjOBJ_SITE, hands.PALM_SITE)
    p0, r0 = data2.site_xpos[sid], data2.site_xmat[sid].reshape(3, 3)
    bases = {}
    for f in fingers:
        b = _body_id(model2, m.bases.get(f, m.fingers[f]))
        bases[f] = tuple(float(v) for v in r0.T @ (data2.xpos[b] - p0))

    return hands.HandSpec(
        name=name,
        source="menagerie",
        fingers=fingers,
        joints=joints,
        finger_joints=finger_joints,
        actuators=tuple(actuators),
        doa_per_finger=doa,
        couplings=tuple(couplings),
        fingertips=fingertips,
        joint_limits=joint_limits,
        palm_site=hands.PALM_SITE,
        finger_bases=bases,
        palm_extent=extent,
        builder=builder,
    )


def _ancestors(model: mujoco.MjModel, body: int) -> list[int]:
    out = []
    while body > 0:
        body = int(model.body_parentid[body])
        out.append(body)
    return out


def _factory(name: str) -> Callable[[], hands.HandSpec]:
    return lambda: load(name)


for _name_ in MODELS:
    hands.register(_name_, _factory(_name_), overwrite=True)
