"""The batched reorientation env as an rsl_rl ``VecEnv``: ``BatchEnv(ReorientTask)`` behind
:class:`dexrl.envs.adapters.RslVecEnv` (kept under its old name for scripts that use it)."""

from __future__ import annotations

from dexrl import registry
from dexrl.envs.adapters import RslVecEnv
from dexrl.envs.core import END_REASONS, check_num_envs
from dexrl.tasks.reorient import ReorientConfig

__all__ = ["END_REASONS", "ReorientVecEnv", "check_num_envs", "make_reorient"]


def ReorientVecEnv(  # noqa: N802 - a factory under the class name users know
    num_envs: int = 64,
    hand: str = "shadow-like",
    cfg: ReorientConfig | None = None,
    *,
    seed: int = 0,
    nthread: int = 0,
    backend: str = "cpu",
    device: str = "cpu",
) -> RslVecEnv:
    """N reorientation worlds; actions [N, A] in [−1, 1]; observations a TensorDict."""
    env = registry.make_env(
        "reorient", num_envs, hand, cfg or ReorientConfig(), seed=seed, nthread=nthread,
        backend=backend, device=device,
    )  # fmt: skip
    return RslVecEnv(env)


def make_reorient(num_envs: int = 64, hand: str = "shadow-like", **overrides) -> RslVecEnv:
    """The env with ReorientConfig fields overridden by keyword (unknown keys refused)."""
    env_keys = ("seed", "nthread", "backend", "device")
    kw = {k: overrides.pop(k) for k in env_keys if k in overrides}
    return RslVecEnv(registry.make_env("reorient", num_envs, hand, ReorientConfig(), **kw,
                                       **overrides))  # fmt: skip
