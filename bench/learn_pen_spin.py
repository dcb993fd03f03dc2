"""Train each pen-spinning PPO variant from scratch on this CPU and evaluate all the rows.

    python bench/learn_pen_spin.py --baselines-only --episodes 10   # the scripted, searched,
                                                                    # random and zero rows only
    python bench/learn_pen_spin.py --baselines-only --set init_noise=0.005   # the former start

The paper trains ≥ 200k steps with n_steps 8192 (``--preset paper``). This CPU benchmark
defaults to ``--preset cpu`` (``dexrl.learners.sb3_ppo.PRESETS`` and
``dexrl.tasks.pen_spin.PRESETS``: trial PS7's recipe, 8 worlds × 256 steps per update,
exploration std fixed at 0.1 (PS12), VecNormalize, the task's 0.5 Hz clock, twist progress
weighted 50) and a fixed budget per run (``--timesteps``, default 1 M steps: 40–46 minutes of
one thread, two trainings on a 2-core machine). On the default start (the pen slid ±1.5 cm
along its axis, trials PS25–PS27) the full runs first succeeded at 416–754 k steps.
Rows: the scripted phase-timed gait, the searched open-loop gait (a reference), the random
policy, then PPO (full), PPO (sparse reward) and PPO (no touch), each trained with every
``--train-seeds`` seed. Every run is evaluated with the same protocol (3 evaluation seeds ×
``--episodes`` episodes, deterministic = mean actions); a PPO row is the mean ± std over its
training seeds of the runs' protocol means. ``--stochastic`` adds the PPO rows again with
sampled actions. See docs/tasks/pen-spin.md "Evaluation".

The bench spans sittings: run ``ROOT/pen-spin/<variant>-s<seed>`` is trained to the budget,
resumed from its checkpoint when it exists and is short of it, and skipped when it has it, so
that the same command, interrupted (Ctrl-C or ``kill -TERM`` saves a checkpoint) and run again,
goes on where it stopped. ``--train-only`` trains without evaluating (one process per core:
give each its own ``--variants`` / ``--train-seeds``). A run's evaluation is kept in
``RUN/eval/bench-*.json`` and reused while its checkpoint is the same (``--fresh`` evaluates
again), so that finished runs can be evaluated while others still train. The output ends
with one line per run: its steps, its training wall time over all its sittings, its first
training success, and its own protocol result.

    python bench/learn_pen_spin.py --train-seeds 0 --variants full --timesteps 600000
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from dexrl import cli
from dexrl.eval import pen_spin as ev
from dexrl.eval import pen_spin_cli
from dexrl.learners import sb3_ppo
from dexrl.runs.lifecycle import Run

TASK = "pen-spin"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--timesteps", type=int, default=1_000_000, help="per run (default: 1 M)")
    p.add_argument("--preset", choices=sorted(sb3_ppo.PRESETS), default="cpu")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="overrides")
    p.add_argument("--hand", default=None, help="default: the task's (shadow_hand if present)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--train-seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--root", default="runs/bench_pen_spin")
    p.add_argument("--variants", nargs="+", default=list(sb3_ppo.VARIANTS))
    p.add_argument("--train-only", action="store_true", help="train (or resume), do not evaluate")
    p.add_argument("--stochastic", action="store_true", help="also rows with sampled actions")
    p.add_argument("--fresh", action="store_true",
                   help="evaluate every run again (default: reuse RUN/eval/bench-*.json when "
                        "its checkpoint, seeds and episodes are the same)")  # fmt: skip
    p.add_argument(
        "--baselines-only",
        action="store_true",
        help="evaluate the scripted, searched, random and zero rows only (no training)",
    )
    a = p.parse_args()
    from dexrl import registry

    a.hand = a.hand or registry.default_hand(TASK)
    if a.baselines_only:
        t = time.time()
        cfg = ev.EvalConfig(episodes=a.episodes)
        task_cfg = pen_spin_cli.perturbed(registry.preset(TASK, a.preset), a.set)
        results = {}
        for name in (*ev.BASELINES, "zero"):
            results[name] = ev.evaluate(
                lambda n: registry.make_env(TASK, n, a.hand, task_cfg, nthread=1),
                lambda env, seed, name=name: ev.baseline(name, env, seed), cfg)  # fmt: skip
        changed = f", {', '.join(a.set)}" if a.set else ""
        print(f"{a.hand}, task preset {a.preset}{changed}: {len(cfg.seeds)} seeds × "
              f"{a.episodes} episodes per row, {time.time() - t:.0f} s")  # fmt: skip
        print(ev.to_markdown(results))
        return 0
    stamp = time.strftime("%Y%m%d-%H%M%S")
    runs: dict[str, list[str]] = {}
    steps: dict[str, int] = {}  # run folder → its checkpoint's steps
    t0 = time.time()
    sets = [x for kv in a.set for x in ("--set", kv)]
    for variant in a.variants:
        for seed in a.train_seeds:
            t = time.time()
            path = Path(a.root) / TASK / f"{variant}-s{seed}"
            done = checkpoint_steps(path)
            runs.setdefault(variant, []).append(str(path))
            steps[str(path)] = done
            if done >= a.timesteps:
                print(f"{variant} seed {seed}: {done:,} steps already → {path}", flush=True)
                continue
            where = (["--resume", str(path)] if done else
                     ["--variant", variant, "--seed", str(seed), "--preset", a.preset,
                      "--hand", a.hand, *sets, "--run-dir", a.root, "--name", path.name])  # fmt: skip
            rc = cli.main(["train", TASK, *where, "--timesteps", str(a.timesteps),
                           "--threads", "1", "--quiet"])  # fmt: skip
            if rc != 0:
                return rc
            n = steps[str(path)] = checkpoint_steps(path)
            dt = time.time() - t
            print(f"trained {variant} seed {seed}: {done:,} → {n:,} steps in {dt:.0f} s "
                  f"({(n - done) / dt:.0f} steps/s) → {path}", flush=True)  # fmt: skip
            if n < a.timesteps:
                print("interrupted: run the same command again to go on", flush=True)
                return 1
    if a.train_only:
        return 0
    t = time.time()
    cfg = ev.EvalConfig(episodes=a.episodes)
    opened = {variant: [Run.open(p) for p in paths] for variant, paths in runs.items()}
    results = pen_spin_cli.evaluate_baselines(next(iter(opened.values()))[0], cfg)
    modes = [True, False] if a.stochastic else [True]
    evaluated: dict[str, dict] = {}
    for deterministic in modes:
        for variant, vruns in opened.items():
            per_run = [run_result(r, steps[path], cfg, deterministic, a.fresh)
                       for path, r in zip(runs[variant], vruns)]  # fmt: skip
            if deterministic:
                evaluated.update({r.dir.name: res for r, res in zip(vruns, per_run)})
            name = pen_spin_cli.ROW_NAMES[variant] + ("" if deterministic else ", sampled actions")
            name += f" ({len(vruns)} training seeds)"
            results[name] = {k: (float(np.mean([r[k][0] for r in per_run])),
                                 float(np.std([r[k][0] for r in per_run])))
                             for k in ev.METRICS}  # fmt: skip
    out = Path(a.root) / TASK / f"{stamp}-table"
    ev.write_tables(results, out)
    training = training_table(opened, evaluated)
    (out / "training.md").write_text(training + "\n")
    per_run = {v: {r.dir.name: evaluated[r.dir.name] for r in vruns} for v, vruns in opened.items()}
    baselines = {name: results[name] for name in ev.BASELINES}
    pen_spin_cli.plot_per_seed(per_run, baselines, out / "per_seed.png")
    print(
        f"evaluated in {time.time() - t:.0f} s; total {time.time() - t0:.0f} s; tables and "
        f"per_seed.png in {out}"
    )
    print("PPO rows: mean ± std over training seeds of each run's mean over 3 evaluation seeds")
    print(ev.to_markdown(results))
    print("\nThe trainings (from each run's metrics.csv, all its sittings together):\n")
    print(training)
    return 0


def checkpoint_steps(path: Path) -> int:
    """The env steps of run ``path``'s latest checkpoint (0 when it has none)."""
    if not (path / "checkpoints" / "latest.pt").is_file():
        return 0
    return int(Run.open(path).load_checkpoint()["timesteps"])


