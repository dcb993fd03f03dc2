"""Train each pen-spinning PPO variant from scratch on this CPU and evaluate all five rows.

SPEC.md §4 trains ≥ 200k steps with n_steps 8192; this CPU benchmark uses a fixed, smaller
budget (``--timesteps``, default 60k per variant: ~2 min each here with one torch thread)
with n_steps 2048 and batch 512, so that a run still gets ~30 PPO updates. Rows: scripted finger gait, random policy, PPO (full), PPO (sparse reward),
PPO (no touch); each evaluated with the same protocol (3 seeds × ``--episodes`` episodes).

    python bench/learn_pen_spin.py --timesteps 60000 --hand shadow-like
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
    p.add_argument("--timesteps", type=int, default=60_000)
    p.add_argument("--n-steps", type=int, default=2048)
    p.add_argument("--batch-size", type=int, default=512)
    p.add_argument("--hand", default="shadow-like")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--root", default="runs/bench_pen_spin")
    p.add_argument("--variants", nargs="+", default=list(runs.VARIANTS))
    a = p.parse_args()
    torch.set_num_threads(1)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    done: dict[str, Path] = {}
    for variant in a.variants:
        t = time.time()
        name = f"{stamp}-{variant}"
        runs.train_main(
            [
                "--variant", variant, "--timesteps", str(a.timesteps), "--seed", str(a.seed),
                "--set", f"n_steps={a.n_steps}", "--set", f"batch_size={a.batch_size}", "--set", f"hand={a.hand}",
                "--run-dir", a.root, "--name", name, "--quiet",
            ]
        )  # fmt: skip
        run_dir = Path(a.root) / runs.TASK / name
        done[runs.row_name(run_dir)] = run_dir
        print(f"trained {variant}: {time.time() - t:.0f} s → {run_dir}", flush=True)
    t = time.time()
    results = runs.evaluate_rows(done, ev.EvalConfig(episodes=a.episodes), {"hand": a.hand})
    out = Path(a.root) / runs.TASK / f"{stamp}-table"
    ev.write_tables(results, out)
    print(f"evaluated in {time.time() - t:.0f} s; tables in {out}")
    print(ev.to_markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
