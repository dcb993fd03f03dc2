"""Thin adapters of :class:`dexrl.envs.core.BatchEnv`, the same for every task.

- :class:`RslVecEnv`: rsl_rl's ``VecEnv`` (TensorDict observation groups, ``done``,
  ``extras["time_outs"]``), for the rsl_rl learners.
- :class:`GymEnv`: one world as a Gymnasium ``Env`` (``gymnasium.make``); ``env.unwrapped.data``
  is a live ``MjData`` of the world, updated in place at every step and reset, as in
  Gymnasium's MuJoCo envs.
- :class:`GymVectorEnv`: N worlds as a Gymnasium ``VectorEnv`` with same-step autoreset
  (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``).

A task may define ``info(state) -> dict[str, Tensor [N, …]]`` for per-world Gymnasium
``info`` entries (object poses, targets, rotation, …); the adapters add every weighted reward
term as ``reward/<name>``, every metric under its name, and ``end_reason``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from dexrl.envs.core import END_REASONS, BatchEnv, check_num_envs


class RslVecEnv(VecEnv):
    """rsl_rl ``VecEnv`` over a :class:`BatchEnv`; actions [N, A] in [−1, 1]."""

    def __init__(self, env: BatchEnv) -> None:
        self.env = env
        self.num_envs = env.num_envs
        self.num_actions = env.num_actions
        self.max_episode_length = env.max_episode_length
        self.device = env.device
        self.cfg = env.cfg

    def __getattr__(self, name: str):  # task, sim, model, hand, generator, control_dt, ...
        if name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.env.episode_length

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.env.episode_length[:] = value

    def _td(self, obs: dict[str, torch.Tensor]) -> TensorDict:
        return TensorDict(obs, batch_size=[self.num_envs], device=self.device)

    def get_observations(self) -> TensorDict:
        return self._td(self.env.get_observations())

    def reset(self) -> tuple[TensorDict, dict]:
        return self._td(self.env.reset()), {}

    def step(self, actions: torch.Tensor):
        """actions [N, A] → (obs TensorDict, reward [N], done [N], extras)."""
        obs, reward, terminated, truncated, extras = self.env.step(actions)
        extras = dict(extras, terminated=terminated, truncated=truncated)
        if "final_obs" in extras:
            extras["final_obs"] = self._td(extras["final_obs"])
        return self._td(obs), reward, terminated | truncated, extras


def observation_space(env: BatchEnv) -> spaces.Dict:
    obs = env.get_observations()
    return spaces.Dict(
        {
            k: spaces.Box(-np.inf, np.inf, shape=(v.shape[-1],), dtype=np.float32)
            for k, v in obs.items()
        }
    )


def _np_obs(obs: dict[str, torch.Tensor], rows=slice(None)) -> dict[str, np.ndarray]:
    return {k: v[rows].detach().cpu().numpy().astype(np.float32) for k, v in obs.items()}


def _info(env: BatchEnv, extras: dict | None, rows) -> dict[str, Any]:
    info: dict[str, Any] = {}
    task_info = getattr(env.task, "info", None)
    if task_info is not None:
        info.update({k: v[rows] for k, v in task_info(env.state()).items()})
    if extras is not None:
        for k, v in extras["reward_terms"].items():
            info[f"reward/{k}"] = v[rows]
        metrics = dict(extras["metrics"])
        if "final_mask" in extras:  # the values the ended episode ended with
            done = extras["final_mask"]
            for k, v in extras["final_metrics"].items():
                metrics[k] = torch.where(done, v, metrics[k])
        for k, v in metrics.items():
            info[k] = v[rows]
        codes = np.atleast_1d(extras["end_reason"][rows].cpu().numpy())
        info["end_reason"] = np.array([END_REASONS[int(r)] for r in codes])
    out: dict[str, Any] = {}
    for k, v in info.items():  # never share memory with the env
        out[k] = v.detach().cpu().numpy().copy() if isinstance(v, torch.Tensor) else np.array(v)
    if isinstance(rows, int):  # one world: plain scalars and [3]/[4] vectors
        out = {k: (v[0] if k == "end_reason" else v) for k, v in out.items()}
        out = {
            k: (v.item() if isinstance(v, np.ndarray) and v.ndim == 0 else v)
            for k, v in out.items()
        }
    return out


class GymEnv(gym.Env):
    """One world of a task as a Gymnasium env. ``make`` builds the BatchEnv for one world."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, make, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self._env: BatchEnv = make(1)
        self.observation_space = observation_space(self._env)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self._env.num_actions,), dtype=np.float32)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / self._env.control_dt)}
        self.model = self._env.model
        self.data = mujoco.MjData(self.model)
        self._sync_data()

    @property
    def batch_env(self) -> BatchEnv:
        return self._env

    def _sync_data(self) -> None:
        """Copy world 0's state into ``self.data`` (the same object), then forward."""
        s, d = self._env.sim, self.data
        d.qpos[:] = s.qpos[0].detach().cpu().numpy()
        d.qvel[:] = s.qvel[0].detach().cpu().numpy()
        d.ctrl[:] = s.ctrl[0].detach().cpu().numpy()
        if self.model.nmocap:
            d.mocap_pos[:] = s.mocap_pos[0].detach().cpu().numpy()
            d.mocap_quat[:] = s.mocap_quat[0].detach().cpu().numpy()
        mujoco.mj_forward(self.model, d)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self._env.seed(seed)
        obs = self._env.reset()
        self._sync_data()
        return _np_obs(obs, 0), _info(self._env, None, 0)

    def step(self, action):
        a = np.asarray(action, dtype=np.float32).reshape(-1)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        obs, rew, terminated, truncated, extras = self._env.step(torch.from_numpy(a)[None])
        info = _info(self._env, extras, 0)
        if bool(terminated[0] | truncated[0]):
            obs = extras["final_obs"]
        self._sync_data()
        return _np_obs(obs, 0), float(rew[0]), bool(terminated[0]), bool(truncated[0]), info

    def render(self):
        if self.render_mode == "rgb_array":
            return self._env.render(0)
        return None

    def close(self):
        self._env.close()


class GymVectorEnv(VectorEnv):
    """N worlds of a task as a Gymnasium ``VectorEnv`` with same-step autoreset.

    When a world ends, the returned observation is the first of its next episode and
    ``info["final_obs"]`` (masked by ``info["_final_obs"]``) holds the one it ended with.
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, make, num_envs: int = 16) -> None:
        self.num_envs = check_num_envs(num_envs)
        self._env: BatchEnv = make(self.num_envs)
        self.single_observation_space = observation_space(self._env)
        self.single_action_space = spaces.Box(
            -1.0, 1.0, shape=(self._env.num_actions,), dtype=np.float32
        )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.render_mode = None

    @property
    def batch_env(self) -> BatchEnv:
        return self._env

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._env.seed(seed if isinstance(seed, int) else int(seed[0]))
        obs = self._env.reset()
        return _np_obs(obs), _info(self._env, None, slice(None))

    def step(self, actions):
        a = torch.as_tensor(np.asarray(actions, dtype=np.float32))
        obs, rew, terminated, truncated, extras = self._env.step(a)
        info = _info(self._env, extras, slice(None))
        if "final_obs" in extras:
            info["final_obs"] = _np_obs(extras["final_obs"])
            info["_final_obs"] = extras["final_mask"].cpu().numpy().copy()
        return (
            _np_obs(obs),
            rew.cpu().numpy().astype(np.float64),
            terminated.cpu().numpy().copy(),
            truncated.cpu().numpy().copy(),
            info,
        )

    def close_extras(self, **kwargs):
        self._env.close()
