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
}


def register_envs() -> None:
    for env_id, kw in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, **kw)
    try:
        from dexrl.envs.pen_spin import register_pen_spin
    except ImportError:  # pen spinning is optional while it is being built
        return
    register_pen_spin()
