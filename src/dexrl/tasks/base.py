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


def end_reasons(truncated: torch.Tensor, **ends: torch.Tensor) -> torch.Tensor:
    """The int8 [N] ``EndReason`` of a step: TIME_LIMIT where ``truncated``, then each named
    end (``drop=``, ``timeout=``, ``finished=``, ``success=``: bool [N]) over it, the later
    keywords winning where several hold."""
    reason = torch.zeros(truncated.shape, dtype=torch.int8, device=truncated.device)
    reason[truncated] = EndReason.TIME_LIMIT
    for name, rows in ends.items():
        reason[rows] = EndReason[name.upper()]
    return reason


# ---------------------------------------------------------------------------- config checks
def check_finite(cfg) -> None:
    """Refuse a task config with a non-finite float field, naming it."""
    import math
    from dataclasses import fields

    for f in fields(cfg):
        v = getattr(cfg, f.name)
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"{type(cfg).__name__}.{f.name} must be finite, got {v}")


def check_weights(
    weights: dict[str, float], terms: tuple[str, ...], optional: tuple[str, ...] = ()
) -> dict[str, float]:
    """The weights of every term of ``terms``, in that order; refuses weights that do not name
    exactly ``terms`` (those of ``optional`` may be left out and are then 0, so that configs
    stored before the term existed still load), or that are not finite magnitudes (terms
    carry their sign; 0 disables a term)."""
    import math

    if not set(terms) - set(optional) <= set(weights) <= set(terms):
        raise ValueError(f"weights must name exactly the terms {list(terms)}, got {list(weights)}")
    bad = {k: v for k, v in weights.items() if not math.isfinite(v) or v < 0}
    if bad:
        raise ValueError(
            f"weights are magnitudes (terms carry their sign) and must be finite and >= 0 "
            f"(0 disables a term), got {bad}"
        )
    return {k: float(weights.get(k, 0.0)) for k in terms}
