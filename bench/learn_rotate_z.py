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

import json

from _learn_common import parser, print_training, threads, train_or_open

from dexrl.cli import main as dexrl_main
from dexrl.runs.common import read_metrics

POLICIES = ("trained", "random", "zero")


def main(argv: list[str] | None = None) -> int:
    p = parser(__doc__, episodes=20, num_envs=20)
    p.add_argument("--iterations", type=int, default=None, help="cap on training iterations")
    p.add_argument("--quiet", action="store_true", help="no per-iteration training lines")
    a = p.parse_args(argv)
    extra = (["--iterations", str(a.iterations)] if a.iterations else []) + (
        ["--quiet"] if a.quiet else []
    )
    rc, run = train_or_open("rotate-z", a, extra)
    if rc:
        return rc
    rows = read_metrics(run)
    ev = ["--episodes", str(a.episodes), "--seeds", a.seeds, "--num-envs", str(a.num_envs)]
    res = {}
    for pol in POLICIES:
        rc = dexrl_main(["eval", str(run), *ev, "--policy", pol, *threads(a)])
        if rc:
            return rc
        res[pol] = json.loads((run / "eval" / f"{pol}.json").read_text())["all"]
    print_training(run, rows, ("final/rotation", "metrics/angvel_z", "reward"))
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
