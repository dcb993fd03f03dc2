"""Does PPO learn rotation about the palm normal on this CPU? Train for a budget, then evaluate.

    python bench/learn_rotate_z.py --minutes 15 --hand shadow-like [--set weights.wobble=0.2]

Trains from scratch (``dexrl train rotate-z``, preset ``cpu`` unless told otherwise), then runs
the protocol of docs/tasks/rotate-z.md (seeds 42, 663, 9049; ``--episodes`` per seed) for the
trained policy, a uniform-random policy and a zero-action policy on the same hand and config,
and prints the mean rotation per episode, mean ω_z, drops per 100 episodes, the episode length
and the training throughput (env-steps/s including the PPO updates). The trained policy counts
as having learned when its mean rotation per episode is above both baselines'.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

from dexrl.cli import main as dexrl_main
from dexrl.runs.common import read_metrics

POLICIES = ("trained", "random", "zero")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=15.0, help="training wall-clock budget")
    p.add_argument("--iterations", type=int, default=None, help="cap on training iterations")
    p.add_argument("--hand", default="shadow-like")
    p.add_argument("--preset", default="cpu")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=20, help="evaluation episodes per seed")
    p.add_argument("--seeds", default="42,663,9049")
    p.add_argument("--num-envs", type=int, default=20, help="parallel evaluation envs")
    p.add_argument("--run-dir", default="runs/bench")
    p.add_argument("--name", default=None)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--quiet", action="store_true", help="no per-iteration training lines")
    p.add_argument("--skip-train", metavar="RUN", default=None, help="evaluate an existing run")
    a = p.parse_args(argv)
    threads = ["--threads", str(a.threads)] if a.threads else []
    if a.skip_train:
        run = Path(a.skip_train)
    else:
        name = a.name or f"{a.hand}-{time.strftime('%Y%m%d-%H%M%S')}"
        sets = [x for s in a.sets for x in ("--set", s)]
        extra = (["--iterations", str(a.iterations)] if a.iterations else []) + (
            ["--quiet"] if a.quiet else []
        )
        t0 = time.time()
        rc = dexrl_main(
            ["train", "rotate-z", "--hand", a.hand, "--preset", a.preset, "--seed", str(a.seed),
             "--minutes", str(a.minutes), "--run-dir", a.run_dir, "--name", name, *sets,
             *threads, *extra]
        )  # fmt: skip
        if rc not in (0, 130):
            return rc
        run = Path(a.run_dir) / "rotate-z" / name
        print(f"bench: trained {(time.time() - t0) / 60:.1f} min → {run}")
    rows = read_metrics(run)
    ev = ["--episodes", str(a.episodes), "--seeds", a.seeds, "--num-envs", str(a.num_envs)]
    res = {}
    for pol in POLICIES:
        rc = dexrl_main(["eval", str(run), *ev, "--policy", pol, *threads])
        if rc:
            return rc
        res[pol] = json.loads((run / "eval" / f"{pol}.json").read_text())["all"]
    steps = rows[-1]["env_steps"] if rows else 0
    # seconds spent in iterations (rollout + update), summed, so that resumed runs count right
    prev = [0.0] + [r["env_steps"] for r in rows[:-1]]
    secs = sum((r["env_steps"] - p0) / r["steps_per_s"] for r, p0 in zip(rows, prev)) or math.nan
    print()
    print(f"bench: {run}  hand {a.hand}  preset {a.preset}  sets {a.sets or '-'}")
    print(f"bench: training {len(rows)} iterations, {steps:,.0f} env steps in {secs / 60:.1f} min "
          f"→ {steps / secs:,.0f} env-steps/s incl. updates (summed iteration times)")  # fmt: skip
    for key in ("final/rotation", "metrics/angvel_z", "reward"):
        head = [r[key] for r in rows[:10] if math.isfinite(r.get(key, math.nan))]
        tail = [r[key] for r in rows[-10:] if math.isfinite(r.get(key, math.nan))]
        if head and tail:
            print(f"bench: training {key} {sum(head) / len(head):.3f} (first 10 iterations) → "
                  f"{sum(tail) / len(tail):.3f} (last 10)")  # fmt: skip
    print("\n| policy | rotation / episode (rad, ± std) | mean ω_z (rad/s) | rotation / s (rad/s) "
          "| steps / episode | drops / 100 |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for pol, r in res.items():
        print(f"| {pol} | {r['rotation']:.2f} ± {r['rotation_std']:.2f} | {r['angvel_z']:.3f} | "
              f"{r['rate']:.3f} | {r['episode_steps']:.1f} | {r['drops_per_100']:.1f} |")  # fmt: skip
    best = max(res["random"]["rotation"], res["zero"]["rotation"])
    learned = res["trained"]["rotation"] > best
    print(f"bench: trained policy {'ABOVE' if learned else 'NOT above'} both baselines "
          f"(mean rotation per episode {res['trained']['rotation']:.2f} rad against "
          f"{best:.2f})")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
