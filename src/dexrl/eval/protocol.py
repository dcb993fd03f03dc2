"""What the per-task evaluation protocols share (rotate-z, visual-reorient): the verbs'
common options, the loop over evaluation seeds, and the training-curve plot verb."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

SEEDS = (42, 663, 9049)


def eval_parser(description: str, episodes: int, num_envs: int = 20) -> argparse.ArgumentParser:
    """``dexrl eval RUN``'s common options: episodes per seed, seeds, parallel envs, the policy
    (trained, or a random / zero baseline), the checkpoint and threads."""
    p = argparse.ArgumentParser(prog="dexrl eval RUN", description=description)
    p.add_argument("--episodes", type=int, default=episodes, help="episodes per seed")
    p.add_argument("--seeds", default=",".join(map(str, SEEDS)), help="comma-separated seeds")
    p.add_argument("--num-envs", type=int, default=num_envs, help="episodes run in parallel")
    p.add_argument("--policy", default="trained", choices=["trained", "random", "zero"])
    p.add_argument("--checkpoint", default=None, help="checkpoint file (default: latest)")
    p.add_argument("--threads", type=int, default=None)
    return p


def checked_seeds(args) -> list[int] | None:
    """The seeds of parsed :func:`eval_parser` options, or None after printing why they (or
    ``--episodes`` / ``--num-envs``) are refused."""
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        print(f"dexrl eval: --seeds must be integers, got {args.seeds!r}", file=sys.stderr)
        return None
    if not seeds or args.episodes < 1 or args.num_envs < 1:
        print("dexrl eval: give seeds, and --episodes and --num-envs >= 1", file=sys.stderr)
        return None
    return seeds


def over_seeds(make_env: Callable[[int], object], make_actor: Callable[[object, int], object],
               run_episodes: Callable, summarise: Callable[[dict], dict], *, seeds=SEEDS,
               episodes: int = 20, describe: Callable[[dict], str] | None = None,
               ) -> tuple[list[dict], dict[str, np.ndarray]]:  # fmt: skip
    """For each seed, ``run_episodes(env, actor, episodes)`` in ``make_env(seed)`` with
    ``make_actor(env, seed)`` → (a ``summarise`` row per seed, the per-episode arrays of every
    seed pooled). ``describe(row)`` prints a progress line per seed."""
    rows, pooled = [], []
    for s in seeds:
        torch.manual_seed(s)
        env = make_env(int(s))
        ep = run_episodes(env, make_actor(env, int(s)), episodes)
        env.close()
        row = {"seed": int(s), **summarise(ep)}
        rows.append(row)
        pooled.append(ep)
        if describe is not None:
            print(f"  seed {s}: {describe(row)}", flush=True)
    return rows, {k: np.concatenate([e[k] for e in pooled]) for k in pooled[0]}


def episode_quota(num_envs: int, episodes: int) -> torch.Tensor:
    """Episodes each of ``num_envs`` parallel envs runs (its first ones, so that short episodes
    are not over-sampled), ``episodes`` in all."""
    quota = torch.full((num_envs,), episodes // num_envs, dtype=torch.long)
    quota[: episodes % num_envs] += 1
    return quota


def plot_curves(run_dirs: list[str], argv: list[str], curves, description: str) -> Path:
    """``dexrl plot RUN...``: the training curves ``curves`` of the runs; returns the folder of
    the PNGs (``--out``, default FIRST_RUN/plots)."""
    from dexrl.eval import plots

    p = argparse.ArgumentParser(prog="dexrl plot RUN...", description=description)
    p.add_argument("--out", default=None, help="folder for PNGs (default: FIRST_RUN/plots)")
    args = p.parse_args(argv)
    out = Path(args.out) if args.out else Path(run_dirs[0]) / "plots"
    for w in plots.training_curves(run_dirs, out, curves=curves):
        print(f"dexrl: wrote {w}")
    return out
