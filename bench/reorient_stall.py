"""Where a reorientation policy fails: by the target's angle, its axis, and over time.

    python bench/reorient_stall.py [RUN ...] [--steps-per-target 160 480] [--episodes 100]
                                   [--worlds 100] [--seeds 42 663] [--lookahead 0.6 0.8]

RUN is a run folder or a shipped policy (default ``pretrained:reorient/shadow-like``). On the
protocol's uniform SO(3) targets, mean actions, for each run it prints:

- for each ``--steps-per-target`` (the protocol's 160, and more time per target): the average
  consecutive successes, the drops, and the share of first targets reached in three bands of
  their angle from the start (0–π/3, π/3–2π/3, 2π/3–π; uniform SO(3) targets fall in them
  6 %, 33 % and 61 % of the time). If more time per target reaches more targets, the policy
  is too slow; if not, it stalls. With ``--lookahead L``, rows at the first steps per target
  whose actor sees a waypoint at most L rad from the cube on the way to its target
  (``ReorientConfig.target_lookahead``): whether near-target skill chains toward far ones;
- the same share by the rotation axis from the cube to its first target, grouped by the world
  axis that axis is closest to (x, y, or z: the palm normal), per band;
- one batch of ``--worlds`` episodes followed for the longest ``--steps-per-target``: the mean
  angle to target at steps 0, 20, 40, 80, 160, 320 of worlds still in their first target and
  episode, and the median over worlds of the smallest angle each reached, per band; then the
  share of their joint targets parked within 2.5 % of the range from a limit
  (``ReorientTask.ctrl_at_limit``), at the same steps, and the share of their first targets
  drawn on the other sign of the cube's quaternion (shown to the actor as −q_target, the
  sign training's turned targets have).

It trains nothing; its figures are the trials table's "stall" diagnostic
(docs/tasks/reorient-trials.md).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

import numpy as np
import torch

from dexrl.eval import reorient as ev
from dexrl.learners import rsl_ppo
from dexrl.pretrained import eval_task_config, open_target
from dexrl.tasks.rotations import quat_angle

BANDS = list(zip(ev.ANGLE_BANDS[:-1], ev.ANGLE_BANDS[1:], strict=True))
NAMES = [f"{lo:.2f}–{hi:.2f}" for lo, hi in BANDS]


def _env(run, worlds: int, seed: int, steps_per_target: int, lookahead: float | None = None):
    cfg = replace(eval_task_config(run.cfg.task), steps_per_target=steps_per_target,
                  target_lookahead=lookahead)  # fmt: skip
    env = rsl_ppo.make_env(run, worlds, seed, threads=1, task_cfg=cfg)
    return env, ev.PolicyActor(run.learner_module().load_actor(run, env, None))


def episodes(run, worlds: int, seeds, count: int, steps_per_target: int,
             lookahead: float | None = None) -> dict:  # fmt: skip
    """``count`` episodes per seed (the protocol's loop, :func:`dexrl.eval.reorient.run_episodes`)
    → its per-episode arrays, all seeds concatenated (``first_target_angle``,
    ``first_target_axis``, ``consecutive_successes``, ``end_reason``, ...)."""
    eps = []
    for seed in seeds:
        torch.manual_seed(seed)
        env, actor = _env(run, worlds, seed, steps_per_target, lookahead)
        eps.append(ev.run_episodes(env, actor, count))
        env.close()
    return {k: np.concatenate([e[k] for e in eps]) for k in eps[0]}


def follow(run, worlds: int, seed: int, steps_per_target: int) -> dict:
    """One batch's angle to target at every step of its first target (NaN once a world's
    first target or episode is over) and each world's start angle."""
    env, actor = _env(run, worlds, seed, steps_per_target)
    o = env.task.obj_qadr
    q0 = env.sim.qpos[:, o + 3 : o + 7].float()
    a0 = quat_angle(q0, env.task.target_quat)
    other_sign = (q0 * env.task.target_quat).sum(-1) < 0  # the actor is shown −q_target
    alive = torch.ones(worlds, dtype=torch.bool)
    first = env.task.target_quat.clone()
    hist, parked = [], []
    actor.reset(None)
    obs = env.get_observations()
    for _ in range(steps_per_target):
        with torch.inference_mode():
            obs, _, done, _ = env.step(actor(obs))
        alive &= ~done & (env.task.target_quat == first).all(-1)
        angle = quat_angle(env.sim.qpos[:, o + 3 : o + 7].float(), first)
        hist.append(torch.where(alive, angle, torch.nan))
        share = env.task.ctrl_at_limit().float().mean(-1)
        parked.append(torch.where(alive, share, torch.nan))
    env.close()
    return {"start": a0.numpy(), "angle": torch.stack(hist).numpy(),
            "at_limit": torch.stack(parked).numpy(), "other_sign": other_sign.numpy()}  # fmt: skip


