"""The ``dexrl`` command line.

``dexrl train TASK ...`` hands the rest of the command line to the task's runner module;
``dexrl eval|plot|play|export RUN ...`` read the task from the run folder's ``run.json`` and do
the same. A runner module ``dexrl.runs.<module>`` provides ``train_main(argv)``,
``eval_main(run_dir, argv)``, ``plot_main(run_dirs, argv)``, ``play_main(run_dir, argv)`` and
``export_main(run_dir, argv)`` (each returns an exit code).
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

# task name → runner module under dexrl.runs
RUNNERS = {"reorient": "reorient", "pen-spin": "pen_spin"}


def _runner(task: str):
    if task not in RUNNERS:
        raise SystemExit(f"dexrl: unknown task '{task}'; valid tasks: {', '.join(RUNNERS)}")
    return importlib.import_module(f"dexrl.runs.{RUNNERS[task]}")


def run_task(run_dir: str | Path) -> str:
    """The task recorded in a run folder (``run.json``); clear errors for a bad folder."""
    p = Path(run_dir)
    meta = p / "run.json"
    if not p.is_dir():
        raise SystemExit(f"dexrl: run folder '{p}' does not exist")
    if not meta.is_file():
        raise SystemExit(f"dexrl: '{p}' is not a dexrl run folder (no run.json)")
    try:
        return json.loads(meta.read_text())["task"]
    except (json.JSONDecodeError, KeyError) as e:
        raise SystemExit(f"dexrl: '{meta}' is unreadable ({e})") from e


def _models(argv: list[str]) -> int:
    from dexrl.models import cli_models

    return cli_models.main(argv)


def _bench(argv: list[str]) -> int:
    from dexrl import bench_cli

    return bench_cli.main(argv)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="dexrl",
        description="Train, evaluate and compare dexterous-hand policies in MuJoCo.",
    )
    parser.add_argument(
        "command", choices=["train", "eval", "plot", "play", "export", "models", "bench"]
    )
    parser.add_argument("rest", nargs=argparse.REMAINDER)
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    ns = parser.parse_args(argv[:1])
    rest = argv[1:]
    if ns.command == "models":
        return _models(rest)
    if ns.command == "bench":
        return _bench(rest)
    if ns.command == "train":
        if not rest or rest[0].startswith("-"):
            raise SystemExit(f"dexrl train: name a task first; valid tasks: {', '.join(RUNNERS)}")
        return int(_runner(rest[0]).train_main(rest[1:]) or 0)
    if not rest or rest[0].startswith("-"):
        raise SystemExit(f"dexrl {ns.command}: name a run folder first")
    if ns.command == "plot":
        runs = [r for r in rest if not r.startswith("-")]
        # plot takes several runs, and they must share a task
        opts_at = next((i for i, r in enumerate(rest) if r.startswith("-")), len(rest))
        runs, opts = rest[:opts_at], rest[opts_at:]
        tasks = {run_task(r) for r in runs}
        if len(tasks) > 1:
            raise SystemExit(f"dexrl plot: runs of different tasks {sorted(tasks)}")
        return int(_runner(tasks.pop()).plot_main(runs, opts) or 0)
    task = run_task(rest[0])
    fn = getattr(_runner(task), f"{ns.command}_main")
    return int(fn(rest[0], rest[1:]) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
