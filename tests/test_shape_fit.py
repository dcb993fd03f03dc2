"""Stage 2's pose fit (dexrl.tasks.shape_fit) and the env's ``depth_fit`` observation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

import dexrl  # noqa: F401  (registers the envs)
from dexrl import registry
from dexrl.learners.point_student import rotation_angle
from dexrl.models import objects as objects_mod
from dexrl.tasks.rotations import rotvec_matrix
from dexrl.tasks.shape_fit import ShapeFit
from dexrl.tasks.visual_reorient import VisualReorientConfig


def _angle(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return rotation_angle(a.transpose(-1, -2) @ b)


def _partial_views(shapes, ids, seed: int, noise: float = 0.001, n: int = 128):
    """One side of each shape (the points facing a random direction, as a camera sees it),
    turned and moved at random, with Gaussian noise: (points [B, n, 3], R [B, 3, 3], t [B, 3])."""
    g = torch.Generator().manual_seed(seed)
    pts, rots, ts = [], [], []
    for i in ids:
        local = torch.as_tensor(objects_mod.surface_points(shapes[i], 1024, seed=seed)).float()
        view = torch.randn(3, generator=g)
        side = local[(local - local.mean(0)) @ view > 0]
        side = side[torch.randint(0, len(side), (n,), generator=g)]
        r = rotvec_matrix(torch.randn(3, generator=g) * 2.0)
        t = 0.05 * torch.randn(3, generator=g)
        pts.append(side @ r.T + t + noise * torch.randn(side.shape, generator=g))
        rots.append(r)
        ts.append(t)
    return torch.stack(pts), torch.stack(rots), torch.stack(ts)


def test_fit_recovers_the_pose_of_a_partial_view():
    """Half of each of 8 training shapes, turned and moved at random (1 mm noise): the fit
    finds the rotation within 0.1 rad in at least 7 of 8 and its residual is about the
    noise there. Given the true pose as the last fit, it stays near it (within 0.1 rad in 7
    of 8; a view that leaves a turn unseen, as a round side's about its axis, lets it slide)."""
    shapes = objects_mod.objects("all", seed=0)
    train = [i for i, s in enumerate(shapes) if s.split == "train"][:8]
    pts, rot, t = _partial_views(shapes, train, seed=3)
    ids, scale = torch.as_tensor(train), torch.ones(len(train))
    counts = torch.full((len(train),), pts.shape[1])
    fit = ShapeFit(shapes, starts=64, rounds=3, seed=0)
    r, tt, res = fit.fit(pts, counts, ids, scale)
    err = _angle(r, rot)
    ok = err < 0.1
    assert int(ok.sum()) >= 7, err
    assert bool((res[ok] < 0.003).all()), res
    assert bool(((tt - t).norm(dim=-1)[ok] < 0.005).all())
    valid = torch.ones(len(train), dtype=torch.bool)
    r2, _, _ = ShapeFit(shapes, starts=8, rounds=1, seed=1).fit(pts, counts, ids, scale,
                                                                (rot, t, valid))  # fmt: skip
    err2 = _angle(r2, rot)
    assert int((err2 < 0.1).sum()) >= 7 and bool((err2 < 0.25).all()), err2


def test_fit_without_points_keeps_the_last_fit():
    """A world whose camera sees none of its object keeps the last fit (the identity without
    one) and reports an infinite residual."""
    shapes = objects_mod.objects("all", seed=0)
    pts = torch.zeros((2, 16, 3))
    counts = torch.tensor([0, 0])
    ids, scale = torch.tensor([0, 1]), torch.ones(2)
    fit = ShapeFit(shapes, starts=8, rounds=0)
    r, t, res = fit.fit(pts, counts, ids, scale)
    assert torch.equal(r, torch.eye(3).expand(2, 3, 3)) and torch.equal(t, torch.zeros(2, 3))
    assert bool(torch.isinf(res).all())
    prev = (rotvec_matrix(torch.tensor([[0.3, 0.0, 0.0], [0.0, 1.0, 0.0]])), torch.ones(2, 3),
            torch.tensor([True, True]))  # fmt: skip
    r, t, _ = fit.fit(pts, counts, ids, scale, prev)
    assert torch.equal(r, prev[0]) and torch.equal(t, prev[1])


def test_bad_fit_settings_are_refused():
    with pytest.raises(ValueError, match="depth_fit=True .* needs obs='depth-points' and "
                                         "depth_segment=True"):  # fmt: skip
        VisualReorientConfig(obs="depth-points", depth_fit=True)
    with pytest.raises(ValueError, match="depth_fit_starts must be >= 8"):
        VisualReorientConfig(depth_fit_starts=4)
    with pytest.raises(ValueError, match="starts must be >= 8"):
        ShapeFit(objects_mod.objects("all", seed=0), starts=2)


def test_depth_fit_gives_stage_one_clouds_near_the_object():
    """``depth_fit``: the points have the stage-1 layout (hand, object, goal) and the
    object's are the shape at the fitted pose: in most worlds whose object the camera sees,
    within 1 cm of where the true pose puts them (a stage-1 student reads them unchanged)."""
    e = registry.make_env("visual-reorient", 6, "three-finger", seed=2, nthread=1,
                          obs="depth-points", depth_segment=True, depth_fit=True,
                          depth_fit_starts=64, depth_fit_rounds=3, depth_width=120,
                          camera_fovy=25.0, points_hand=32, points_object=32, points_noise=0.0,
                          preset_name="cpu")  # fmt: skip
    task = e.task
    for _ in range(3):
        obs = e.step(torch.zeros((e.num_envs, e.num_actions)))[0]
    pts = obs["points"].view(e.num_envs, -1, 4)
    assert pts.shape[1] == 32 + 2 * 32
    assert torch.equal(pts[0, :, 3], torch.tensor([0.0] * 32 + [1.0] * 32 + [2.0] * 32))
    st = e.state()
    true = task.clouds(st.body_pos, st.body_quat, st.obj_pos, st.obj_quat, task.target_quat,
                       task.shape, scale=task.scale).view(e.num_envs, -1, 4)  # fmt: skip
    seen = task.depth.last_counts > 0
    off = (pts[:, 32:64, :3] - true[:, 32:64, :3]).norm(dim=-1).mean(-1)
    assert int(seen.sum()) >= 4
    assert int((off[seen] < 0.01).sum()) >= math.ceil(0.6 * int(seen.sum())), off
    assert torch.equal(pts[:, 64:], true[:, 64:])  # the goal's cloud is stage 1's
    e.close()
    np.testing.assert_equal(task.fit_prev[2].numpy(), (task.fit_prev[2] | seen).numpy())


def test_degenerate_views_give_finite_poses():
    """A view that leaves a motion unseen (one point repeated, points on a line) leaves the
    Gauss–Newton system rank-deficient: the fit damps it and returns a finite, proper
    rotation (an undamped solve once stopped a training with a singular-matrix error)."""
    shapes = objects_mod.objects("all", seed=0)
    pts = torch.zeros((3, 32, 3))
    pts[0] = torch.tensor([0.01, 0.02, 0.03])
    pts[1, :, 0] = torch.linspace(0.0, 0.02, 32)
    r, t, res = ShapeFit(shapes, starts=16, rounds=1).fit(
        pts, torch.tensor([1, 32, 32]), torch.tensor([0, 1, 2]), torch.ones(3)
    )
    assert bool(torch.isfinite(r).all() and torch.isfinite(t).all() and torch.isfinite(res).all())
    assert torch.allclose(r @ r.transpose(-1, -2), torch.eye(3).expand(3, 3, 3), atol=1e-4)
