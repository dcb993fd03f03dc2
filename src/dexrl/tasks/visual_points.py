"""Visual Dexterity's stage-1 observation: synthetic point clouds, with no rendering.

Points are sampled once on the surface of every geom of the hand (in its body's frame) and
of every object shape (in the object's frame). At each step they are moved by the bodies'
poses: one batched rotation and translation over [N, P, 3], the paper's "matrix product".
The goal cloud is the object's points in the target orientation, placed at a fixed point
of the workspace (``goal_pos``; the student does not know where the object is). Every point carries a fourth value, its source: 0 hand, 1 object, 2 goal. Points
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
    target_quat [N, 4], shape [N], generator, scale [N] | None)`` → [N, P, 4] (x, y, z, source),
    P = n_hand + 2·n_object.
    """

    def __init__(self, model: mujoco.MjModel, root_body: int, shapes, base_pos, base_quat, *,
                 n_hand: int = 128, n_object: int = 128, noise: float = 0.0, seed: int = 0,
                 goal_pos=(0.0, 0.0, 0.03), device="cpu") -> None:  # fmt: skip
        dev = torch.device(device)
        local, bodies = hand_points(model, root_body, n_hand, seed)
        self.hand_local = torch.as_tensor(local, device=dev)
        self.hand_body = torch.as_tensor(bodies, device=dev)
        obj = [objects_mod.surface_points(s, n_object, seed=seed) for s in shapes]
        self.object_local = torch.as_tensor(np.stack(obj), dtype=torch.float32, device=dev)
        self.base_pos = torch.as_tensor(base_pos, dtype=torch.float32, device=dev)
        r = torch.as_tensor(_quat_mat(base_quat), dtype=torch.float32, device=dev)
        self.base_rot_t = r.T  # world → base: R^T (p − t)
        self.goal_pos = torch.as_tensor(goal_pos, dtype=torch.float32, device=dev)
        self.noise = float(noise)
        self.n_points = n_hand + 2 * n_object
        self.device = dev

    def hand(self, xpos, xquat) -> torch.Tensor:
        """The hand's points [N, n_hand, 3] (world), from the bodies' poses (forward
        kinematics)."""
        b = self.hand_body
        n = xpos.shape[0]
        return quat_rotate(xquat[:, b].float(), self.hand_local.expand(n, -1, -1)) + xpos[:, b]

    def local(self, shape, scale=None) -> torch.Tensor:
        """The object's points [N, n_object, 3] in its own frame, for shape ids [N] at scales
        [N] (None: 1)."""
        local = self.object_local[shape]
        return local if scale is None else local * scale[:, None, None]

    def goal(self, target_quat, shape, scale=None) -> torch.Tensor:
        """The goal's points [N, n_object, 3] (world): the object in the target orientation."""
        local = self.local(shape, scale)
        k = local.shape[1]
        return quat_rotate(target_quat[:, None].expand(-1, k, -1), local) + self.goal_pos

    def to_base(self, pts: torch.Tensor) -> torch.Tensor:
        """World points [..., 3] → the hand's base frame."""
        return (pts - self.base_pos) @ self.base_rot_t.T

    def __call__(self, xpos, xquat, obj_pos, obj_quat, target_quat, shape, generator=None,
                 scale=None):  # fmt: skip
        local = self.local(shape, scale)  # [N, K, 3]
        k = local.shape[1]
        obj = quat_rotate(obj_quat[:, None].expand(-1, k, -1), local) + obj_pos[:, None]
        return self._assemble(xpos, xquat, obj, target_quat, shape, generator, scale)

    def placed(self, xpos, xquat, obj_rot, obj_pos, target_quat, shape, generator=None,
               scale=None):  # fmt: skip
        """As calling it, the object's points posed by rotation matrices ``obj_rot`` [N, 3, 3]
        (an estimate of its pose: stage 2's fit, ``depth_fit``) rather than quaternions."""
        obj = self.local(shape, scale) @ obj_rot.transpose(-1, -2) + obj_pos[:, None]
        return self._assemble(xpos, xquat, obj, target_quat, shape, generator, scale)

    def _assemble(self, xpos, xquat, obj, target_quat, shape, generator, scale):
        n, k = obj.shape[:2]
        hand = self.hand(xpos, xquat)
        pts = torch.cat((hand, obj), 1)
        if self.noise > 0:
            pts = pts + self.noise * torch.randn(pts.shape, generator=generator,
                                                 device=pts.device)  # fmt: skip
        pts = self.to_base(torch.cat((pts, self.goal(target_quat, shape, scale)), 1))
        src = torch.cat((torch.full((hand.shape[1],), SOURCE_HAND),
                         torch.full((k,), SOURCE_OBJECT),
                         torch.full((k,), SOURCE_GOAL))).to(pts.device)  # fmt: skip
        return torch.cat((pts, src.expand(n, -1)[..., None]), -1)


