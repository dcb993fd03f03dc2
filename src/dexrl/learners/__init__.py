"""Learner families, one module each; every module owns its training loop.

A learner module provides ``Config`` (a frozen dataclass), ``PRESETS`` (named configs, at least
``paper``), optionally ``add_train_args(parser)`` (extra ``dexrl train`` options), ``train(run,
args) -> int`` (the loop: rollouts, updates, logging, checkpoints, resume), ``load_actor(run,
env, checkpoint=None)`` (a deterministic actor for evaluation; ``run`` is a
:class:`dexrl.runs.lifecycle.Run`, also for shipped policies), ``export_main(run, out_dir,
argv)`` for ``dexrl export``, and optionally ``fork_checkpoint(ck, before, after, seed)`` (a
checkpoint carried over a fork's change of the networks, or a ValueError). See
docs/architecture.md.
"""

from __future__ import annotations

import importlib

LEARNERS = {
    "rsl-ppo": "dexrl.learners.rsl_ppo",
    "sb3-ppo": "dexrl.learners.sb3_ppo",
    "rsl-distill": "dexrl.learners.rsl_distill",
    "fcn-q": "dexrl.learners.fcn_q",
    "rlpd": "dexrl.learners.rlpd",
}
"""Family name → module."""


def get(name: str):
    if name not in LEARNERS:
        raise KeyError(f"unknown learner '{name}'; valid learners: {', '.join(LEARNERS)}")
    return importlib.import_module(LEARNERS[name])
