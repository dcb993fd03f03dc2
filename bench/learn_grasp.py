"""Train the grasping FCN from scratch on this CPU, print success against attempts and grasp
attempts per second (rendering, simulation and learning included), then Table 1 for the
trained policy against random grasps on object pixels.

    python bench/learn_grasp.py                                  # three-finger, 1500 attempts
    python bench/learn_grasp.py --gripper two-finger --attempts 1500
    python bench/learn_grasp.py --skip-train runs/bench_grasp/grasp/NAME --trials 30

The run uses ``--preset cpu`` (the small trunk, Adam at 1e-3; ``dexrl.learners.fcn_q``) on the
``clutter`` scenario; ``--minutes`` caps the training's wall clock. The success-against-attempts
table is read from the run's ``metrics.csv`` (all attempts, the ε = 0.5 exploratory ones
included, and the greedy ones alone). See docs/tasks/grasp.md "Measured".
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from dexrl import cli


def curve(rows: list[dict], every: int) -> list[tuple[int, float, float | None, float]]:
    """(attempts, success of all, of greedy attempts, attempts/s) per ``every`` attempts."""
    out, last_t, last_a = [], 0.0, 0
    for lo in range(0, int(rows[-1]["attempts"]) if rows else 0, every):
        sel = [r for r in rows if lo < r["attempts"] <= lo + every]
        if not sel:
            continue
        g = [r["greedy_success_rate"] for r in sel if "greedy_success_rate" in r]
        a, t = sel[-1]["attempts"], sel[-1]["time_s"]
        rate = (a - last_a) / max(t - last_t, 1e-9)
        out.append((int(a), float(np.mean([r["success_rate"] for r in sel])),
                    float(np.mean(g)) if g else None, rate))  # fmt: skip
        last_t, last_a = t, a
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--gripper", default="three-finger", choices=["three-finger", "two-finger"])
    p.add_argument("--attempts", type=int, default=1500)
    p.add_argument("--minutes", type=float, default=None)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--trials", type=int, default=30, help="Table 1 attempts per scenario")
    p.add_argument("--every", type=int, default=100, help="rows of the learning curve")
    p.add_argument("--root", default="runs/bench_grasp")
    p.add_argument("--skip-train", default=None, metavar="RUN", help="evaluate this run only")
    a = p.parse_args()
    if a.attempts < 1 or a.trials < 1 or a.every < 10:
        p.error("--attempts and --trials must be >= 1, --every >= 10")
    from dexrl.runs.common import read_metrics

    t0 = time.time()
    if a.skip_train:
        run = Path(a.skip_train)
    else:
        name = f"{time.strftime('%Y%m%d-%H%M%S')}-{a.gripper}"
        sets = [x for kv in a.set for x in ("--set", kv)]
        argv = ["train", "grasp", "--hand", a.gripper, "--preset", "cpu", "--seed", str(a.seed),
                "--timesteps", str(a.attempts), "--run-dir", a.root, "--name", name, "--quiet",
                "--threads", "1", *sets]  # fmt: skip
        if a.minutes is not None:
            argv += ["--minutes", str(a.minutes)]
        rc = cli.main(argv)
        if rc not in (0, 130):
            return rc
        run = Path(a.root) / "grasp" / name
    rows = read_metrics(run)
    if not rows:
        print(f"no metrics in {run}")
        return 1
    print(f"\n{run}: {int(rows[-1]['attempts'])} attempts in {rows[-1]['time_s']:.0f} s "
          f"({rows[-1]['attempts'] / rows[-1]['time_s']:.2f} attempts/s, rendering, physics, "
          f"IK and learning included)\n")  # fmt: skip
    print("| attempts | success, all attempts | success, greedy attempts | attempts/s |")
    print("|---|---|---|---|")
    for n, s_all, s_g, rate in curve(rows, a.every):
        print(f"| {n} | {s_all:.2f} | {'' if s_g is None else f'{s_g:.2f}'} | {rate:.2f} |")
    print()
    rc = cli.main(["eval", str(run), "--trials", str(a.trials)])
    print(f"total {time.time() - t0:.0f} s")
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
