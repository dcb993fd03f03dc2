"""The task contract and the one generic batched env over any task and any ``Sim``.

A **task** (``dexrl.tasks.*``) is a small class of batched torch maths over N worlds; it never
steps the simulator. It provides:

- ``scene(hand, cfg) -> MjSpec`` (a static method; ``BatchEnv(scene_fn=...)`` can replace it),
- ``__init__(hand, sim, num_envs, cfg, device)``: names become index tensors through
  :meth:`dexrl.sim.base.Sim.name2id` (a missing name is an error, never a silent −1),
- ``sample_reset(ids, generator) -> Reset``: the initial state of rows ``ids``,
- ``action_to_ctrl(action [N, A]) -> ctrl [N, nu]``,
- ``read(sim) -> state`` (a typed dataclass of [N, …] tensors),
- ``evaluate(state, generator) -> StepResult``: unweighted reward terms (a dict of named [N]
  tensors), terminated / truncated, an :class:`EndReason` per world and metrics,
- ``observe(state) -> dict[str, Tensor]``: observation groups (``policy``, ``critic``, …),
- ``weights: dict[str, float]``: the weight of each reward term, keyed by the same names
  (MuJoCo Playground's style), and optionally ``mocap() -> {id: (pos, quat)}`` for markers.

:class:`BatchEnv` steps a task on a ``Sim``: action → ctrl → physics → state → reward terms →
same-step autoreset of the rows that ended (their last observation kept in
``extras["final_obs"]``) → observation. Every weighted term is logged as ``reward/<name>`` and
every metric as ``metrics/<name>`` (means over the batch, kept as tensors: no host
synchronisation per step). The rsl_rl ``VecEnv`` and the Gymnasium ``Env`` / ``VectorEnv``
(:mod:`dexrl.envs.adapters`) are thin adapters over it.
"""

from __future__ import annotations

import copy
from typing import Any

import mujoco
import numpy as np
import torch

from dexrl import sim as sim_mod
from dexrl.models import scenes
from dexrl.tasks.base import END_REASONS, EndReason, Reset, StepResult

__all__ = ["END_REASONS", "BatchEnv", "EndReason", "Reset", "StepResult", "check_num_envs"]


def check_num_envs(num_envs: Any) -> int:
    if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    return int(num_envs)


def check_device(backend: str, device: str) -> torch.device:
    """The torch device for ``backend``; refused with the reason when it cannot work."""
    dev = torch.device(device)
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"device must be 'cpu' or 'cuda[:i]', got {device!r}")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} asked for, but torch sees no CUDA device")
    if dev.type == "cuda" and backend == "cpu":
        raise ValueError(
            f"backend 'cpu' simulates on CPU threads; device {device!r} needs backend 'warp'"
        )
    return dev


