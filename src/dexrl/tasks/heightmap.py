"""RGB-D → point cloud → orthographic height map (docs/tasks/grasp.md "Height map").

A rendered depth image is back-projected with the camera's intrinsics (pinhole, from MuJoCo's
``fovy``) and extrinsics (its pose in the world) into world points; the points above the
workspace are binned into a ``size × size`` grid of ``resolution`` m cells, each cell keeping
the highest point's height above the table and its colour. All of it is batched torch
(``scatter_reduce``), no per-pixel Python.

Pixel convention of the height map: row 0 is the workspace's +y edge, column 0 its −x edge, so
that cell (r, c) covers world x = x_min + (c + ½)·res, y = y_max − (r + ½)·res — the top-down
camera's own image orientation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
import torch


@dataclass(frozen=True)
class Camera:
    """A pinhole camera: intrinsics (px) and its pose in the world (MuJoCo/OpenGL axes: x right,
    y up, looking along −z)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    pos: np.ndarray
    """[3] position in the world (m)."""
    rot: np.ndarray
    """[3, 3] camera → world rotation (columns: the camera's x, y, z axes in the world)."""

    @staticmethod
    def from_mujoco(model: mujoco.MjModel, data: mujoco.MjData, name: str, width: int,
                    height: int) -> Camera:  # fmt: skip
        """Camera ``name`` of a model (its pose from ``data``, after ``mj_forward``)."""
        cam = model.camera(name)
        f = 0.5 * height / math.tan(math.radians(float(cam.fovy[0])) / 2)
        return Camera(width, height, f, f, width / 2, height / 2,
                      data.cam_xpos[cam.id].copy(), data.cam_xmat[cam.id].reshape(3, 3).copy())  # fmt: skip


def depth_to_points(depth: torch.Tensor, cam: Camera) -> torch.Tensor:
    """depth [H, W] (m along the optical axis, MuJoCo's depth rendering) → world points
    [H·W, 3]."""
    h, w = depth.shape
    dt = depth.dtype
    v, u = torch.meshgrid(torch.arange(h, dtype=dt), torch.arange(w, dtype=dt), indexing="ij")
    x = (u + 0.5 - cam.cx) / cam.fx * depth
    y = -(v + 0.5 - cam.cy) / cam.fy * depth  # image rows go down, camera y goes up
    pts = torch.stack((x, y, -depth), -1).reshape(-1, 3)
    rot = torch.as_tensor(cam.rot, dtype=dt)
    return pts @ rot.T + torch.as_tensor(cam.pos, dtype=dt)


@dataclass(frozen=True)
class Grid:
    """The height map's grid over the workspace."""

    x_min: float
    y_max: float
    size: int = 224
    resolution: float = 0.002

    @staticmethod
    def centred(center: tuple[float, float], size: int = 224, resolution: float = 0.002) -> Grid:
        half = size * resolution / 2
        return Grid(center[0] - half, center[1] + half, size, resolution)

    def cell_of(self, x, y):
        """(row, col) of world (x, y): floats or numpy arrays → int64 arrays, torch tensors →
        long tensors (they may fall outside the grid; see :meth:`inside`)."""
        if isinstance(x, torch.Tensor):
            col = torch.floor((x - self.x_min) / self.resolution).long()
            row = torch.floor((self.y_max - y) / self.resolution).long()
            return row, col
        col = np.floor((np.asarray(x) - self.x_min) / self.resolution).astype(np.int64)
        row = np.floor((self.y_max - np.asarray(y)) / self.resolution).astype(np.int64)
        return row, col

    def inside(self, row, col):
        """Whether cells (row, col) lie on the grid (element-wise)."""
        return (row >= 0) & (row < self.size) & (col >= 0) & (col < self.size)

    def world_of(self, row, col) -> tuple[np.ndarray, np.ndarray]:
        """World (x, y) of the centre of cell (row, col)."""
        x = self.x_min + (np.asarray(col) + 0.5) * self.resolution
        y = self.y_max - (np.asarray(row) + 0.5) * self.resolution
        return x, y


def heightmap(points: torch.Tensor, colors: torch.Tensor, grid: Grid,
              table_z: float = 0.0) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    """Orthographic projection of points [P, 3] with colours [P, 3] (uint8) onto ``grid``:
    (height [S, S] float32, m above ``table_z``, 0 where no point fell; colour [S, S, 3] uint8
    of each cell's highest point)."""
    s = grid.size
    row, col = grid.cell_of(points[:, 0], points[:, 1])
    z = (points[:, 2] - table_z).float()
    keep = grid.inside(row, col) & torch.isfinite(z)
    row, col, z, colors = row[keep], col[keep], z[keep].clamp(min=0.0), colors[keep]
    cell = row * s + col
    height = torch.zeros(s * s, dtype=torch.float32)
    height = height.scatter_reduce(0, cell, z, reduce="amax", include_self=True)
    top = z >= height[cell] - 1e-6
    color = torch.zeros(s * s, 3, dtype=torch.uint8)
    # a cell no point reached (beside a tall object, hidden from the perspective camera)
    # stays black at height 0
    color[cell[top]] = colors[top]
    return height.reshape(s, s), color.reshape(s, s, 3)


class HeightMapCamera:
    """Renders the scene's top-down camera offscreen (EGL) and makes the height map."""

    def __init__(self, model: mujoco.MjModel, camera: str, resolution: int, grid: Grid,
                 groups: tuple[int, ...] = (0, 1)) -> None:  # fmt: skip
        self.model, self.camera_name, self.grid = model, camera, grid
        self.renderer = mujoco.Renderer(model, height=resolution, width=resolution)
        self.resolution = resolution
        # only the geom groups of the table and the objects: the robot's meshes (Menagerie's
        # groups 2 and 3) are out of the camera's view between attempts anyway, and drawing
        # them cost most of a software (EGL without a GPU) render; no shadows, no reflections
        self.option = mujoco.MjvOption()
        self.option.geomgroup[:] = 0
        for g in groups:
            self.option.geomgroup[g] = 1
        flags = self.renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0

    def render(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(colour [H, W, 3] uint8, depth [H, W] float32 m) of the camera."""
        r = self.renderer
        r.update_scene(data, camera=self.camera_name, scene_option=self.option)
        r.disable_depth_rendering()
        rgb = r.render().copy()
        r.enable_depth_rendering()
        depth = r.render().copy()
        r.disable_depth_rendering()
        return rgb, depth.astype(np.float32)

    def observe(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(colour [S, S, 3] uint8, height [S, S] float32) height map of the scene now."""
        rgb, depth = self.render(data)
        cam = Camera.from_mujoco(self.model, data, self.camera_name, self.resolution,
                                 self.resolution)  # fmt: skip
        pts = depth_to_points(torch.from_numpy(depth).double(), cam)
        h, c = heightmap(pts, torch.from_numpy(rgb).reshape(-1, 3), self.grid)
        return c.numpy(), h.numpy()

    def close(self) -> None:
        self.renderer.close()
