"""The Stable-Baselines3 adapter of :class:`dexrl.envs.core.BatchEnv`: N worlds of any task as
one SB3 ``VecEnv`` in one process (the observation group ``policy``), for SB3's learners. A
Gymnasium ``Env`` wrapped by SB3's ``DummyVecEnv`` would work too; this is ~35 % faster per
step and runs ``n_envs > 1`` without subprocesses."""

from __future__ import annotations

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv


class SB3VecEnv(VecEnv):
    """A BatchEnv as an SB3 ``VecEnv``: observation group ``policy`` (float32), actions in
    [−1, 1], same-step autoreset with ``terminal_observation`` and ``TimeLimit.truncated``,
    and the ended episode's final metrics (``rotation``, ``is_success``, …) in its info. The
    batch means of the weighted reward terms and metrics (``extras["log"]``) are summed for
    the callback (:meth:`pop_log`)."""

    def __init__(self, env) -> None:
        self.env, self.render_mode, self._actions = env, None, None
        n_obs = env.get_observations()["policy"].shape[-1]
        obs_space = spaces.Box(-np.inf, np.inf, shape=(n_obs,), dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, shape=(env.num_actions,), dtype=np.float32)
        super().__init__(env.num_envs, obs_space, act_space)
        self.log_keys: list[str] = []
        self.log_sum: torch.Tensor | None = None
        self.log_count = 0

    @staticmethod
    def _np(x: torch.Tensor) -> np.ndarray:
        return x.detach().cpu().numpy().astype(np.float32)

    def reset(self) -> np.ndarray:
        if self._seeds[0] is not None:
            self.env.seed(self._seeds[0])
        self._reset_seeds()
        return self._np(self.env.reset()["policy"])

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        obs, rew, terminated, truncated, extras = self.env.step(torch.as_tensor(self._actions))
        log = extras["log"]
        if not self.log_keys:
            self.log_keys = list(log)
        vals = torch.stack([log[k] for k in self.log_keys])
        self.log_sum = vals if self.log_sum is None else self.log_sum + vals
        self.log_count += 1
        done = (terminated | truncated).cpu().numpy()
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        if done.any():
            final = self._np(extras["final_obs"]["policy"])
            fm = {k: v.cpu().numpy() for k, v in extras["final_metrics"].items()}
            limit = (truncated & ~terminated).cpu().numpy()
            for i in np.flatnonzero(done):
                infos[i] = {"terminal_observation": final[i], "TimeLimit.truncated": bool(limit[i]),
                            **{k: float(v[i]) for k, v in fm.items()}}  # fmt: skip
        return self._np(obs["policy"]), rew.cpu().numpy().astype(np.float32), done, infos

    def pop_log(self) -> dict[str, float]:
        """Means of the logged batch means since the last call."""
        if self.log_sum is None:
            return {}
        out = dict(zip(self.log_keys, (self.log_sum / self.log_count).tolist(), strict=True))
        self.log_sum, self.log_count = None, 0
        return out

    def close(self) -> None:
        self.env.close()

    # one BatchEnv holds every world: attributes and methods are the env's
    def get_attr(self, name, indices=None):
        return [getattr(self if name == "render_mode" else self.env, name)] * len(
            self._get_indices(indices))  # fmt: skip

    def set_attr(self, name, value, indices=None) -> None:
        setattr(self.env, name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self.env, method_name)(*args, **kwargs)] * len(self._get_indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._get_indices(indices))
