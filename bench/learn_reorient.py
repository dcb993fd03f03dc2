"""Does PPO learn reorientation on this CPU? Train for a wall-clock budget, then evaluate.

    python bench/learn_reorient.py --minutes 15 --hand shadow-like [--set weights.dist=0]

Trains from scratch (``dexrl train reorient``, preset ``cpu`` unless told otherwise), then runs
the paper's protocol (docs/tasks/reorient.md) (seeds 42, 663, 9049; ``--episodes`` per seed) for the trained policy, a
uniform-random policy and a zero-action policy on the same hand and config, and prints average
consecutive successes, steps per episode, drops/timeouts and the training throughput
(env-steps/s including the PPO updates).
"""

from __future__ import annotations

import json
import math

from _learn_common import parser, print_training, threads, train_or_open

from dexrl.cli import main as dexrl_main
from dexrl.runs.common import read_metrics


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__, episodes=100, num_envs=50)
    p.add_argument(
        "--near",
        type=float,
        default=None,
        metavar="RAD",
        help="also evaluate on the reduced task of targets at most RAD from the cube",
    )
    a = p.parse_args(argv)
    rc, run = train_or_open("reorient", a)
    if rc:
        return rc
    rows = read_metrics(run)
    ev = ["--episodes", str(a.episodes), "--seeds", a.seeds, "--num-envs", str(a.num_envs)]
    tables = {}
    for near in [None] + ([a.near] if a.near else []):
        res = tables.setdefault(near, {})
        extra = ["--target-max-angle", str(near)] if near else []
        for pol in ("trained", "random", "zero"):
            rc = dexrl_main(["eval", str(run), *ev, "--policy", pol, *extra, *threads(a)])
            if rc:
                return rc
            name = f"{pol}_near{near:.2f}" if near else pol
            res[pol] = json.loads((run / "eval" / f"{name}.json").read_text())["all"]
    cs_key = "final/consecutive_successes"
    first = [r for r in rows if math.isfinite(r.get(cs_key, math.nan))][:5]
    print_training(run, rows, ("targets_reached", "metrics/angle_to_target", "reward"))
    if first and rows:
        c0 = sum(r[cs_key] for r in first) / len(first)
        print(f"bench: training consecutive successes {c0:.3f} (first) → "
              f"{rows[-1].get(cs_key, float('nan')):.3f} (last)")  # fmt: skip
    for near, res in tables.items():
        what = "paper protocol (uniform SO(3) targets)"
        if near:
            what = f"reduced task: targets ≤ {near:.2f} rad from the cube (not the protocol)"
        print(f"\nbench: {what}")
        print("| policy | consecutive successes (± seed std) | steps / episode | drop | timeout |")
        print("|---|---|---|---|---|")
        for pol, r in res.items():
            print(
                f"| {pol} | {r['consecutive_successes']:.3f} ± "
                f"{r['consecutive_successes_std']:.3f} | {r['episode_steps']:.1f} | "
                f"{r['ended_by_drop']} | {r['ended_by_timeout']} |"
            )
        best = max(res["random"]["consecutive_successes"], res["zero"]["consecutive_successes"])
        learned = res["trained"]["consecutive_successes"] > best
        print(f"bench: trained policy {'ABOVE' if learned else 'NOT above'} both baselines")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