def _over_time(tr: dict, key: str, marks: list[int]):
    """Per start band with worlds: its name, world count, the mean of ``tr[key]`` at each
    step of ``marks`` over the worlds still on their first target, and those rows [T, k]."""
    for (lo, hi), name in zip(BANDS, NAMES, strict=True):
        s = ev.in_band(tr["start"], lo, hi)
        if not s.any():
            continue
        h = tr[key][:, s]
        with np.errstate(all="ignore"):
            means = [np.nanmean(h[t]) if np.isfinite(h[t]).any() else np.nan for t in marks]
        yield name, int(s.sum()), means, h


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("runs", nargs="*", default=["pretrained:reorient/shadow-like"])
    p.add_argument("--steps-per-target", type=int, nargs="+", default=[160, 480])
    p.add_argument("--episodes", type=int, default=100, help="per seed")
    p.add_argument("--worlds", type=int, default=100)
    p.add_argument("--seeds", type=int, nargs="+", default=[42, 663])
    p.add_argument(
        "--lookahead",
        type=float,
        nargs="*",
        default=[],
        help="waypoint lookaheads (rad) to try at the first steps per target",
    )
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    for v, name in ((a.episodes, "--episodes"), (a.worlds, "--worlds"),
                    (min(a.steps_per_target), "--steps-per-target")):  # fmt: skip
        if v < 1:
            p.error(f"{name} must be >= 1, got {v}")
    for v in a.lookahead:
        if not 0 < v <= math.pi:
            p.error(f"--lookahead must be in (0, π] rad, got {v}")
    torch.set_num_threads(a.threads)
    for target in a.runs:
        run, _ = open_target(target)
        print(f"\n## {target} ({len(a.seeds)} seeds × {a.episodes} episodes, mean actions)\n")
        print("| steps per target | lookahead (rad) | consecutive successes | drops / 100 | "
              + " | ".join(f"first target reached, {n} rad" for n in NAMES) + " |")  # fmt: skip
        print("|---|---|---|---|" + "---|" * len(BANDS))
        last = None
        rows = [(spt, None) for spt in a.steps_per_target]
        rows += [(a.steps_per_target[0], v) for v in a.lookahead]
        for spt, look in rows:
            ep = episodes(run, a.worlds, a.seeds, a.episodes, spt, look)
            cells = [f"{b['reached']:.2f} of {b['episodes']}" if b["episodes"] else "–"
                     for b in ev.by_first_angle(ep)]  # fmt: skip
            drops = 100 * (ep["end_reason"] == 1).mean()
            print(f"| {spt} | {look or '–'} | {ep['consecutive_successes'].mean():.3f} | "
                  f"{drops:.1f} | " + " | ".join(cells) + " |")  # fmt: skip
            if last is None:
                last = ep
        print(
            "\nFirst target reached by the world axis its rotation is closest to "
            f"({a.steps_per_target[0]} steps per target):\n"
        )
        print("| band (rad) | x | y | z (palm normal) |\n|---|---|---|---|")
        dom = np.abs(last["first_target_axis"]).argmax(1)
        ok = last["consecutive_successes"] >= 1
        for (lo, hi), n in zip(BANDS, NAMES, strict=True):
            s = ev.in_band(last["first_target_angle"], lo, hi)
            cells = [f"{ok[s & (dom == d)].mean():.2f} of {int((s & (dom == d)).sum())}"
                     if (s & (dom == d)).any() else "–" for d in range(3)]  # fmt: skip
            print(f"| {n} | " + " | ".join(cells) + " |")
        spt = max(a.steps_per_target)
        tr = follow(run, a.worlds, a.seeds[0], spt)
        marks = [t for t in (0, 20, 40, 80, 160, 320) if t < spt]
        print(
            f"\nAngle to the first target over time (one batch of {a.worlds}, seed "
            f"{a.seeds[0]}, {spt} steps per target; worlds still on it):\n"
        )
        print("| start band (rad) | worlds | " + " | ".join(f"step {t}" for t in marks)
              + " | median smallest angle |")  # fmt: skip
        print("|---|---|" + "---|" * (len(marks) + 1))
        for n, k, means, h in _over_time(tr, "angle", marks):
            smallest = np.nanmin(np.where(np.isfinite(h), h, np.inf), 0)
            print(f"| {n} | {k} | " + " | ".join(f"{m:.2f}" for m in means)
                  + f" | {np.median(smallest):.2f} |")  # fmt: skip
        sign = [f"{n}: {tr['other_sign'][ev.in_band(tr['start'], lo, hi)].mean():.2f}"
                for (lo, hi), n in zip(BANDS, NAMES, strict=True)
                if ev.in_band(tr["start"], lo, hi).any()]  # fmt: skip
        sign.append(f"all {a.worlds}: {tr['other_sign'].mean():.2f}")
        print("\nShare of these first targets drawn on the other sign of the cube's quaternion "
              "(q_obj · q_target < 0; the observation shows them as −q_target): "
              + "; ".join(sign) + ".")  # fmt: skip
        print("\nShare of joint targets parked at a limit, same worlds and steps:\n")
        print("| start band (rad) | worlds | " + " | ".join(f"step {t}" for t in marks) + " |")
        print("|---|---|" + "---|" * len(marks))
        for n, k, means, _ in _over_time(tr, "at_limit", marks):
            print(f"| {n} | {k} | " + " | ".join(f"{m:.2f}" for m in means) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
