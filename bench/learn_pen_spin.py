"""Train each pen-spinning PPO variant from scratch on this CPU and evaluate all five rows.

SPEC.md §4 trains ≥ 200k steps with n_steps 8192 (``--preset paper``). This CPU benchmark
defaults to ``--preset cpu`` (see ``dexrl.runs.pen_spin.PRESETS``: n_steps 2048, batch 512,
log_std_init −1, VecNormalize, and the env's 1 Hz clock observation) and a fixed budget per
variant (``--timesteps``; ~580 env steps/s here with one torch thread, so 200k steps is ~6
minutes). Rows: scripted finger gait,
random policy, PPO (full), PPO (sparse reward), PPO (no touch); each evaluated with the same
protocol (3 seeds × ``--episodes`` episodes, deterministic = mean actions). ``--stochastic``
adds the PPO rows again with sampled actions, labelled as such.

    python bench/learn_pen_spin.py --timesteps 200000 --hand shadow-like --stochastic
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

from dexrl.eval import pen_spin as ev
from dexrl.runs import pen_spin as runs


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--timesteps", type=int, default=200_000)
    p.add_argument("--preset", choices=sorted(runs.PRESETS), default="cpu")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="overrides")
    p.add_argument("--hand", default="shadow-like")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--root", default="runs/bench_pen_spin")
    p.add_argument("--variants", nargs="+", default=list(runs.VARIANTS))
    p.add_argument("--stochastic", action="store_true", help="also rows with sampled actions")
    a = p.parse_args()
    torch.set_num_threads(1)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    done: dict[str, Path] = {}
    t0 = time.time()
    for variant in a.variants:
        t = time.time()
        name = f"{stamp}-{variant}"
        sets = [x for kv in [f"hand={a.hand}", *a.set] for x in ("--set", kv)]
        runs.train_main(
            [
                "--variant", variant, "--timesteps", str(a.timesteps), "--seed", str(a.seed),
                "--preset", a.preset, *sets, "--run-dir", a.root, "--name", name, "--quiet",
            ]
        )  # fmt: skip
        run_dir = Path(a.root) / runs.TASK / name
        done[runs.row_name(run_dir)] = run_dir
        dt = time.time() - t
        print(
            f"trained {variant}: {dt:.0f} s ({a.timesteps / dt:.0f} steps/s) → {run_dir}",
            flush=True,
        )
    t = time.time()
    cfg = ev.EvalConfig(episodes=a.episodes)
    results = runs.evaluate_rows(done, cfg, {"hand": a.hand})
    if a.stochastic:
        for name, res in runs.evaluate_rows(done, cfg, {"hand": a.hand}, False).items():
            if name.startswith("PPO"):
                results[f"{name}, sampled actions"] = res
    out = Path(a.root) / runs.TASK / f"{stamp}-table"
    ev.write_tables(results, out)
    print(f"evaluated in {time.time() - t:.0f} s; total {time.time() - t0:.0f} s; tables in {out}")
    print(ev.to_markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
