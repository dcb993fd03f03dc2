"""Can the student's point network read the object's pose from its cloud? An offline probe.

    python bench/probe_point_pose.py [--teacher RUN] [--variants max max+centre ...]
                                     [--features 32,64,128 64,128,256] [--epochs 30]

Visual Dexterity's point students stopped where a student without points stops (trials S5,
S6 of docs/tasks/visual-dexterity.md), while the same student given the object's pose learned
4× further (S8). This separates the point network from DAgger: it collects stage-1 synthetic
clouds of ``visual-reorient`` (the hand, the object and the goal, 64 points each) with each
frame's privileged ``pose_label`` (the object's position and its rotation against the goal,
:func:`dexrl.tasks.visual_reorient.pose_label`), under the teacher's actions (``--teacher``,
an rsl-ppo run of visual-reorient) or uniform random ones, then fits the student's
``PointEncoder`` and its pose head (:mod:`dexrl.learners.point_student`) to that label by
supervised regression, for each variant (pooling, and whether each source is taken about
its centroid with its moments appended) and width given. Worlds are split 80/20, so that the
held-out frames come from other episodes. It prints, per epoch, the mean squared error of the
position and of the rotation entries on the held-out frames against their variance (the
error of predicting the mean): a fraction of 1 reads nothing from the cloud, 0 reads it all.
First it prints how close the classical estimate that ``point_goal_rotation`` appends (the
principal frames of the object's and the goal's clouds) comes to the true rotation, and the
same refined as ``point_goal_icp`` = k does for each k of ``--icp`` (``--estimates-only``
stops there).
"""

from __future__ import annotations

import argparse
import time

import torch
from torch import nn

VARIANTS = ("max", "per-source", "max+centre", "per-source+centre", "max+centre+goalrot")


def collect(teacher: str, envs: int, steps: int, every: int, seed: int, objects: str = "train",
            sets: tuple[str, ...] = ()):  # fmt: skip
    """[T, N, P·4] clouds and [T, N, 9] labels, a frame every ``every`` control steps;
    ``sets`` (``key=value``) change the task's config after the probe's own settings (e.g.
    ``obs=depth-points``, ``depth_segment=true``)."""
    from dexrl import config as config_mod
    from dexrl import registry

    overrides = {"obs": "synthetic-points", "points_hand": 64, "points_object": 64,
                 "objects": objects}  # fmt: skip
    from dataclasses import replace

    from dexrl.learners import rsl_ppo
    from dexrl.runs.lifecycle import Run

    run = Run.open(teacher) if teacher else None
    base = run.cfg.task if run else registry.preset("visual-reorient", "cpu")
    task_cfg = config_mod.apply_sets(replace(base, **overrides), list(sets))
    actor = None
    if run:
        env = rsl_ppo.make_env(run, envs, seed, threads=1, task_cfg=task_cfg)
        actor = rsl_ppo.load_actor(run, env)
    else:
        env = registry.make_env("visual-reorient", envs, "three-finger", task_cfg, seed=seed,
                                nthread=1)  # fmt: skip
    obs, base_rot_t = env.get_observations(), env.task.clouds.base_rot_t
    gen = torch.Generator().manual_seed(seed)
    clouds, labels = [], []
    with torch.inference_mode():
        for t in range(steps):
            if actor is not None:
                a = actor(obs).clamp(-1, 1)
            else:
                a = torch.rand((envs, env.num_actions), generator=gen) * 2 - 1
            obs = env.step(a)[0]
            if t % every == 0:
                clouds.append(obs["points"].clone())
                labels.append(obs["pose_label"].clone())
    env.close()
    return torch.stack(clouds), torch.stack(labels), base_rot_t


def label_rotation(labels) -> torch.Tensor:
    """[T·N, 3, 3]: the true rotation of the object against the goal, from the label's two
    columns (the third is their cross product)."""
    lab = labels.flatten(0, 1)
    return torch.stack((lab[:, 3:6], lab[:, 6:9], torch.linalg.cross(lab[:, 3:6], lab[:, 6:9])), -1)


