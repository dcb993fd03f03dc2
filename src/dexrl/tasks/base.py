"""The types of the task contract (see :mod:`dexrl.envs.core` for the contract itself).

They live below the tasks, so that a task module imports nothing above its own layer.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import torch


class EndReason(enum.IntEnum):
    """Why an episode ended (``extras["end_reason"]``, int8 [N]); RUNNING while it goes on."""

    RUNNING = 0
    DROP = 1
    TIMEOUT = 2
    """A per-target or per-attempt time allowance ran out (a termination, unlike TIME_LIMIT)."""
    FINISHED = 3
    """The task's goal was met (e.g. 50 consecutive successes)."""
    TIME_LIMIT = 4
    """The episode length limit (a truncation: learners bootstrap)."""
    SUCCESS = 5
    """A success that ends the episode (pen spinning)."""
    UNSTABLE = 6
    """The physics blew up; the world was reset (a truncation)."""


END_REASONS = tuple(r.name.lower() for r in EndReason)


@dataclass
class Reset:
    """Initial state of the rows being reset: qpos columns and values, ctrl, optional qvel."""

    qpos_cols: torch.Tensor
    """[K] long: qpos addresses written."""
    qpos: torch.Tensor
    """[n, K] values for them."""
    ctrl: torch.Tensor
    """[n, nu]."""
    qvel: torch.Tensor | None = None
    """[n, nv] or None (zero)."""


@dataclass
class StepResult:
    """What :meth:`Task.evaluate` returns for one control step (all [N])."""

    terms: dict[str, torch.Tensor]
    terminated: torch.Tensor
    truncated: torch.Tensor
    reason: torch.Tensor
    metrics: dict[str, torch.Tensor] = field(default_factory=dict)