class DepthClouds:
    """Stage 2: the depth camera's rendered points (occluded and noisy), back-projected with
    the camera's intrinsics and extrinsics, plus the hand's points from forward kinematics
    and the goal's, in the base frame.

    ``__call__(sim, clouds, target_quat, shape, generator)`` → [N, n_camera + n_hand +
    n_object, 4] (x, y, z, source: camera points carry :data:`SOURCE_OBJECT`). Rendering is
    one world at a time (MuJoCo's OpenGL renderer, EGL headless): each world's own model
    fields (its object) are copied into the renderer's model, its state into one MjData, then
    forward kinematics and the camera pose. Only geom groups 0 and 1 are drawn: the target
    marker (group 2) is a picture for videos, not something a camera sees. Pixels farther
    than ``max_depth`` (the background) are dropped, ``dropout`` of the rest at random, and
    depth gets N(0, ``depth_noise``²) noise.

    Unsegmented (``segment=False``, the paper's input), the camera points are drawn from every
    pixel left: table, hand and object alike. With ``segment=True`` a point is dropped when it
    lies within ``segment_margin`` of a geom the robot knows without seeing it: the table,
    the object's support and the hand's own geoms, posed by forward kinematics
    (:func:`off_known_geoms`). What is left is the object as the camera sees it, partial
    and noisy, as a real system's workspace crop and robot mask give it; the students'
    classical rotation estimate (``point_goal_rotation``) needs the object's points apart.
    ``n_camera`` points are drawn from what is left (repeated when fewer remain; zeros when
    none does).
    """

    def __init__(self, model: mujoco.MjModel, camera: str, *, width: int = 80, height: int = 60,
                 n_camera: int = 256, depth_noise: float = 0.002, dropout: float = 0.1,
                 max_depth: float = 0.6, segment: bool = False, segment_margin: float = 0.008,
                 object_body: int = -1) -> None:  # fmt: skip
        import copy

        self.model = copy.copy(model)
        self.data = mujoco.MjData(self.model)
        self.cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if self.cam < 0:
            raise KeyError(f"model has no camera named '{camera}'")
        self.width, self.height = int(width), int(height)
        self.renderer = mujoco.Renderer(self.model, height=self.height, width=self.width)
        self.renderer.enable_depth_rendering()
        self.scene_option = mujoco.MjvOption()
        self.scene_option.geomgroup[2:] = 0
        fovy = np.radians(model.cam_fovy[self.cam])
        f = 0.5 * self.height / np.tan(0.5 * fovy)
        u, v = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        # a MuJoCo camera looks along its −z, x right, y up; image rows run downward
        rays = np.stack(((u - 0.5 * self.width) / f, -(v - 0.5 * self.height) / f,
                         -np.ones_like(u)), -1).reshape(-1, 3)  # fmt: skip
        self.rays = torch.as_tensor(rays, dtype=torch.float32)
        self.n_camera, self.depth_noise = int(n_camera), float(depth_noise)
        self.dropout, self.max_depth = float(dropout), float(max_depth)
        self.segment, self.segment_margin = bool(segment), float(segment_margin)
        self.last_counts = torch.zeros(0, dtype=torch.long)
        if self.segment and object_body < 0:
            raise ValueError("segment=True needs object_body, the body the camera looks for")
        # the geoms the camera draws, but the object's; largest first (:func:`off_known_geoms`)
        drawn = np.asarray(self.scene_option.geomgroup)[model.geom_group] > 0
        known = np.flatnonzero(drawn & (model.geom_bodyid != object_body))
        self.known = known[np.argsort(-model.geom_rbound[known], kind="stable")]

    def render_depth(self, sim, world: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World ``world``'s depth image [H, W] (m) and the camera's pose (pos [3], R [3, 3])."""
        m, d = sim.get_model(world, out=self.model), self.data
        d.qpos[:] = sim.qpos[world].numpy()
        d.mocap_pos[:] = sim.mocap_pos[world].numpy()
        d.mocap_quat[:] = sim.mocap_quat[world].numpy()
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        self.renderer.update_scene(d, camera=self.cam, scene_option=self.scene_option)
        depth = self.renderer.render()
        return depth, d.cam_xpos[self.cam].copy(), d.cam_xmat[self.cam].reshape(3, 3).copy()

    def camera_points(self, sim, generator: torch.Generator | None = None) -> torch.Tensor:
        """[N, n_camera, 3] world points seen by the camera in every world (with ``segment``,
        only those off every known geom). ``last_counts`` [N] keeps how many pixels each
        world's points were drawn from."""
        n = sim.num_worlds
        out = torch.zeros((n, self.n_camera, 3))
        self.last_counts = torch.zeros(n, dtype=torch.long)
        for w in range(n):
            depth, pos, rot = self.render_depth(sim, w)
            z = torch.as_tensor(depth.reshape(-1), dtype=torch.float32)
            keep = z < self.max_depth
            if self.dropout > 0:
                keep &= torch.rand(z.shape, generator=generator) >= self.dropout
            idx = keep.nonzero().flatten()
            count = idx.numel()
            if count == 0:
                continue
            if not self.segment:  # draw first: only the drawn pixels need noise and a ray
                idx = idx[self._draw(count, generator)]
            zz = z[idx]
            if self.depth_noise > 0:
                zz = zz + self.depth_noise * torch.randn(zz.shape, generator=generator)
            pts = self._to_world(self.rays[idx] * zz[:, None], pos, rot)
            if self.segment:  # the noisy points are what is segmented, as a real camera's
                pts = pts[torch.as_tensor(off_known_geoms(self.model, self.data, self.known,
                                                          pts.numpy(), self.segment_margin))]  # fmt: skip
                count = pts.shape[0]
                if count:
                    pts = pts[self._draw(count, generator)]
            self.last_counts[w] = count
            if count:
                out[w] = pts
        return out

    @staticmethod
    def _to_world(cam: torch.Tensor, pos, rot) -> torch.Tensor:
        """Camera-frame points [P, 3] → the world, by the camera's pose (pos [3], R [3, 3])."""
        return cam @ torch.as_tensor(rot, dtype=torch.float32).T + torch.as_tensor(
            pos, dtype=torch.float32
        )

    def _draw(self, count: int, generator) -> torch.Tensor:
        """``n_camera`` indices into ``count`` candidates, with repetition."""
        return torch.randint(0, count, (self.n_camera,), generator=generator)

    def __call__(self, sim, clouds: SyntheticClouds, target_quat, shape, generator=None,
                 scale=None):  # fmt: skip
        n = sim.num_worlds
        cam = self.camera_points(sim, generator).to(clouds.device)
        hand = clouds.hand(sim.xpos.float(), sim.xquat.float())
        goal = clouds.goal(target_quat, shape, scale)
        pts = clouds.to_base(torch.cat((cam, hand, goal), 1))
        src = torch.cat((torch.full((cam.shape[1],), SOURCE_OBJECT),
                         torch.full((hand.shape[1],), SOURCE_HAND),
                         torch.full((goal.shape[1],), SOURCE_GOAL))).to(pts.device)  # fmt: skip
        return torch.cat((pts, src.expand(n, -1)[..., None]), -1)

    def close(self) -> None:
        self.renderer.close()


def off_known_geoms(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray,
                    pts: np.ndarray, margin: float) -> np.ndarray:  # fmt: skip
    """[P] bool: whether each world point lies farther than ``margin`` (m) from every geom of
    ``geoms``, posed as ``data`` has them (after forward kinematics). The signed distance is
    exact for spheres, capsules, cylinders, boxes and planes; other types (meshes,
    ellipsoids) use their bounding sphere. The geoms are taken in the order given and each
    drops the points it claims: given largest first (as :class:`DepthClouds` keeps them),
    the table, which most pixels show, leaves few to the hand's geoms.

    Written here because MuJoCo measures distances between geoms (``mj_geomDistance``) and
    along rays, not from a cloud of points to a geom; this is the few lines of signed
    distances of primitives, vectorised over the points."""
    alive = np.arange(len(pts))
    for g in geoms:
        if alive.size == 0:
            break
        size = model.geom_size[g]
        local = (pts[alive] - data.geom_xpos[g]) @ data.geom_xmat[g].reshape(3, 3)  # → geom
        t = model.geom_type[g]
        if t == mujoco.mjtGeom.mjGEOM_SPHERE:
            d = np.sqrt((local**2).sum(1)) - size[0]
        elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            dz = np.abs(local[:, 2]) - size[1]
            d = np.sqrt((local[:, :2] ** 2).sum(1) + np.maximum(dz, 0) ** 2) - size[0]
        elif t == mujoco.mjtGeom.mjGEOM_CYLINDER:
            qr = np.sqrt((local[:, :2] ** 2).sum(1)) - size[0]
            qz = np.abs(local[:, 2]) - size[1]
            d = np.hypot(np.maximum(qr, 0), np.maximum(qz, 0)) + np.minimum(np.maximum(qr, qz), 0)
        elif t == mujoco.mjtGeom.mjGEOM_BOX:
            q = np.abs(local) - size
            d = np.sqrt((np.maximum(q, 0) ** 2).sum(1)) + np.minimum(q.max(1), 0)
        elif t == mujoco.mjtGeom.mjGEOM_PLANE:
            d = local[:, 2]
        else:
            d = np.sqrt((local**2).sum(1)) - model.geom_rbound[g]
        alive = alive[d > margin]
    out = np.zeros(len(pts), dtype=bool)
    out[alive] = True
    return out
