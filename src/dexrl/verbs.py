"""The verbs ``train | eval | plot | play | export``, dispatched through the task registry.

``train TASK`` hands the run (:mod:`dexrl.runs.lifecycle`) to the task's learner; ``eval``,
``plot`` and ``play`` read the task of a run folder (or shipped policy ``pretrained:NAME``) and
call its evaluation module; ``export`` calls the learner's exporter. Every verb answers
``--help``.
"""

from __future__ import annotations

import argparse
import sys

from dexrl import registry
from dexrl.pretrained import open_target
from dexrl.runs import lifecycle

VERBS = ("train", "eval", "plot", "play", "export")
TARGET = "RUN | pretrained:NAME"


def _tasks_help() -> str:
    return "\n".join(f"  {e.name:<10} {e.description} [learner {e.learner}]"
                     for e in registry.TASKS.values())  # fmt: skip


def _usage(verb: str) -> str:
    if verb == "train":
        return (f"usage: dexrl train TASK [options]   (dexrl train TASK --help for options)\n\n"
                f"tasks:\n{_tasks_help()}")  # fmt: skip
    what = "RUN [RUN ...]" if verb == "plot" else TARGET
    return (f"usage: dexrl {verb} {what} [options]   (dexrl {verb} {what.split()[0]} --help for "
            f"the task's options)\n\nRUN is a run folder (runs/TASK/NAME); pretrained:NAME a "
            f"shipped policy (python -c 'import dexrl.pretrained as p; print(p.names())').\n\n"
            f"tasks:\n{_tasks_help()}")  # fmt: skip


def _fail(verb: str, msg: str) -> int:
    print(f"dexrl {verb}: {msg}", file=sys.stderr)
    return 2


def main(verb: str, argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage(verb))
        return 0 if argv else 2
    if verb == "train":
        return train(argv[0], argv[1:])
    if verb == "plot":
        split = next((i for i, a in enumerate(argv) if a.startswith("-")), len(argv))
        targets, opts = argv[:split], argv[split:]
    else:
        targets, opts = argv[:1], argv[1:]
    try:
        opened = [open_target(t) for t in targets]
    except (lifecycle.CheckpointError, KeyError) as e:
        return _fail(verb, e.args[0] if e.args else str(e))
    tasks = {run.task for run, _ in opened}
    if len(tasks) > 1:
        return _fail(verb, f"runs of different tasks {sorted(tasks)}")
    entry = registry.get(tasks.pop())
    if verb == "export":  # the learner knows its models; it gets the opened run
        return int(opened[0][0].learner_module().export_main(*opened[0], opts) or 0)
    module = registry.load(entry.evaluation)
    fn = getattr(module, f"{verb}_main", None)
    if fn is None:
        return _fail(verb, f"task '{entry.name}' has no '{verb}'")
    return int(fn(targets if verb == "plot" else targets[0], opts) or 0)


def train(task: str, argv: list[str]) -> int:
    try:
        registry.get(task)
    except KeyError as e:
        return _fail("train", e.args[0])
    # the learner's own options depend on --learner: read it first
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--learner", default=None)
    pre.add_argument("--resume", default=None)
    pre.add_argument("--fork", default=None)
    known, _ = pre.parse_known_args(argv)
    family = known.learner
    try:
        source = known.resume or known.fork
        if source and family is None:  # a resumed or forked run keeps its learner
            family = lifecycle.Run.open(source).learner
        parser = lifecycle.train_parser(task, family)
    except (lifecycle.CheckpointError, KeyError) as e:
        return _fail(f"train {task}", e.args[0] if e.args else e)
    args = parser.parse_args(argv)
    try:
        run = lifecycle.open_or_create(task, args)
        try:
            return int(run.learner_module().train(run, args) or 0)
        finally:
            run.unlock()
    except (lifecycle.CheckpointError, ValueError, KeyError, FileExistsError) as e:
        return _fail(f"train {task}", e.args[0] if isinstance(e, KeyError) and e.args else e)
