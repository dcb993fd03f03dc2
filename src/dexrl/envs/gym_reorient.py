"""Gymnasium adapters of the reorientation env: a single ``Env`` and a batched ``VectorEnv``.

Both wrap :class:`ReorientVecEnv` (the single env is one world of it), so every Gymnasium
client — Stable-Baselines3 included — sees exactly the task the batched trainers see.
Observations are a ``Dict`` of the groups ``policy`` and ``critic``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dexrl.envs.reorient import END_REASONS, check_num_envs, make_reorient


def _obs_space(env) -> spaces.Dict:
    obs = env.get_observations()
    return spaces.Dict(
        {
            k: spaces.Box(-np.inf, np.inf, shape=(obs[k].shape[-1],), dtype=np.float32)
            for k in ("policy", "critic")
        }
    )


def _np_obs(obs, rows=slice(None)) -> dict[str, np.ndarray]:
    return {k: obs[k][rows].numpy().astype(np.float32) for k in ("policy", "critic")}


def _info(env, extras: dict | None, rows) -> dict[str, Any]:
    t = env.task
    st = env._state()
    info: dict[str, Any] = {
        "object_pos": st.obj_pos[rows].numpy(),
        "object_quat": st.obj_quat[rows].numpy(),
        "target_pos": t.target_pos.expand(env.num_envs, 3)[rows].numpy(),
        "target_quat": t.target_quat[rows].numpy(),
        "consecutive_successes": t.consecutive_successes[rows].numpy(),
    }
    if extras is not None:
        for k, v in extras["reward_terms"].items():
            info[f"reward/{k}"] = v[rows].numpy()
        info["angle_to_target"] = extras["metrics"]["angle_to_target"][rows].numpy()
        if "final_consecutive_successes" in extras:
            done = extras["final_mask"][rows].numpy()
            fin = extras["final_consecutive_successes"][rows].numpy()
            info["consecutive_successes"] = np.where(done, fin, info["consecutive_successes"])
            # the target of the episode that ended, not of the one just started
        codes = np.atleast_1d(extras["end_reason"][rows].numpy())
        info["end_reason"] = np.array([END_REASONS[int(r)] for r in codes])
    info = {k: np.array(v, copy=True) for k, v in info.items()}  # never share memory
    if isinstance(rows, int):  # one world: plain scalars and [3]/[4] vectors
        info = {k: (v[0] if k == "end_reason" else v) for k, v in info.items()}
        info = {
            k: (v.item() if isinstance(v, np.ndarray) and v.ndim == 0 else v)
            for k, v in info.items()
        }
    return info


class ReorientEnv(gym.Env):
    """One reorientation world as a Gymnasium env (``dexrl/Reorient-v0``)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, hand: str = "shadow-like", render_mode: str | None = None, **kwargs):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._env = make_reorient(1, hand, **kwargs)
        self.observation_space = _obs_space(self._env)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self._env.num_actions,), dtype=np.float32)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self._env.control_dt)}

    @property
    def model(self):
        return self._env.model

    @property
    def data(self):
        """World 0 as an MjData (a fresh copy with derived fields computed)."""
        return self._env.sim.get_data(0)

    @property
    def vec_env(self):
        return self._env

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.seed(seed)
        obs, _ = self._env.reset()
        info = _info(self._env, None, 0)
        return _np_obs(obs, 0), info

    def step(self, action):
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        obs, rew, done, ex = self._env.step(torch.from_numpy(a)[None])
        info = _info(self._env, ex, 0)
        if done[0]:
            obs = ex["final_obs"]
        terminated = bool(ex["terminated"][0])
        truncated = bool(ex["truncated"][0])
        return _np_obs(obs, 0), float(rew[0]), terminated, truncated, info

    def render(self):
        if self.render_mode == "rgb_array":
            return self._env.render(0)
        return None

    def close(self):
        self._env.close()


class ReorientVectorEnv(VectorEnv):
    """N worlds as a Gymnasium ``VectorEnv`` with same-step autoreset.

    When a world ends, the returned observation is the first of its next episode and
    ``info["final_obs"]`` (masked by ``info["_final_obs"]``) holds the one it ended with.
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 16, hand: str = "shadow-like", **kwargs):
        self.num_envs = check_num_envs(num_envs)
        self._env = make_reorient(self.num_envs, hand, **kwargs)
        self.single_observation_space = _obs_space(self._env)
        self.single_action_space = spaces.Box(
            -1.0, 1.0, shape=(self._env.num_actions,), dtype=np.float32
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._env.seed(seed if isinstance(seed, int) else int(seed[0]))
        obs, _ = self._env.reset()
        return _np_obs(obs), _info(self._env, None, slice(None))

    def step(self, actions):
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32))
        obs, rew, done, ex = self._env.step(a)
        info = _info(self._env, ex, slice(None))
        if done.any():
            info["final_obs"] = _np_obs(ex["final_obs"])
            info["_final_obs"] = done.numpy().copy()
        return (
            _np_obs(obs),
            rew.numpy().astype(np.float64),
            ex["terminated"].numpy().copy(),
            ex["truncated"].numpy().copy(),
            info,
        )

    def close_extras(self, **kwargs):
        self._env.close()
