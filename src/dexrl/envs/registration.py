"""Gymnasium registration of the dexrl envs (``import dexrl`` runs it; so does Gymnasium's
plugin entry point ``gymnasium.envs``)."""

from __future__ import annotations

import gymnasium as gym

ENV_IDS = {
    "dexrl/Reorient-v0": dict(
        entry_point="dexrl.envs.gym_reorient:ReorientEnv",
        vector_entry_point="dexrl.envs.gym_reorient:ReorientVectorEnv",
        max_episode_steps=None,
    ),
    # entry points are strings: nothing is imported until an env is made
    "dexrl/PenSpin-v0": dict(entry_point="dexrl.envs.pen_spin:PenSpinEnv"),
}


def register_envs() -> None:
    for env_id, kw in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, **kw)
