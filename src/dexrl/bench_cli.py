"""``dexrl bench``: run the reorientation env with a random policy and print its throughput."""

from __future__ import annotations

import argparse
import time

import torch

from dexrl.envs.reorient import ReorientVecEnv


def random_rollout(hand: str, num_envs: int, steps: int, nthread: int, seed: int = 0) -> dict:
    """Random actions with autoreset; returns env-steps/s and episode statistics."""
    env = ReorientVecEnv(num_envs, hand, seed=seed, nthread=nthread)
    g = torch.Generator().manual_seed(seed)
    a = torch.empty((num_envs, env.num_actions))
    env.step(a.uniform_(-1, 1, generator=g))  # warm-up
    ended = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, done, _ = env.step(a.uniform_(-1, 1, generator=g))
        ended += int(done.sum())
    dt = time.perf_counter() - t0
    return {
        "hand": hand,
        "num_envs": num_envs,
        "threads": env.sim.nthread,
        "env_steps_per_s": num_envs * steps / dt,
        "sim_s_per_wall_s": num_envs * steps * env.control_dt / dt,
        "episodes_ended": ended,
        "unstable_resets": env.unstable_resets,
    }


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl bench", description=__doc__)
    p.add_argument("--hand", default="shadow-like")
    p.add_argument("--num-envs", type=int, default=256)
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--threads", type=int, default=0, help="0: all cores")
    ns = p.parse_args(argv)
    if ns.num_envs < 1 or ns.steps < 1:
        raise SystemExit(
            f"dexrl bench: --num-envs and --steps must be >= 1 (got {ns.num_envs}, {ns.steps})"
        )
    r = random_rollout(ns.hand, ns.num_envs, ns.steps, ns.threads)
    print(
        f"{r['hand']}: {r['num_envs']} worlds, {r['threads']} threads, random policy: "
        f"{r['env_steps_per_s']:,.0f} env-steps/s ({r['sim_s_per_wall_s']:.1f} simulated s per wall s), "
        f"{r['episodes_ended']} episodes ended, {r['unstable_resets']} unstable resets"
    )
    return 0