def run_result(run, steps: int, cfg, deterministic: bool, fresh: bool) -> dict:
    """The protocol metrics of one run, cached in ``RUN/eval/bench-*.json`` with ``steps``,
    those of the checkpoint they were measured on: a later bench (another sitting, more seeds)
    reuses them while the checkpoint, the seeds and the episodes are the same (``--fresh``:
    never)."""
    import json

    from dexrl.runs.common import atomic_write_text

    mode = "mean" if deterministic else "sampled"
    path = run.dir / "eval" / f"bench-{mode}-e{cfg.episodes}.json"
    key = {"timesteps": steps, "seeds": list(cfg.seeds), "episodes": cfg.episodes,
           "max_steps": cfg.max_steps}  # fmt: skip
    if not fresh and path.is_file():
        cached = json.loads(path.read_text())
        if all(cached.get(k) == v for k, v in key.items()):
            print(f"{run.dir.name}: the evaluation at {steps:,} steps from {path}", flush=True)
            return {k: tuple(v) for k, v in cached["result"].items()}
    res = pen_spin_cli.evaluate_run(run, cfg, deterministic)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps({**key, "result": res}, indent=1))
    return res


def training_table(opened: dict, evaluated: dict) -> str:
    """One row per training run: its steps, its training wall time summed over every sitting
    (the ``time_s`` column of metrics.csv), the first training rollout with a success, and its
    own protocol result (mean over the evaluation seeds)."""
    lines = ["| variant | run | steps | training wall time (min) | first training success at "
             "| its final rotation (rad) | its success rate |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for variant, vruns in opened.items():
        for r in vruns:
            rows = r.metrics().rows
            steps = int(float(rows[-1]["timesteps"])) if rows else 0
            times = [float(x["time_s"]) for x in rows if x.get("time_s")]
            minutes = f"{times[-1] / 60:.0f}" if times else "–"
            won = [int(float(x["timesteps"])) for x in rows
                   if float(x.get("rollout/success_rate") or 0) > 0]  # fmt: skip
            first = f"{won[0]:,} steps" if won else "never"
            res = evaluated[r.dir.name]
            lines.append(f"| {variant} | {r.dir.name} | {steps:,} | {minutes} | {first} | "
                         f"{res['rotation'][0]:.3g} | {res['success'][0]:.3g} |")  # fmt: skip
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
