"""Does PPO learn reorientation on this CPU? Train for a wall-clock budget, then evaluate.

    python bench/learn_reorient.py --minutes 15 --hand shadow-like [--set weights.dist=0]

Trains from scratch (``dexrl train reorient``, preset ``cpu`` unless told otherwise), then runs
the paper's protocol (docs/tasks/reorient.md) (seeds 42, 663, 9049; ``--episodes`` per seed) for the trained policy, a
uniform-random policy and a zero-action policy on the same hand and config, and prints average
consecutive successes, steps per episode, drops/timeouts and the training throughput
(env-steps/s including the PPO updates).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from dexrl.cli import main as dexrl_main
from dexrl.runs.common import read_metrics


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=15.0, help="training wall-clock budget")
    p.add_argument("--hand", default="shadow-like")
    p.add_argument("--preset", default="cpu")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=100, help="evaluation episodes per seed")
    p.add_argument("--seeds", default="42,663,9049")
    p.add_argument("--num-envs", type=int, default=50, help="parallel evaluation envs")
    p.add_argument("--run-dir", default="runs/bench")
    p.add_argument("--name", default=None)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument(
        "--near",
        type=float,
        default=None,
        metavar="RAD",
        help="also evaluate on the reduced task of targets at most RAD from the cube",
    )
    p.add_argument("--skip-train", metavar="RUN", default=None, help="evaluate an existing run")
    a = p.parse_args(argv)
    threads = ["--threads", str(a.threads)] if a.threads else []
    if a.skip_train:
        run = Path(a.skip_train)
    else:
        name = a.name or f"{a.hand}-{time.strftime('%Y%m%d-%H%M%S')}"
        sets = [x for s in a.sets for x in ("--set", s)]
        t0 = time.time()
        rc = dexrl_main(
            ["train", "reorient", "--hand", a.hand, "--preset", a.preset, "--seed", str(a.seed),
             "--minutes", str(a.minutes), "--run-dir", a.run_dir, "--name", name, *sets, *threads]
        )  # fmt: skip
        if rc not in (0, 130):
            return rc
        train_s = time.time() - t0
        run = Path(a.run_dir) / "reorient" / name
        print(f"bench: trained {train_s / 60:.1f} min → {run}")
    rows = read_metrics(run)
    ev = ["--episodes", str(a.episodes), "--seeds", a.seeds, "--num-envs", str(a.num_envs)]
    tables = {}
    for near in [None] + ([a.near] if a.near else []):
        res = tables.setdefault(near, {})
        extra = ["--target-max-angle", str(near)] if near else []
        for pol in ("trained", "random", "zero"):
            rc = dexrl_main(["eval", str(run), *ev, "--policy", pol, *extra, *threads])
            if rc:
                return rc
            name = f"{pol}_near{near:.2f}" if near else pol
            res[pol] = json.loads((run / "eval" / f"{name}.json").read_text())["all"]
    steps = rows[-1]["env_steps"] if rows else 0
    # seconds spent in iterations (rollout + update), summed, so resumed runs count right
    prev = [0.0] + [r["env_steps"] for r in rows[:-1]]
    secs = sum((r["env_steps"] - p0) / r["steps_per_s"] for r, p0 in zip(rows, prev)) or math.nan
    cs_key = "final/consecutive_successes"
    first = [r for r in rows if math.isfinite(r.get(cs_key, math.nan))][:5]
    print()
    print(f"bench: {run}  hand {a.hand}  sets {a.sets or '-'}")
    print(
        f"bench: training {len(rows)} iterations, {steps:,.0f} env steps in {secs / 60:.1f} min "
        f"→ {steps / secs:,.0f} env-steps/s incl. updates (summed iteration times)"
    )
    if first and rows:
        c0 = sum(r[cs_key] for r in first) / len(first)
        print(f"bench: training consecutive successes {c0:.3f} (first) → "
              f"{rows[-1].get(cs_key, float('nan')):.3f} (last)")  # fmt: skip
        for key in ("targets_reached", "metrics/angle_to_target", "reward"):
            head = [r[key] for r in rows[:10] if key in r]
            tail = [r[key] for r in rows[-10:] if key in r]
            if head and tail:
                print(f"bench: training {key} {sum(head) / len(head):.3f} (first 10 iterations)"
                      f" → {sum(tail) / len(tail):.3f} (last 10)")  # fmt: skip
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
