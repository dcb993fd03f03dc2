"""Train the HiFun hierarchy and the flat baseline from scratch on this machine, then evaluate
both with the protocol (docs/tasks/hifun.md "Evaluation"):

    python bench/learn_hifun.py --task trigger-press --timesteps 3000 --seed 0
    python bench/learn_hifun.py --task unscrew --skill-steps 3000   # the residual skill first
    python bench/learn_hifun.py --task unscrew --ablations all       # + the seed's Table 2 rows

Each training is ``dexrl train hifun`` on the ``cpu`` preset with one thread; the printout is
the evaluation success against online env steps and wall time for each, then the protocol's
table (``--trials`` held-out episodes, ``--perturb-trials`` per perturbation) with the
scripted demonstrator and the arm alone beside them. ``--ablations`` adds the seed's Table 2
rows, each the hierarchy with one thing changed and the same seed and budget: the warm start
from demonstrations instead of DMP rollouts, one critic head, uniform intervention weights,
no interventions. Runs go to ``--root``; a run folder that exists is resumed (or reused when
it has its budget).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dexrl import cli
from dexrl.models.hifun_scene import TASKS
from dexrl.runs.common import read_metrics
from dexrl.runs.lifecycle import Run

ABLATIONS = {
    "demos": ["--set", "warm_start=demonstrations"],
    "singlehead": ["--set", "multi_head=false"],
    "uniform": ["--set", "agent.intervention_weighting=uniform"],
    "nointerv": ["--set", "interventions=false"],
}
"""The seed's Table 2: name → what differs from the hierarchy (``dexrl train hifun --set``)."""


def _ablations(text: str) -> list[str]:
    names = list(ABLATIONS) if text == "all" else [t for t in text.split(",") if t]
    bad = [n for n in names if n not in ABLATIONS]
    if bad:
        raise SystemExit(f"unknown ablation(s) {bad}; allowed: all, {', '.join(ABLATIONS)}")
    return names


def _train(root: Path, name: str, args: list[str], steps: int) -> Path:
    path = root / "hifun" / name
    t = time.time()
    if (path / "checkpoints" / "latest.pt").is_file():
        done = int(Run.open(path).load_checkpoint().get("steps", 0))
        if done < steps:
            rc = cli.main(["train", "hifun", "--resume", str(path), "--timesteps", str(steps),
                           "--threads", "1", "--quiet"])  # fmt: skip
            if rc not in (0, 130):
                raise SystemExit(rc)
    else:
        rc = cli.main(["train", "hifun", *args, "--timesteps", str(steps), "--threads", "1",
                       "--run-dir", str(root), "--name", name, "--quiet"])  # fmt: skip
        if rc not in (0, 130):
            raise SystemExit(rc)
    print(f"{name}: trained in {time.time() - t:.0f} s → {path}", flush=True)
    return path


def _curve(path: Path) -> None:
    rows = [r for r in read_metrics(path) if r.get("eval/success_rate") not in (None, "")]
    print(f"  {path.name}: evaluation success by online steps (wall time)")
    for r in rows:
        print(f"    {int(float(r['steps'])):>6} steps  {float(r['eval/success_rate']):.2f}  "
              f"({float(r['time_s']):.0f} s)")  # fmt: skip


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", choices=TASKS, default="trigger-press")
    p.add_argument("--timesteps", type=int, default=3000, help="online env steps per run")
    p.add_argument("--skill-steps", type=int, default=0,
                   help="train the residual skill this long first (0: kinesthetic replay)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--trials", type=int, default=50)
    p.add_argument("--perturb-trials", type=int, default=20)
    p.add_argument("--root", default="runs/bench_hifun")
    p.add_argument("--no-flat", action="store_true", help="leave out the flat baseline")
    p.add_argument("--ablations", default="",
                   help=f"comma list of {', '.join(ABLATIONS)}, or all (default: none)")  # fmt: skip
    a = p.parse_args()
    ablations = _ablations(a.ablations)
    t0 = time.time()
    root = Path(a.root)
    common = ["--task", a.task, "--seed", str(a.seed), "--set", "eval_every=500"]
    extra = []
    if a.skill_steps:
        skill = _train(root, f"{a.task}-skill-s{a.seed}", [*common, "--stage", "skill"],
                       a.skill_steps)  # fmt: skip
        extra = ["--set", f"skill_run={skill}"]
    hier = _train(root, f"{a.task}-hifun-s{a.seed}", [*common, *extra], a.timesteps)
    runs = [hier]
    if not a.no_flat:
        runs.append(_train(root, f"{a.task}-flat-s{a.seed}", [*common, "--set", "flat=true"],
                           a.timesteps))  # fmt: skip
    for name in ablations:
        runs.append(_train(root, f"{a.task}-{name}-s{a.seed}", [*common, *extra, *ABLATIONS[name]],
                           a.timesteps))  # fmt: skip
    for r in runs:
        _curve(r)
    rc = cli.main(["eval", str(hier), "--trials", str(a.trials), "--perturb-trials",
                   str(a.perturb_trials), "--rows", *map(str, runs[1:])])  # fmt: skip
    print(f"total {time.time() - t0:.0f} s")
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
