"""Forked runs against their source, from their own metrics.csv (no training, no env).

    python bench/forks.py experiments/visual-reorient/V7-V5fork68M-entropy0005 \\
        experiments/visual-reorient/V8-V5fork68M-lr1e-4 --keys targets_reached ended_by_drop

A fork (``dexrl train TASK --fork SOURCE --name NEW --set …``) starts from its source's
latest checkpoint, and its metrics.csv begins with the source's curve up to that point. For
each fork this prints the mean of each ``--keys`` column over the fork's own iterations and
over as many of the source's last iterations before the fork: the same number of updates on
either side of the change, judged on the signals a plateaued run moves first. A resumed run
(no ``forked_from`` in run.json) is refused with its name. ``--last N`` restricts the fork's
side to its last N iterations (and the source's side to N as well).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from dexrl.runs.common import read_metrics

KEYS = ("targets_reached", "ended_by_drop", "final/consecutive_successes", "action_std")


def mean(rows: list[dict], key: str) -> float:
    vals = [r[key] for r in rows if key in r and math.isfinite(r[key])]
    return sum(vals) / len(vals) if vals else math.nan


def sides(run: Path, last: int | None = None) -> tuple[dict, list[dict], list[dict]]:
    """The fork's ``forked_from``, its own rows and the source's as many rows before it."""
    meta = json.loads((run / "run.json").read_text())
    origin = meta.get("forked_from")
    if not origin:
        raise SystemExit(f"{run} is not a fork (its run.json has no forked_from)")
    rows = read_metrics(run)
    at = int(origin["iteration"])
    before = [r for r in rows if r["iteration"] <= at]
    after = [r for r in rows if r["iteration"] > at]
    if last is not None:
        after = after[-last:]
    return origin, after, before[-len(after) :] if after else []


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("runs", nargs="+", help="forked run folders (each with run.json, metrics.csv)")
    p.add_argument("--keys", nargs="+", default=list(KEYS), help="metrics.csv columns")
    p.add_argument("--last", type=int, default=None, help="only the fork's last N iterations")
    a = p.parse_args(argv)
    if a.last is not None and a.last < 1:
        p.error(f"--last must be >= 1, got {a.last}")
    print("| fork | changed | iterations | env steps (M) | "
          + " | ".join(f"{k}: fork / source" for k in a.keys) + " |")  # fmt: skip
    print("|---|---|---|---|" + "---|" * len(a.keys))
    for name in a.runs:
        run = Path(name)
        origin, after, before = sides(run, a.last)
        if not after:
            print(f"| {run.name} | {' '.join(origin['sets'])} | 0 | – |" + " – |" * len(a.keys))
            continue
        span = f"{after[0]['env_steps'] / 1e6:.1f}–{after[-1]['env_steps'] / 1e6:.1f}"
        cells = [f"{mean(after, k):.3f} / {mean(before, k):.3f}" for k in a.keys]
        print(f"| {run.name} | {' '.join(origin['sets'])} | {len(after)} | {span} | "
              + " | ".join(cells) + " |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
