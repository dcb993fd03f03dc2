"""Visual Dexterity's stage-1 observation: synthetic point clouds, with no rendering.

Points are sampled once on the surface of every geom of the hand (in its body's frame) and
of every object shape (in the object's frame). At each step they are moved by the bodies'
poses: one batched rotation and translation over [N, P, 3], the paper's "matrix product".
The goal cloud is the object's points in the target orientation, placed at the object's
position. Every point carries a fourth value, its source: 0 hand, 1 object, 2 goal. Points
are expressed in the hand's base frame (the robot's base frame of the paper).

Written here rather than taken from a library: the sampling is trimesh's
(``trimesh.sample.sample_surface``), but moving a fixed point set by per-world body poses in
batched torch is a few lines that no maintained library offers for MuJoCo.
"""

from __future__ import annotations

import mujoco
import numpy as np
import torch
import trimesh

from dexrl.models import objects as objects_mod
from dexrl.tasks.rotations import quat_rotate

SOURCE_HAND, SOURCE_OBJECT, SOURCE_GOAL = 0.0, 1.0, 2.0


def _geom_mesh(gtype: int, size: np.ndarray) -> trimesh.Trimesh:
    g = mujoco.mjtGeom
    if gtype == g.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=float(size[0]))
    if gtype == g.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * float(size[1]), radius=float(size[0]))
    if gtype == g.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=float(size[0]), height=2 * float(size[1]))
    if gtype == g.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * np.asarray(size[:3], dtype=float))
    raise ValueError(f"no point sampling for geom type {g(gtype).name}")


def _quat_mat(q) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(q, dtype=float))
    return mat.reshape(3, 3)


def hand_points(model: mujoco.MjModel, root_body: int, n: int, seed: int = 0):
    """``n`` points on the surfaces of the geoms of the subtree of ``root_body`` (the hand),
    split over the geoms by area → (local points [n, 3] in their bodies' frames, body ids
    [n])."""
    rng = np.random.default_rng(seed)
    geoms = [g for g in range(model.ngeom) if model.body_rootid[model.geom_bodyid[g]] == root_body]
    meshes = [_geom_mesh(model.geom_type[g], model.geom_size[g]) for g in geoms]
    area = np.array([m.area for m in meshes])
    counts = np.floor(n * area / area.sum()).astype(int)
    counts[np.argsort(-area)[: n - counts.sum()]] += 1
    pts, bodies = [], []
    for g, mesh, k in zip(geoms, meshes, counts, strict=True):
        if k == 0:
            continue
        p, _ = trimesh.sample.sample_surface(mesh, int(k), seed=int(rng.integers(1 << 31)))
        p = p @ _quat_mat(model.geom_quat[g]).T + model.geom_pos[g]  # geom → body frame
        pts.append(p)
        bodies.append(np.full(int(k), model.geom_bodyid[g]))
    return np.concatenate(pts).astype(np.float32), np.concatenate(bodies)


class SyntheticClouds:
    """The hand's, the object's and the goal's points of N worlds, in the base frame.

    ``__call__(xpos [N, nbody, 3], xquat [N, nbody, 4], obj_pos [N, 3], obj_quat [N, 4],
    target_quat [N, 4], shape [N])`` → [N, P, 4] (x, y, z, source), P = n_hand + 2·n_object.
    """

    def __init__(self, model: mujoco.MjModel, root_body: int, shapes, base_pos, base_quat, *,
                 n_hand: int = 128, n_object: int = 128, noise: float = 0.0, seed: int = 0,
                 device="cpu") -> None:  # fmt: skip
        dev = torch.device(device)
        local, bodies = hand_points(model, root_body, n_hand, seed)
        self.hand_local = torch.as_tensor(local, device=dev)
        self.hand_body = torch.as_tensor(bodies, device=dev)
        obj = [objects_mod.surface_points(s, n_object, seed=seed) for s in shapes]
        self.object_local = torch.as_tensor(np.stack(obj), dtype=torch.float32, device=dev)
        self.base_pos = torch.as_tensor(base_pos, dtype=torch.float32, device=dev)
        r = torch.as_tensor(_quat_mat(base_quat), dtype=torch.float32, device=dev)
        self.base_rot_t = r.T  # world → base: R^T (p − t)
        self.noise = float(noise)
        self.n_points = n_hand + 2 * n_object
        self.device = dev

    def __call__(self, xpos, xquat, obj_pos, obj_quat, target_quat, shape, generator=None):
        n = obj_pos.shape[0]
        b = self.hand_body
        hand = quat_rotate(xquat[:, b].float(), self.hand_local.expand(n, -1, -1)) + xpos[:, b]
        local = self.object_local[shape]  # [N, K, 3]
        k = local.shape[1]
        obj = quat_rotate(obj_quat[:, None].expand(-1, k, -1), local) + obj_pos[:, None]
        goal = quat_rotate(target_quat[:, None].expand(-1, k, -1), local) + obj_pos[:, None]
        pts = torch.cat((hand.float(), obj, goal), 1)
        if self.noise > 0:
            pts = pts + self.noise * torch.randn(pts.shape, generator=generator,
                                                 device=pts.device)  # fmt: skip
        pts = (pts - self.base_pos) @ self.base_rot_t.T
        src = torch.cat((torch.full((b.numel(),), SOURCE_HAND), torch.full((k,), SOURCE_OBJECT),
                         torch.full((k,), SOURCE_GOAL))).to(pts.device)  # fmt: skip
        return torch.cat((pts, src.expand(n, -1)[..., None]), -1)
