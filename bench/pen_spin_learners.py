"""SB3 against rsl_rl on pen spinning: which one learns faster per wall-clock minute.

    python bench/pen_spin_learners.py --minutes 45 --seed 0

Both learners train the full variant on the default hand (``shadow_hand`` when its model is
available) on the same batched env, at the same time, one thread each (one core each on a
2-core machine), for ``--minutes`` of wall-clock time each. What they share: the task's ``cpu``
preset (twist progress weighted 50, the 0.5 Hz clock), 64 worlds × 32 steps per world per
update (2,048 samples), actor and critic MLPs of 3 × 256, an exploration std fixed at 0.1,
10 epochs of 4 minibatches, lr 3e-4, γ 0.99, λ 0.95, clip 0.2. What differs is each library's
own way: SB3 normalises observations and returns (VecNormalize), weighs the value loss 0.5
and clips gradients at 0.5, and its critic sees the ``policy`` observation; rsl_rl normalises
observations (its empirical normaliser), scales rewards by 0.01, weighs a clipped value loss
1.0 and clips gradients at 1.0, and its critic sees the privileged ``critic`` group (the
asymmetric actor-critic of the house's rsl_rl learner).

Then, every ``--every`` minutes of training time, for each run: its env steps, the share of
the training episodes that ended in that window with a success and their final rotation
(sampled actions; the mean over the updates in which episodes ended), and the protocol evaluation (3 evaluation seeds × ``--episodes``, mean
actions) of its last checkpoint saved by then. The bench spans sittings: a run short of its
minutes is resumed, and every checkpoint's evaluation is kept in ``RUN/eval/learners-*.json``
and reused. ``--skip-train`` only reads and evaluates what is there.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from dexrl.eval import pen_spin as ev
from dexrl.eval import pen_spin_cli
from dexrl.runs.common import atomic_write_text
from dexrl.runs.lifecycle import Run

TASK = "pen-spin"
SHARED = ["--preset", "cpu"]
LEARNERS = {
    "sb3-ppo": ["--variant", "full", "--set", "n_envs=64", "--set", "n_steps=32"],
    "rsl-ppo": ["--learner", "rsl-ppo", "--set", "num_envs=64", "--set", "num_steps_per_env=32",
                "--set", "rnn_type=none", "--set", "actor_hidden_dims=256,256,256",
                "--set", "critic_hidden_dims=256,256,256", "--set", "init_std=0.1",
                "--set", "learn_std=false", "--set", "num_learning_epochs=10",
                "--set", "num_mini_batches=4"],
}  # fmt: skip
"""Each learner's ``dexrl train pen-spin`` options (beside ``--preset cpu``)."""
# a run's columns in metrics.csv: env steps, training success share, final rotation
COLUMNS = {
    "sb3-ppo": ("timesteps", "rollout/success_rate", "rollout/ep_rotation"),
    "rsl-ppo": ("env_steps", "final/is_success", "final/rotation"),
}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--minutes", type=float, default=45.0, help="training time per learner")
    p.add_argument("--every", type=float, default=5.0, help="minutes between table rows")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hand", default=None, help="default: the task's (shadow_hand if present)")
    p.add_argument("--episodes", type=int, default=5, help="per evaluation seed")
    p.add_argument("--root", default="runs/bench_pen_learners")
    p.add_argument("--runs", nargs=2, metavar=("SB3_RUN", "RSL_RUN"), default=None,
                   help="evaluate these run folders instead of ROOT/pen-spin/<learner>-s<seed>")  # fmt: skip
    p.add_argument("--skip-train", action="store_true", help="read and evaluate only")
    a = p.parse_args()
    if a.minutes <= 0 or a.every <= 0 or a.episodes < 1:
        p.error(f"--minutes ({a.minutes}) and --every ({a.every}) must be > 0, --episodes "
                f"({a.episodes}) >= 1")  # fmt: skip
    from dexrl import registry

    a.hand = a.hand or registry.default_hand(TASK)
    paths = {name: Path(a.runs[i]) if a.runs else Path(a.root) / TASK / f"{name}-s{a.seed}"
             for i, name in enumerate(LEARNERS)}  # fmt: skip
    t0 = time.time()
    if not a.skip_train:
        rc = train_all(paths, a)
        if rc:
            return rc
    runs = {name: Run.open(path) for name, path in paths.items()}
    for name, run in runs.items():
        if run.learner != name:
            p.error(f"{run.dir} was trained with {run.learner}, not {name}")
    print(f"\n{a.hand}: {len(ev.EvalConfig().seeds)} evaluation seeds × {a.episodes} episodes "
          f"per checkpoint, mean actions; training figures over the episodes that ended in "
          f"each window, sampled actions\n")  # fmt: skip
    print(table(runs, a))
    print(f"\nbench time {time.time() - t0:.0f} s (training and evaluation)")
    return 0


