"""Simulation throughput of the reorientation env against raw physics and Gymnasium-Robotics.

Prints, in one run on this machine:
- env-steps/s of ``ReorientVecEnv`` (random actions, autoreset) for 64, 256 and 1024 worlds
  with 1 and 2 threads, for ``shadow-like`` and Menagerie ``shadow_hand``;
- raw ``mujoco.batch`` stepping of the same models and settings (the physical limit here),
  and the env's overhead: wall time of the env's steps over the time its physics took;
- Gymnasium-Robotics ``HandManipulateBlockRotateXYZ-v1`` (single env and SyncVectorEnv) at
  its defaults, measured in its own venv (mujoco 3.3.7; bench/peer/), and the ratio of
  simulated seconds per wall second against it on one thread.

    python bench/sim_throughput.py [--seconds 3] [--worlds 64 256 1024] [--no-peer]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def _timed(fn, seconds: float) -> tuple[int, float]:
    fn()  # warm-up
    n, t0 = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        dt = time.perf_counter() - t0
        if dt >= seconds:
            return n, dt


def measure_env(hand: str, worlds: int, threads: int, seconds: float) -> dict:
    from dexrl.envs.reorient import ReorientVecEnv

    env = ReorientVecEnv(worlds, hand, seed=0, nthread=threads)
    g = torch.Generator().manual_seed(0)
    a = torch.empty((worlds, env.num_actions))
    physics = [0.0]
    sim_step = env.sim.step

    def timed_sim_step(nstep):  # the physics inside the env's own steps
        t = time.perf_counter()
        out = sim_step(nstep)
        physics[0] += time.perf_counter() - t
        return out

    env.sim.step = timed_sim_step

    def step():
        env.step(a.uniform_(-1, 1, generator=g))

    n, dt = _timed(step, seconds)
    sps = n * worlds / dt
    # overhead of the env over the physics of the same trajectory (warm-up step excluded)
    phys = physics[0] * n / (n + 1)
    # raw physics: the same batch and substeps, random controls written, no task or
    # observations (another trajectory, so only a rough check of the overhead figure)
    batch = env.sim.batch
    ctrl = batch.bind("ctrl")
    lo, hi = env.model.actuator_ctrlrange.T
    rng = np.random.default_rng(0)

    def raw():
        ctrl[:] = rng.uniform(lo, hi, size=ctrl.shape)
        batch.step(nstep=env.substeps)

    n2, dt2 = _timed(raw, seconds)
    raw_sps = n2 * worlds / dt2
    return {
        "hand": hand,
        "worlds": worlds,
        "threads": threads,
        "env_steps_per_s": sps,
        "raw_steps_per_s": raw_sps,
        "raw_mj_step_per_s": raw_sps * env.substeps,
        "overhead_pct": 100.0 * (dt - phys) / phys,
        "sim_s_per_wall_s": sps * env.control_dt,
        "control_dt": env.control_dt,
        "unstable_resets": env.unstable_resets,
    }


def measure_peer(seconds: float) -> dict | None:
    setup = ROOT / "bench" / "peer" / "setup_peer_venv.sh"
    try:
        py = (
            subprocess.run(
                ["bash", str(setup)], capture_output=True, text=True, check=True, timeout=900
            )
            .stdout.strip()
            .splitlines()[-1]
        )
        out = (
            subprocess.run(
                [
                    py,
                    str(ROOT / "bench" / "peer" / "gym_robotics_block.py"),
                    "--seconds",
                    str(seconds),
                ],
                capture_output=True,
                text=True,
                check=True,
                timeout=600,
            )
            .stdout.strip()
            .splitlines()[-1]
        )
        return json.loads(out)
    except (subprocess.SubprocessError, OSError, IndexError, json.JSONDecodeError) as e:
        print(f"peer measurement failed: {e}", file=sys.stderr)
        return None


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--seconds", type=float, default=3.0, help="timed seconds per measurement")
    p.add_argument("--worlds", type=int, nargs="+", default=[64, 256, 1024])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--hands", nargs="+", default=["shadow-like", "shadow_hand"])
    p.add_argument("--no-peer", action="store_true")
    ns = p.parse_args()
    os.environ.setdefault("MENAGERIE_ROOT", str(ROOT.parent / "shared" / "menagerie"))
    from dexrl.models import menagerie

    rows = []
    print(
        f"{'hand':<12} {'worlds':>6} {'thr':>3} {'env st/s':>10} {'raw st/s':>10} "
        f"{'mj_step/s':>10} {'overhead':>8} {'sim s/s':>8}"
    )
    for hand in ns.hands:
        if hand in ("shadow_hand", "wonik_allegro", "leap_hand") and not menagerie.available(hand):
            print(f"{hand}: skipped (Menagerie model unavailable; set MENAGERIE_ROOT)")
            continue
        for w in ns.worlds:
            for t in ns.threads:
                r = measure_env(hand, w, t, ns.seconds)
                rows.append(r)
                print(
                    f"{hand:<12} {w:>6} {t:>3} {r['env_steps_per_s']:>10,.0f} "
                    f"{r['raw_steps_per_s']:>10,.0f} {r['raw_mj_step_per_s']:>10,.0f} "
                    f"{r['overhead_pct']:>7.1f}% {r['sim_s_per_wall_s']:>8.1f}",
                    flush=True,
                )
    print()
    for hand in ns.hands:
        for w in ns.worlds:
            one = [r for r in rows if r["hand"] == hand and r["worlds"] == w and r["threads"] == 1]
            two = [r for r in rows if r["hand"] == hand and r["worlds"] == w and r["threads"] == 2]
            if one and two:
                print(
                    f"{hand} {w} worlds: 2 threads / 1 thread = "
                    f"{two[0]['env_steps_per_s'] / one[0]['env_steps_per_s']:.2f}x"
                )
    if not ns.no_peer:
        peer = measure_peer(min(ns.seconds, 5.0))
        if peer:
            s = peer["single"]
            v = peer["sync_vector"]
            print(
                f"\npeer {peer['peer']} {peer['env_id']}: single {s['steps_per_s']:,.0f} steps/s "
                f"({s['sim_s_per_wall_s']:.1f} sim s/s), SyncVectorEnv x{v['num_envs']} "
                f"{v['steps_per_s']:,.0f} steps/s ({v['sim_s_per_wall_s']:.1f} sim s/s), "
                f"raw mj_step {peer['raw_mj_step_per_s']:,.0f}/s"
            )
            for r in rows:
                if r["threads"] == 1:
                    print(
                        f"  {r['hand']} {r['worlds']} worlds, 1 thread: "
                        f"{r['sim_s_per_wall_s'] / s['sim_s_per_wall_s']:.1f}x the peer's "
                        f"simulated seconds per wall second"
                    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
