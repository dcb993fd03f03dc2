"""Pen spinning as a Gymnasium env, kept for scripts that import ``PenSpinEnv``: the task is
:class:`dexrl.tasks.pen_spin.PenSpinTask` (docs/tasks/pen-spin.md) behind the generic adapters,
``gymnasium.make("dexrl/PenSpin-v0", hand=..., actuators=..., touch=..., sparse=...)``."""

from __future__ import annotations

ENV_ID = "dexrl/PenSpin-v0"


def PenSpinEnv(hand: str | None = None, render_mode: str | None = None, **overrides):  # noqa: N802
    """``gymnasium.make(ENV_ID, ...)``: one world; ``overrides`` are PenSpinConfig fields."""
    import gymnasium as gym

    import dexrl  # noqa: F401 - registers the Gymnasium ids

    return gym.make(ENV_ID, hand=hand, render_mode=render_mode, **overrides)
