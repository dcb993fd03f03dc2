"""Measuring a Menagerie hand model: its palm frame, fingertips and the sites dexrl adds.

A model is measured at q = 0 from its collision geoms (mesh vertices, else each geom's
bounding box): :func:`_palm_site` places the shared ``palm`` site and gives the palm's extent,
:func:`_tip_site` places a ``<finger>_tip`` site at the far end of each distal link, and
:func:`_build` parses the XML into a ``mujoco.MjSpec`` with those sites added.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from dexrl.models.anatomy import PALM_SITE
from dexrl.models.menagerie_files import _Model

TIP_SITE = "{finger}_tip"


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
    site = _Site(m.palm_body, PALM_SITE, tuple(float(v) for v in pos_body), _quat(rot))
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


def _ancestors(model: mujoco.MjModel, body: int) -> list[int]:
    out = []
    while body > 0:
        body = int(model.body_parentid[body])
        out.append(body)
    return out