def angle(r: torch.Tensor) -> torch.Tensor:
    """The angle (rad) of each rotation matrix of ``r`` [.., 3, 3]."""
    return torch.arccos(((r.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1))


def principal_frame_error(clouds, labels, base_rot_t, icp: int = 0) -> torch.Tensor:
    """[T·N] angle (rad) between the true rotation of the object against the goal (the
    label's) and the classical estimate that ``point_goal_rotation`` appends (refined with
    ``point_goal_icp`` = ``icp``): the student's own encoder computes it, from the base
    frame, where the clouds are; it is taken back to the world, where the label is."""
    from dexrl.learners.point_student import PointEncoder

    enc = PointEncoder(4, 3, (1,), normalize=False, goal_rotation=True, goal_icp=icp)
    with torch.no_grad():
        rel = enc(clouds.flatten(0, 1))[..., -9:].unflatten(-1, (3, 3))
    rel = base_rot_t.T @ rel @ base_rot_t  # p_base = R_baseᵀ (p − b), R_base = base_rot_tᵀ
    return angle(label_rotation(labels).transpose(-1, -2) @ rel)


def fit(clouds, labels, features, variant, epochs, batch, lr, seed, held_out):
    """The encoder + pose head fitted on the first worlds, scored on the last ``held_out``."""
    from dexrl.learners.point_student import PointEncoder

    torch.manual_seed(seed)
    n = clouds.shape[1]
    cut = n - held_out
    xtr, ytr = clouds[:, :cut].flatten(0, 1), labels[:, :cut].flatten(0, 1)
    xte, yte = clouds[:, cut:].flatten(0, 1), labels[:, cut:].flatten(0, 1)
    pooling, *extra = variant.split("+")
    enc = PointEncoder(4, 3, features, True, pooling, centre_sources="centre" in extra,
                       goal_rotation="goalrot" in extra)  # fmt: skip
    enc.update_normalization(xtr)  # the running statistics, as the student's
    enc.eval()  # the statistics stay those of the training frames
    d = enc.out_dim
    head = nn.Sequential(nn.Linear(d, d), nn.ReLU(), nn.Linear(d, yte.shape[-1]))
    opt = torch.optim.Adam([*enc.parameters(), *head.parameters()], lr=lr)
    var = yte.var(0)
    parts = {"position": slice(0, 3), "rotation": slice(3, 9)}
    print(f"  {len(xtr)} training frames, {len(xte)} held-out; label variance: position "
          f"{var[:3].mean():.3f}, rotation {var[3:].mean():.3f}")  # fmt: skip
    t0 = time.time()
    for ep in range(1, epochs + 1):
        enc.train()
        perm = torch.randperm(len(xtr))
        for i in range(0, len(xtr), batch):
            idx = perm[i : i + batch]
            loss = nn.functional.mse_loss(head(enc(xtr[idx])), ytr[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
        if ep % max(1, epochs // 6) and ep != epochs:
            continue
        enc.eval()
        with torch.no_grad():
            err = (head(enc(xte)) - yte).square().mean(0)
            sub = torch.randperm(len(xtr))[: len(xte)]
            err_tr = (head(enc(xtr[sub])) - ytr[sub]).square().mean(0)
        frac = {k: float(err[s].mean() / var[s].mean()) for k, s in parts.items()}
        fit_tr = {k: float(err_tr[s].mean() / var[s].mean()) for k, s in parts.items()}
        print(f"  epoch {ep:>3}: MSE / variance, held-out (training frames): position "
              f"{frac['position']:.2f} ({fit_tr['position']:.2f}), rotation "
              f"{frac['rotation']:.2f} ({fit_tr['rotation']:.2f}) ({time.time() - t0:.0f} s)",
              flush=True)  # fmt: skip
    return frac


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--teacher", default="", help="rsl-ppo run of visual-reorient that acts")
    p.add_argument("--envs", type=int, default=64)
    p.add_argument("--steps", type=int, default=600, help="control steps collected")
    p.add_argument("--every", type=int, default=3, help="keep a frame every N steps")
    p.add_argument("--held-out", type=int, default=0, help="held-out worlds (default N/5)")
    p.add_argument(
        "--variants",
        nargs="+",
        default=list(VARIANTS),
        choices=VARIANTS,
        help="pooling; +centre: each source about its centroid, with its moments; "
        "+goalrot: the principal frames' rotation of the object against the goal",
    )
    p.add_argument(
        "--features",
        nargs="+",
        default=["32,64,128"],
        help="PointNet widths, comma-separated, one set per network",
    )
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--icp",
        type=int,
        nargs="*",
        default=[1, 3],
        help="ICP steps of the refined estimates printed beside the principal frames'",
    )
    p.add_argument(
        "--estimates-only",
        action="store_true",
        help="print the classical estimates' errors and stop (no fitting)",
    )
    p.add_argument(
        "--objects",
        choices=("train", "held-out"),
        default="train",
        help="the object split the frames are collected on",
    )
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a task setting after the probe's own (repeatable): e.g. obs=depth-points, "
        "depth_segment=true",
    )
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    if any(k < 1 for k in a.icp):
        p.error(f"--icp steps must be >= 1, got {a.icp}")
    for name in ("envs", "steps", "every", "epochs", "batch"):
        if getattr(a, name) < 1:
            p.error(f"--{name} must be >= 1, got {getattr(a, name)}")
    try:
        widths = [tuple(int(w) for w in f.split(",")) for f in a.features]
    except ValueError:
        p.error(f"--features must be comma-separated integers, got {a.features}")
    torch.set_num_threads(a.threads)
    held = a.held_out or max(1, a.envs // 5)
    if not 0 < held < a.envs:
        p.error(f"--held-out must be in [1, {a.envs - 1}], got {held}")
    t = time.time()
    clouds, labels, base_rot_t = collect(a.teacher, a.envs, a.steps, a.every, a.seed, a.objects,
                                        tuple(a.sets))  # fmt: skip
    who = f"teacher {a.teacher}" if a.teacher else "uniform random actions"
    print(f"collected {clouds.shape[0]}×{clouds.shape[1]} frames ({a.objects} objects) under {who} in "
          f"{time.time() - t:.0f} s")  # fmt: skip
    for icp in (0, *a.icp):
        err = principal_frame_error(clouds, labels, base_rot_t, icp)
        what = (f"refined by the best sign flip and {icp} ICP steps (point_goal_icp={icp})"
                if icp else "")  # fmt: skip
        print(f"the principal frames' rotation of the object against the goal{', ' + what if what else ''}, "
              f"against the true one, over all {len(err)} frames: within 0.2 rad in "
              f"{(err < 0.2).float().mean():.0%}, within 0.4 rad in {(err < 0.4).float().mean():.0%}, "
              f"off by > 1.6 rad in {(err > 1.6).float().mean():.0%}, median {err.median():.3f} rad "
              f"(the true rotation's median angle {angle(label_rotation(labels)).median():.2f} rad)")  # fmt: skip
    if a.estimates_only:
        return 0
    rows = []
    for w in widths:
        for v in a.variants:
            print(f"PointNet {w}, {v}:")
            rows.append((w, v, fit(clouds, labels, w, v, a.epochs, a.batch, a.lr, a.seed,
                                   held)))  # fmt: skip
    print("\nheld-out MSE / label variance (1: reads nothing from the cloud, 0: all of it)")
    print(f"{'widths':<16} {'variant':<18} {'position':>9} {'rotation':>9}")
    for w, v, f in rows:
        print(f"{','.join(map(str, w)):<16} {v:<18} {f['position']:>9.2f} "
              f"{f['rotation']:>9.2f}")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
