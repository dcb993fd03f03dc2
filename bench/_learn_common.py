"""What the rsl_rl learning benches (learn_reorient.py, learn_rotate_z.py) share: their common
options, train-or-reuse a run, and the training summary (throughput and first → last trends)."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

from dexrl.cli import main as dexrl_main
from dexrl.runs.lifecycle import Run


def parser(doc: str, episodes: int, num_envs: int) -> argparse.ArgumentParser:
    """The options every learning bench takes."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--minutes", type=float, default=15.0, help="training wall-clock budget")
    p.add_argument("--hand", default="shadow-like")
    p.add_argument("--preset", default="cpu")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=episodes, help="evaluation episodes per seed")
    p.add_argument("--seeds", default="42,663,9049")
    p.add_argument("--num-envs", type=int, default=num_envs, help="parallel evaluation envs")
    p.add_argument("--run-dir", default="runs/bench")
    p.add_argument("--name", default=None)
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--skip-train", metavar="RUN", default=None, help="evaluate an existing run")
    return p


def threads(a) -> list[str]:
    return ["--threads", str(a.threads)] if a.threads else []


def train_or_open(task: str, a, extra: list[str] = ()) -> tuple[int, Path]:
    """(0, run) of ``--skip-train``, else trains a new run (``dexrl train TASK``) and returns
    (its exit code, its folder); an interrupted training (130) still counts as trained."""
    if a.skip_train:
        return 0, Path(a.skip_train)
    name = a.name or f"{a.hand}-{time.strftime('%Y%m%d-%H%M%S')}"
    sets = [x for s in a.sets for x in ("--set", s)]
    t0 = time.time()
    rc = dexrl_main(
        ["train", task, "--hand", a.hand, "--preset", a.preset, "--seed", str(a.seed),
         "--minutes", str(a.minutes), "--run-dir", a.run_dir, "--name", name, *sets,
         *threads(a), *extra]
    )  # fmt: skip
    run = Path(a.run_dir) / task / name
    if rc in (0, 130):
        print(f"bench: trained {(time.time() - t0) / 60:.1f} min → {run}")
        rc = 0
    return rc, run


def print_training(run: Path, rows: list[dict], trend_keys: tuple[str, ...]) -> None:
    """The run (its hand, preset, seed and ``--set`` as it was created: with ``--skip-train``
    the bench's flags are not its), its env-steps/s (seconds summed over iterations, so that
    resumed runs count right) and the mean of each of ``trend_keys`` over the first and the
    last 10 iterations."""
    steps = rows[-1]["env_steps"] if rows else 0
    prev = [0.0] + [r["env_steps"] for r in rows[:-1]]
    secs = sum((r["env_steps"] - p0) / r["steps_per_s"] for r, p0 in zip(rows, prev)) or math.nan
    opened = Run.open(run)
    argv = opened.meta.get("argv", [])
    sets = [v for k, v in zip(argv, argv[1:]) if k == "--set"]
    print()
    print(f"bench: {run}  hand {opened.hand}  preset {opened.meta.get('preset', '?')}  "
          f"seed {opened.seed}  sets {' '.join(sets) or '-'}")  # fmt: skip
    print(f"bench: training {len(rows)} iterations, {steps:,.0f} env steps in {secs / 60:.1f} min "
          f"→ {steps / secs:,.0f} env-steps/s incl. updates (summed iteration times)")  # fmt: skip
    for key in trend_keys:
        head = [r[key] for r in rows[:10] if math.isfinite(r.get(key, math.nan))]
        tail = [r[key] for r in rows[-10:] if math.isfinite(r.get(key, math.nan))]
        if head and tail:
            print(f"bench: training {key} {sum(head) / len(head):.3f} (first 10 iterations) → "
                  f"{sum(tail) / len(tail):.3f} (last 10)")  # fmt: skip