def trained_seconds(path: Path) -> float:
    """Training wall time of a run over all its sittings (``time_s`` of its last metrics row)."""
    if not (path / "checkpoints" / "latest.pt").is_file():
        return 0.0
    rows = Run.open(path).metrics().rows
    times = [float(r["time_s"]) for r in rows if r.get("time_s")]
    return times[-1] if times else 0.0


def train_all(paths: dict[str, Path], a) -> int:
    """Train (or resume) every learner's run to ``a.minutes``, all at once, one thread each."""
    procs = {}
    for name, path in paths.items():
        left = a.minutes - trained_seconds(path) / 60
        if left < 0.5:
            print(f"{name}: {trained_seconds(path) / 60:.1f} min trained already → {path}")
            continue
        where = (["--resume", str(path)] if (path / "checkpoints" / "latest.pt").is_file() else
                 [*SHARED, *LEARNERS[name], "--seed", str(a.seed), "--hand", a.hand,
                  "--run-dir", str(path.parent.parent), "--name", path.name])  # fmt: skip
        cmd = [sys.executable, "-m", "dexrl.cli", "train", TASK, *where,
               "--minutes", f"{left:.2f}", "--threads", "1", "--quiet"]  # fmt: skip
        print(f"{name}: training {left:.1f} min → {path}", flush=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        log = open(path.parent / f"{path.name}.log", "a")  # noqa: SIM115 - the child's log
        procs[name] = (subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                        env=dict(os.environ)), log)  # fmt: skip
    rc = 0
    for name, (proc, log) in procs.items():
        rc = proc.wait() or rc
        log.close()
        if proc.returncode:
            print(f"{name}: training failed (rc {proc.returncode}); see {log.name}")
    return rc


def checkpoints(run, episodes: int) -> list[tuple[int, Path | None]]:
    """(env steps, file) of every checkpoint of a run (the numbered ones, and ``latest.pt``
    where it holds steps none of them does), by steps; a kept evaluation whose checkpoint is
    gone (a run copied without its numbered checkpoints) counts, with file None."""
    out: dict[int, Path | None] = {}
    folder = run.dir / "checkpoints"
    for f in [*sorted(folder.glob("model_*.pt")), folder / "latest.pt"]:
        if f.is_file():
            ck = run.load_checkpoint(f)
            out.setdefault(int(ck.get("env_steps", ck.get("timesteps", 0))), f)
    for f in (run.dir / "eval").glob(f"learners-*-e{episodes}.json"):
        out.setdefault(int(json.loads(f.read_text())["steps"]), None)
    return sorted(out.items())


def evaluate(run, steps: int, path: Path | None, episodes: int) -> dict:
    """Protocol metrics of one checkpoint, cached in ``RUN/eval/learners-<steps>-e<episodes>.json``."""
    cache = run.dir / "eval" / f"learners-{steps}-e{episodes}.json"
    if cache.is_file():
        return {k: tuple(v) for k, v in json.loads(cache.read_text())["result"].items()}
    t = time.time()
    res = pen_spin_cli.evaluate_run(run, ev.EvalConfig(episodes=episodes), checkpoint=path)
    print(f"{run.dir.name}: evaluated {path.name} ({steps:,} steps) in {time.time() - t:.0f} s",
          flush=True)  # fmt: skip
    cache.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(cache, json.dumps({"steps": steps, "result": res}, indent=1))
    return res


def table(runs: dict, a) -> str:
    lines = ["| minutes | learner | env steps | training success share | training final rotation "
             "(rad) | checkpoint (steps) | protocol success rate | protocol final rotation (rad) |",
             "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    marks = np.arange(a.every, a.minutes + 1e-6, a.every)
    for name, run in runs.items():
        x, won, rot = COLUMNS[name]
        rows = [r for r in run.metrics().rows if r.get("time_s")]
        cks = checkpoints(run, a.episodes)
        start = 0.0
        for m in marks:
            window = [r for r in rows if start < float(r["time_s"]) <= 60 * m]
            start = 60 * m
            if not window:
                continue
            steps = int(float(window[-1][x]))

            def mean(key, window=window):
                # over the updates in which episodes ended (rsl_rl's logger repeats the last
                # ended episodes' figures in the others, SB3 leaves them empty)
                ended = [r for r in window if float(r.get("episodes_ended") or 1) > 0]
                v = [float(r[key]) for r in ended if r.get(key) not in (None, "", "nan")]
                v = [u for u in v if u == u]
                return f"{np.mean(v):.2f}" if v else "–"

            saved = [(s, f) for s, f in cks if s <= steps]
            cell = "– | – | –"
            if saved:
                s, f = saved[-1]
                res = evaluate(run, s, f, a.episodes)
                cell = (f"{s:,} | {res['success'][0]:.2f} ± {res['success'][1]:.2f} | "
                        f"{res['rotation'][0]:.2f} ± {res['rotation'][1]:.2f}")  # fmt: skip
            lines.append(f"| {m:g} | {name} | {steps:,} | {mean(won)} | {mean(rot)} | {cell} |")
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
