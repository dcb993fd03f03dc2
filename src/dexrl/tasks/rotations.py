"""Batched quaternion maths (MuJoCo's ``wxyz``), torch.

PyTorch has no quaternion module and these are five lines each; MuJoCo's ``mju_*`` act on
one quaternion at a time, so they cannot serve the batched hot path.
"""

from __future__ import annotations

import numpy as np
import torch


def quat_mul(a, b):
    """a, b: [..., 4] → a ⊗ b: [..., 4]; torch tensors or numpy arrays (the result is alike)."""
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    stack = np.stack if isinstance(a, np.ndarray) else torch.stack
    return stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        -1,
    )


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    """q: [..., 4] → q⁻¹ for unit q: [..., 4]."""
    return q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=q.dtype, device=q.device)


def quat_angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle between orientations, a, b: [..., 4] → [...] in [0, π].

    Δθ = 2·arcsin(min(1, ‖vec(a ⊗ b⁻¹)‖)) — the paper's formula with its erratum fixed (min, not max; docs/tasks/reorient.md).
    """
    vec = quat_mul(a, quat_conj(b))[..., 1:]
    return 2.0 * torch.asin(torch.clamp(torch.linalg.vector_norm(vec, dim=-1), max=1.0))


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate v: [..., 3] by unit q: [..., 4] → [..., 3]."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * torch.cross(u, v, dim=-1)
    return v + w * t + torch.cross(u, t, dim=-1)


def random_quat(
    n: int, generator: torch.Generator, dtype=torch.float64, device=None
) -> torch.Tensor:
    """n orientations uniform on SO(3) (Shoemake's method) → [n, 4], w ≥ 0."""
    u = torch.rand((n, 3), generator=generator, dtype=dtype, device=device or generator.device)
    r1 = torch.sqrt(1 - u[:, 0])
    r2 = torch.sqrt(u[:, 0])
    t1 = 2 * torch.pi * u[:, 1]
    t2 = 2 * torch.pi * u[:, 2]
    q = torch.stack(
        (r2 * torch.cos(t2), r1 * torch.sin(t1), r1 * torch.cos(t1), r2 * torch.sin(t2)), -1
    )
    return q * torch.where(q[:, :1] < 0, -1.0, 1.0).to(dtype)


def axis_angle_quat(axis: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Quaternions [..., 4] (wxyz) of turns by ``angle`` [...] (rad) about ``axis`` [..., 3]
    (any length: normalised here)."""
    axis = axis / axis.norm(dim=-1, keepdim=True).clamp(min=1e-9)
    half = (angle / 2)[..., None]
    return torch.cat((torch.cos(half), torch.sin(half) * axis), -1)


def quat_matrix(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (wxyz) [..., 4] → rotation matrices [..., 3, 3]."""
    w, x, y, z = q.unbind(-1)
    return torch.stack(
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
         2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
         2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
        -1,
    ).reshape(*q.shape[:-1], 3, 3)  # fmt: skip


def rotvec_matrix(omega: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (axis × angle, rad) [..., 3] → rotation matrices [..., 3, 3]."""
    return quat_matrix(axis_angle_quat(omega, omega.norm(dim=-1)))


def yaw_quat(angle: torch.Tensor) -> torch.Tensor:
    """Quaternions [n, 4] (wxyz) of turns by ``angle`` [n] (rad) about z."""
    axis = torch.zeros((angle.shape[0], 3), dtype=angle.dtype, device=angle.device)
    axis[:, 2] = 1.0
    return axis_angle_quat(axis, angle)


def turn_between(current: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The shortest world-frame turn from ``current`` to ``target`` ([n, 4] wxyz each): its
    angle [n] in [0, π] (rad) and unit axis [n, 3] (any unit axis where the angle is 0)."""
    r = quat_mul(target, quat_conj(current))
    r = r * torch.where(r[:, :1] < 0, -1.0, 1.0).to(r.dtype)  # the shorter way round
    v = r[:, 1:]
    norm = v.norm(dim=-1)
    return 2.0 * torch.atan2(norm, r[:, 0]), v / norm[:, None].clamp(min=1e-12)


def toward_quat(current: torch.Tensor, target: torch.Tensor, max_angle: float) -> torch.Tensor:
    """Orientations [n, 4] (wxyz) on the shortest rotation from ``current`` to ``target``
    ([n, 4] each), at most ``max_angle`` (rad) from ``current``: ``target`` itself where it
    is within ``max_angle``, else the point of the geodesic that far along (a "carrot")."""
    angle, axis = turn_between(current, target)
    far = angle > max_angle
    if not far.any():
        return target
    step = quat_mul(axis_angle_quat(axis, torch.full_like(angle, max_angle)), current)
    return torch.where(far[:, None], step, target)


def turned_quat(
    current: torch.Tensor, lo: float, hi: float, generator: torch.Generator
) -> torch.Tensor:
    """Orientations [n, 4] (wxyz) ``current`` turned about uniformly random axes by angles
    U(lo, hi) (rad): a target curriculum's targets near the current orientation."""
    n, dev = current.shape[0], current.device
    angle = lo + (hi - lo) * torch.rand(n, generator=generator, device=dev)
    axis = torch.randn((n, 3), generator=generator, device=dev)
    return quat_mul(axis_angle_quat(axis, angle), current)
