"""Training runs side by side at equal env steps, from their metrics.csv (no training, no env).

    python bench/runs_at_steps.py experiments/reorient/R9-cpu-mlp-progress100 \\
        experiments/reorient/R12-cpu-mlp-progress100-std08 \\
        experiments/reorient/R13-cpu-mlp-progress100-std08-seed2 --steps 2.5e6 5e6 9e6

For each of ``--steps`` and each run, the mean of each ``--keys`` column over the ``--window``
iterations nearest that step count (a run that has not reached it prints "–"). This is how the
trials tables compare runs on the signals that move early (the curriculum's range, the progress
term, the share of targets reached, the std) at the same budget. Rows of rsl_rl runs
(``env_steps``) and SB3 runs (``timesteps``) both work.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from dexrl.runs.common import read_metrics

KEYS = ("target_max_angle", "reward/progress", "targets_reached", "action_std")


def at_steps(rows: list[dict], steps: float, key: str, window: int) -> float:
    """The mean of ``key`` over the ``window`` rows nearest ``steps`` env steps (NaN when the
    run has not reached ``steps`` or has no such column)."""
    col = "env_steps" if rows and "env_steps" in rows[0] else "timesteps"
    if not rows or rows[-1].get(col, 0.0) < steps * 0.99:
        return math.nan
    near = min(range(len(rows)), key=lambda i: abs(rows[i][col] - steps))
    lo = max(0, near - window // 2)
    vals = [r[key] for r in rows[lo : lo + window] if key in r]
    return sum(vals) / len(vals) if vals else math.nan


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("runs", nargs="+", help="run folders (each with a metrics.csv)")
    p.add_argument("--steps", type=float, nargs="+", required=True, help="env step counts")
    p.add_argument("--keys", nargs="+", default=list(KEYS), help="metrics.csv columns")
    p.add_argument("--window", type=int, default=10, help="iterations averaged (default 10)")
    a = p.parse_args(argv)
    if a.window < 1:
        p.error(f"--window must be >= 1, got {a.window}")
    tables = {}
    for run in a.runs:
        rows = read_metrics(run)
        if not rows:
            p.error(f"'{run}' has no metrics.csv rows")
        tables[Path(run).name] = rows
    print(f"| steps | run | {' | '.join(a.keys)} |")
    print("|---|---|" + "---|" * len(a.keys))
    for steps in a.steps:
        for name, rows in tables.items():
            vals = [at_steps(rows, steps, k, a.window) for k in a.keys]
            cells = ["–" if math.isnan(v) else f"{v:.3g}" for v in vals]
            print(f"| {steps / 1e6:.2f} M | {name} | {' | '.join(cells)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
