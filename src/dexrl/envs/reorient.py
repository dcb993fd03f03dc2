"""The batched reorientation env: a Sim plus the ReorientTask, as an rsl_rl ``VecEnv``.

Contract (STYLE.md §8): ``terminated`` (drop, per-target timeout, finished) and ``truncated``
(time limit) are kept apart; rows that ended are reset in the same step, and the observation
they ended with is kept in ``extras["final_obs"]`` (with ``extras["final_mask"]``).
"""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from dexrl import sim as sim_mod
from dexrl.models import hands, scenes
from dexrl.tasks.reorient import ReorientConfig, ReorientTask

END_REASONS = ("running", "drop", "timeout", "finished", "time_limit")


def check_num_envs(num_envs: int) -> int:
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    return int(num_envs)


class ReorientVecEnv(VecEnv):
    """N reorientation worlds; actions [N, A] in [−1, 1]; observations a TensorDict."""

    def __init__(
        self,
        num_envs: int = 64,
        hand: str = "shadow-like",
        cfg: ReorientConfig | None = None,
        *,
        seed: int = 0,
        nthread: int = 0,
        backend: str = "cpu",
        device: str = "cpu",
    ) -> None:
        self.num_envs = check_num_envs(num_envs)
        self.hand = hands.get(hand)  # unknown names raise, listing the valid ones
        self.cfg = cfg or ReorientConfig()
        if device != "cpu":
            raise ValueError(f"device '{device}' is not available with backend 'cpu'; use 'cpu'")
        self.device = torch.device(device)
        self.spec = scenes.reorient_scene(self.hand, self.cfg.scene)
        self.model = scenes.compile_scene(self.spec)
        self.sim = sim_mod.make(
            self.model, self.num_envs, backend=backend, nthread=nthread, device=device
        )
        self.task = ReorientTask(self.hand, self.model, self.num_envs, self.cfg, device)
        self.num_actions = self.task.num_actions
        self.max_episode_length = self.cfg.max_episode_steps
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long)
        self.substeps = self.cfg.scene.substeps
        self.control_dt = self.model.opt.timestep * self.substeps
        self.generator = torch.Generator().manual_seed(int(seed))
        self.unstable_resets = 0
        self._reset_rows(torch.arange(self.num_envs))
        self._obs = self._observe()

    # ------------------------------------------------------------------------------ helpers
    def seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    def _reset_rows(self, ids: torch.Tensor) -> None:
        if ids.numel() == 0:
            return
        init = self.task.sample_reset(ids, self.generator)
        s = self.sim
        s.reset(ids)
        f = s.qpos.dtype  # float64 (cpu) or float32 (warp): index-put does not cast
        s.qpos[ids[:, None], self.task.joint_qadr[None, :]] = init["joint_pos"].to(f)
        o = self.task.obj_qadr
        s.qpos[ids, o : o + 7] = init["obj_qpos"].to(f)
        s.ctrl[ids] = init["ctrl"].to(f)
        self._write_target(ids)
        s.forward(ids)
        self.episode_length_buf[ids] = 0

    def _write_target(self, ids: torch.Tensor) -> None:
        m = self.task.target_mocap
        f = self.sim.mocap_pos.dtype
        self.sim.mocap_pos[ids, m] = self.task.target_pos.to(f)
        self.sim.mocap_quat[ids, m] = self.task.target_quat[ids].to(f)

    def _state(self):
        s = self.sim
        return self.task.read(s.qpos, s.qvel, s.site_xpos, s.sensordata)

    def _observe(self) -> TensorDict:
        groups = self.task.observe(self._state())
        return TensorDict(groups, batch_size=[self.num_envs])

    def check_action(self, actions: torch.Tensor) -> torch.Tensor:
        a = torch.as_tensor(actions)
        if a.shape != (self.num_envs, self.num_actions):
            raise ValueError(
                f"actions must have shape ({self.num_envs}, {self.num_actions}), "
                f"got {tuple(a.shape)}"
            )
        a = a.to(torch.float32)
        if not torch.isfinite(a).all():
            bad = (~torch.isfinite(a)).any(-1).nonzero().flatten().tolist()
            raise ValueError(f"actions contain NaN or inf (rows {bad[:10]})")
        return a

    # ------------------------------------------------------------------------------ VecEnv
    def get_observations(self) -> TensorDict:
        return self._obs

    def reset(self) -> tuple[TensorDict, dict]:
        self._reset_rows(torch.arange(self.num_envs))
        self._obs = self._observe()
        return self._obs, {}

    def step(self, actions: torch.Tensor):
        """actions [N, A] → (obs TensorDict, reward [N], done [N], extras)."""
        a = self.check_action(actions)
        ctrl = self.task.action_to_ctrl(a)
        self.sim.ctrl[:] = ctrl
        unstable = self.sim.step(self.substeps)
        st = self._state()
        terms, terminated, truncated, reason, metrics = self.task.evaluate(st, self.generator)
        reward = torch.stack(list(terms.values())).sum(0)
        if unstable.any():  # never let a blown-up world poison the batch
            self.unstable_resets += int(unstable.sum())
            reward = torch.where(unstable, 0.0, reward)
            truncated = truncated | unstable
            terminated = terminated & ~unstable
        reward = torch.nan_to_num(reward)
        self.episode_length_buf += 1
        done = terminated | truncated
        # new targets drawn on success must reach the marker too
        self._write_target(torch.arange(self.num_envs))
        ids = done.nonzero().flatten()
        extras: dict = {
            "time_outs": truncated,
            "terminated": terminated,
            "truncated": truncated,
            "end_reason": reason,
            "reward_terms": terms,
            "metrics": metrics,
            "unstable": unstable,
        }
        log = {f"/reward/{k}": v.mean() for k, v in terms.items()}
        log["/metrics/angle_to_target"] = metrics["angle_to_target"].mean()
        if ids.numel():
            extras["final_obs"] = self._observe()
            extras["final_mask"] = done
            extras["final_consecutive_successes"] = metrics["consecutive_successes"].clone()
            extras["final_episode_steps"] = self.task.episode_steps.clone()
            log["/metrics/consecutive_successes"] = metrics["consecutive_successes"][ids]
            log["/metrics/episode_steps"] = self.task.episode_steps[ids].float()
            for code, name in enumerate(END_REASONS[1:], start=1):
                log[f"/metrics/ended_by_{name}"] = (reason[ids] == code).float()
            self._reset_rows(ids)
        extras["log"] = log
        self._obs = self._observe()
        return self._obs, reward, done, extras

    # ------------------------------------------------------------------------------ misc
    def render(self, world: int = 0, *, width: int = 640, height: int = 480, camera="side"):
        """An RGB frame [H, W, 3] of world ``world`` (offscreen; set MUJOCO_GL=egl headless)."""
        data = self.sim.get_data(world)
        if not hasattr(self, "_renderer"):
            self._renderer = mujoco.Renderer(self.model, height=height, width=width)
        self._renderer.update_scene(data, camera=camera)
        return self._renderer.render()

    def close(self) -> None:
        r = getattr(self, "_renderer", None)
        if r is not None:
            r.close()


def make_reorient(num_envs: int = 64, hand: str = "shadow-like", **overrides) -> ReorientVecEnv:
    """Build the env with ReorientConfig fields overridden by keyword (unknown keys refused)."""
    env_keys = {"seed", "nthread", "backend", "device"}
    env_kw = {k: overrides.pop(k) for k in list(overrides) if k in env_keys}
    valid = {f for f in ReorientConfig.__dataclass_fields__}
    unknown = sorted(set(overrides) - valid)
    if unknown:
        raise TypeError(f"unknown option(s) {unknown}; valid: {sorted(valid | env_keys)}")
    cfg = replace(ReorientConfig(), **overrides)
    return ReorientVecEnv(num_envs, hand, cfg, **env_kw)