class BatchEnv:
    """N worlds of one task on one ``Sim``; see the module doc string.

    ``step(actions [N, A])`` → ``(obs, reward [N], terminated [N], truncated [N], extras)``
    with ``obs`` a dict of observation groups and ``extras`` holding ``final_obs`` /
    ``final_mask`` (when a row ended), ``end_reason``, ``reward_terms`` (weighted),
    ``metrics``, ``final_metrics`` (the metrics of ended rows before their reset), ``unstable``
    and ``log`` (``reward/<name>`` and ``metrics/<name>`` batch means, 0-d tensors).
    """

    def __init__(
        self,
        task_cls,
        hand,
        cfg,
        num_envs: int,
        *,
        scene_fn=None,
        seed: int = 0,
        nthread: int = 0,
        backend: str = "cpu",
        device: str = "cpu",
    ) -> None:
        self.num_envs = check_num_envs(num_envs)
        self.device = check_device(backend, device)
        self.hand = hand
        self.cfg = cfg
        build = scene_fn or task_cls.scene
        self.spec = build(hand, cfg)
        self.model = scenes.compile_scene(self.spec)
        self.sim = sim_mod.make(
            self.model, self.num_envs, backend=backend, nthread=nthread, device=str(self.device)
        )
        self.backend = backend
        self.generator = torch.Generator(device=self.device).manual_seed(int(seed))
        self.task = task_cls(hand, self.sim, self.num_envs, cfg, self.device)
        self.num_actions = int(self.task.num_actions)
        self.substeps = int(self.task.substeps)
        self.control_dt = float(self.model.opt.timestep * self.substeps)
        self.max_episode_length = int(self.task.max_episode_steps)
        self.episode_length = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)
        self.unstable_resets = 0
        self._all = torch.arange(self.num_envs, device=self.device)
        self.reset_rows(self._all)
        self._obs = self.observe()

    # ------------------------------------------------------------------------------ state
    def seed(self, seed: int) -> None:
        self.generator.manual_seed(int(seed))

    def state(self):
        """The task's typed state of every world (read from the sim now)."""
        return self.task.read(self.sim)

    def observe(self) -> dict[str, torch.Tensor]:
        return self.task.observe(self.state())

    def reset_rows(self, ids: torch.Tensor) -> None:
        """Reset rows ``ids``: model defaults, then the task's initial state, then forward."""
        if ids.numel() == 0:
            return
        init = self.task.sample_reset(ids, self.generator)
        s = self.sim
        s.reset(ids)
        f = s.qpos.dtype  # float64 (cpu) or float32 (warp): index-put does not cast
        s.qpos[ids[:, None], init.qpos_cols[None, :]] = init.qpos.to(f)
        if init.qvel is not None:
            s.qvel[ids] = init.qvel.to(f)
        s.ctrl[ids] = init.ctrl.to(f)
        self._write_mocap(ids)
        s.forward(ids)
        self.episode_length[ids] = 0

    def _write_mocap(self, ids: torch.Tensor) -> None:
        mocap = getattr(self.task, "mocap", None)
        if mocap is None:
            return
        f = self.sim.mocap_pos.dtype
        for mid, (pos, quat) in mocap().items():
            self.sim.mocap_pos[ids, mid] = pos[ids].to(f)
            self.sim.mocap_quat[ids, mid] = quat[ids].to(f)

    def check_action(self, actions) -> torch.Tensor:
        a = torch.as_tensor(actions, device=self.device)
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

    # ------------------------------------------------------------------------------ loop
    def reset(self) -> dict[str, torch.Tensor]:
        self.reset_rows(self._all)
        self._obs = self.observe()
        return self._obs

    def get_observations(self) -> dict[str, torch.Tensor]:
        return self._obs

    def step(self, actions):
        a = self.check_action(actions)
        self.sim.ctrl[:] = self.task.action_to_ctrl(a).to(self.sim.ctrl.dtype)
        xfrc = getattr(self.task, "xfrc", None)
        if xfrc is not None:  # external wrenches (perturbation forces), [N, 6] per body
            for bid, wrench in xfrc().items():
                self.sim.xfrc_applied[:, bid] = wrench.to(self.sim.xfrc_applied.dtype)
        unstable = self.sim.step(self.substeps).to(self.device)
        state = self.state()  # read once: evaluate, then the observation, come from it
        result = self.task.evaluate(state, self.generator)
        w = self.task.weights
        terms = {k: w[k] * v for k, v in result.terms.items()}
        reward = torch.stack(list(terms.values())).sum(0)
        terminated, truncated, reason = result.terminated, result.truncated, result.reason
        if bool(unstable.any()):  # never let a blown-up world poison the batch
            self.unstable_resets += int(unstable.sum())
            reward = torch.where(unstable, 0.0, reward)
            truncated = truncated | unstable
            terminated = terminated & ~unstable
            reason = torch.where(unstable, int(EndReason.UNSTABLE), reason).to(torch.int8)
        reward = torch.nan_to_num(reward)
        self.episode_length += 1
        done = terminated | truncated
        self._write_mocap(self._all)  # e.g. new targets drawn on success
        log = {f"reward/{k}": v.mean() for k, v in terms.items()}
        log.update({f"metrics/{k}": v.float().mean() for k, v in result.metrics.items()})
        extras: dict[str, Any] = {
            "time_outs": truncated,
            "end_reason": reason,
            "reward_terms": terms,
            "metrics": result.metrics,
            "unstable": unstable,
            "log": log,
        }
        ids = done.nonzero().flatten()
        if ids.numel():
            extras["final_obs"] = self.task.observe(state)
            extras["final_mask"] = done
            extras["final_metrics"] = {k: v.clone() for k, v in result.metrics.items()}
            extras["final_episode_length"] = self.episode_length.clone()
            self.reset_rows(ids)
            self._obs = self.observe()  # the reset rows changed: read the sim again
        else:
            self._obs = self.task.observe(state)
        return self._obs, reward, terminated, truncated, extras

    # ------------------------------------------------------------------------------ misc
    def render(self, world: int = 0, *, width: int = 640, height: int = 480, camera="side"):
        """An RGB frame [H, W, 3] of world ``world`` (offscreen; set MUJOCO_GL=egl headless)."""
        data = self.sim.get_data(world)
        if getattr(self, "_renderer", None) is None:
            self._render_model = copy.copy(self.model)  # per-world model fields go in here
            self._renderer = mujoco.Renderer(self._render_model, height=height, width=width)
        self.sim.get_model(world, out=self._render_model)  # a no-op with no per-world fields
        self._renderer.update_scene(data, camera=camera)
        return self._renderer.render()

    def close(self) -> None:
        r = getattr(self, "_renderer", None)
        if r is not None:
            r.close()
            self._renderer = None
        task_close = getattr(self.task, "close", None)  # e.g. a task's own renderer
        if task_close is not None:
            task_close()
