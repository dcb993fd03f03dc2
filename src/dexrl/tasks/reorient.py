"""In-hand cube reorientation with target-position guidance (docs/tasks/reorient.md).

Batched torch over every world on the task's device; the task never steps the simulator (the
task contract of :mod:`dexrl.envs.core`). The env reads the simulator into a
:class:`ReorientState` (index tensors built once here), then calls
:meth:`ReorientTask.evaluate` (reward terms, terminations, metrics) and
:meth:`ReorientTask.observe` (observation groups).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from dexrl.models.hands import HandSpec
from dexrl.models.scenes import OBJECT_JOINT, TARGET_BODY, reorient_scene
from dexrl.tasks.base import Reset, StepResult, end_reasons
from dexrl.tasks.curriculum import TargetCurriculum
from dexrl.tasks.reorient_config import (  # noqa: F401 - the task's public names
    LEARNER_PRESETS,
    PRESETS,
    REWARD_TERMS,
    ReorientConfig,
    grasp_fraction,
    target_position,
)
from dexrl.tasks.rotations import quat_angle, quat_conj, quat_mul, random_quat, toward_quat


@dataclass
class ReorientState:
    """What the task reads from the simulator, [N, …] float32."""

    joint_pos: torch.Tensor  # [N, J]
    joint_vel: torch.Tensor  # [N, J]
    obj_pos: torch.Tensor  # [N, 3]
    obj_quat: torch.Tensor  # [N, 4]
    obj_linvel: torch.Tensor  # [N, 3]
    obj_angvel: torch.Tensor  # [N, 3]
    tip_pos: torch.Tensor  # [N, F, 3]
    touch: torch.Tensor  # [N, F]


class ResetCache:
    """A ring buffer of mid-episode states [size, W] (joint and cube positions and velocities,
    joint targets) recorded from the training worlds, to reset worlds from.

    Written here because it is a few tensor writes on the task's own layout; no library keeps
    per-world MuJoCo states for resets (Isaac Lab's Shadow cube task resets from scratch)."""

    def __init__(self, size: int, width: int, device: torch.device) -> None:
        self.rows = torch.zeros((size, width), device=device)
        self.count = 0
        self.next = 0

    @property
    def size(self) -> int:
        return self.rows.shape[0]

    def add(self, rows: torch.Tensor) -> None:
        k = rows.shape[0]
        idx = (self.next + torch.arange(k, device=rows.device)) % self.size
        self.rows[idx] = rows
        self.next = (self.next + k) % self.size
        self.count = min(self.size, self.count + k)

    def draw(self, n: int, generator: torch.Generator) -> torch.Tensor:
        idx = torch.randint(0, self.count, (n,), generator=generator, device=self.rows.device)
        return self.rows[idx]


class ReorientTask(TargetCurriculum):
    """Targets, counters and the maths of the reorientation task for N worlds."""

    name = "reorient"

    @staticmethod
    def scene(hand: HandSpec, cfg: ReorientConfig) -> mujoco.MjSpec:
        return reorient_scene(hand, cfg.scene)

    def __init__(self, hand: HandSpec, sim, num_envs: int, cfg: ReorientConfig | None = None,
                 device: str | torch.device = "cpu") -> None:  # fmt: skip
        self.cfg = cfg or ReorientConfig()
        self.hand = hand
        model = self.model = sim.model
        self.num_envs = num_envs
        self.device = dev = torch.device(device)
        obj = mujoco.mjtObj

        def tensor(x, dtype=torch.float32):
            return torch.as_tensor(np.asarray(x), dtype=dtype, device=dev)

        jid = [sim.name2id(obj.mjOBJ_JOINT, j) for j in hand.joints]
        self.joint_qadr = tensor(model.jnt_qposadr[jid], torch.long)
        self.joint_dadr = tensor(model.jnt_dofadr[jid], torch.long)
        lim = np.array([hand.joint_limits[j] for j in hand.joints], dtype=np.float32)
        self.joint_lo, self.joint_hi = tensor(lim[:, 0]), tensor(lim[:, 1])
        fj = sim.name2id(obj.mjOBJ_JOINT, OBJECT_JOINT)
        self.obj_qadr = int(model.jnt_qposadr[fj])
        self.obj_dadr = int(model.jnt_dofadr[fj])
        self.tip_sites = tensor(
            [sim.name2id(obj.mjOBJ_SITE, s) for s in hand.fingertips.values()], torch.long
        )
        touch = [sim.name2id(obj.mjOBJ_SENSOR, f"touch_{f}") for f in hand.fingertips]
        self.touch_adr = tensor(model.sensor_adr[touch], torch.long)
        self.target_mocap = int(model.body_mocapid[sim.name2id(obj.mjOBJ_BODY, TARGET_BODY)])
        ctrl = model.actuator_ctrlrange.astype(np.float32)
        self.ctrl_lo, self.ctrl_hi = tensor(ctrl[:, 0]), tensor(ctrl[:, 1])
        # the driver joint of each actuator (joint transmission) or -1 (tendon)
        act_joint = [
            hand.joints.index(model.joint(int(model.actuator_trnid[a, 0])).name)
            if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
            else -1
            for a in range(model.nu)
        ]
        self.act_joint = tensor(act_joint, torch.long)
        self.act_measured = self.act_joint >= 0
        """Actuators whose joint position is measured (joint transmissions)."""
        self._act_cols = self.act_joint.clamp(min=0)  # columns of joint_pos, per actuator
        self.act_pos: torch.Tensor | None = None
        """[N, A] the actuators' joint positions as last read (``relative_margin``)."""
        self.couplings = [
            (hand.joints.index(f), hand.joints.index(d), c)
            for f, d, c in hand.couplings
            if f in hand.joints and d in hand.joints
        ]
        tp = self.cfg.target_position or target_position(hand, self.cfg.scene.cube_size)
        self.target_pos = tensor(tp)
        self.start_pos = tensor(self.cfg.start_position or tp)
        frac = [grasp_fraction(model.actuator(a).name) for a in range(model.nu)]
        frac = tensor([self.cfg.grasp_flex if f is None else f for f in frac])
        self.grasp_ctrl = self.ctrl_lo + frac * (self.ctrl_hi - self.ctrl_lo)
        self.target_max_angle = float(self.cfg.target_max_angle)
        self.num_actions = model.nu
        self.num_fingers = len(hand.fingertips)
        self.substeps = self.cfg.scene.substeps
        self.max_episode_steps = self.cfg.max_episode_steps
        self.weights = dict(self.cfg.weights)
        n = num_envs
        self.target_quat = torch.zeros((n, 4), device=dev)
        self.target_quat[:, 0] = 1
        self.prev_angle = torch.zeros(n, device=dev)
        self.start_z = torch.zeros(n, device=dev)
        self.steps_on_target = torch.zeros(n, dtype=torch.long, device=dev)
        self.consecutive_successes = torch.zeros(n, dtype=torch.long, device=dev)
        self.episode_steps = torch.zeros(n, dtype=torch.long, device=dev)
        self.last_action = torch.zeros((n, model.nu), device=dev)
        self.ctrl = torch.zeros((n, model.nu), device=dev)
        self.nv = model.nv
        size = int(self.cfg.reset_cache_size)
        j = self.joint_lo.numel()
        self.reset_cache = ResetCache(size, 2 * j + 13 + model.nu, dev) if size else None
        self.cached_start = torch.zeros(n, dtype=torch.bool, device=dev)
        """Worlds whose episode started from the reset cache."""
        self.cache_per_step = max(1, n // 64)
        """Worlds recorded into the reset cache per control step (at most)."""

    # ---------------------------------------------------------------------------- reading
    def read(self, sim) -> ReorientState:
        """Simulator views (float64 on cpu, float32 on warp) → ReorientState (float32). With
        ``relative_margin`` it also keeps the actuators' joint positions (:attr:`act_pos`): the
        env reads the state after every step and reset, so the next action is bounded by the
        joints as they are now."""
        # a copy, also when the sim is already float32 (slices below must not alias it)
        q = sim.qpos.to(torch.float32, copy=True)
        v = sim.qvel.to(torch.float32, copy=True)
        o, d = self.obj_qadr, self.obj_dadr
        joint_pos = q[:, self.joint_qadr]
        if self.cfg.relative_margin:  # the next action is bounded by it
            self.act_pos = joint_pos[:, self._act_cols]
        return ReorientState(
            joint_pos=joint_pos,
            joint_vel=v[:, self.joint_dadr],
            obj_pos=q[:, o : o + 3],
            obj_quat=q[:, o + 3 : o + 7],
            obj_linvel=v[:, d : d + 3],
            obj_angvel=v[:, d + 3 : d + 6],
            tip_pos=sim.site_xpos.float()[:, self.tip_sites],
            touch=sim.sensordata.float()[:, self.touch_adr],
        )

    def info(self, st: ReorientState) -> dict[str, torch.Tensor]:
        """Per-world Gymnasium ``info``: object and target poses (palm = world frame, wxyz)."""
        return {
            "object_pos": st.obj_pos,
            "object_quat": st.obj_quat,
            "target_pos": self.target_pos.expand(self.num_envs, 3),
            "target_quat": self.target_quat,
        }

    def mocap(self) -> dict[int, tuple[torch.Tensor, torch.Tensor]]:
        """The target marker: mocap id → (pos [N, 3], quat [N, 4])."""
        return {self.target_mocap: (self.target_pos.expand(self.num_envs, 3), self.target_quat)}

    # ---------------------------------------------------------------------------- resets
    def sample_reset(self, ids: torch.Tensor, generator: torch.Generator) -> Reset:
        """Initial state of rows ``ids``: hand posture, cube pose, target; counters cleared."""
        n = ids.numel()
        cfg, dev = self.cfg, self.device

        def rand(*shape):
            return torch.rand(shape, generator=generator, device=dev)

        if cfg.reset_posture == "grasp":
            span = self.ctrl_hi - self.ctrl_lo
            eps = rand(n, self.num_actions) * 2 - 1
            ctrl = torch.clamp(
                self.grasp_ctrl + cfg.grasp_noise * eps * span, self.ctrl_lo, self.ctrl_hi
            )
            # joints of joint-driven actuators start at their targets, the others at 0
            q = torch.zeros((n, self.joint_lo.numel()), device=dev)
            drv = (self.act_joint >= 0).nonzero().flatten()
            q[:, self.act_joint[drv]] = ctrl[:, drv]
        else:
            eps = rand(n, self.joint_lo.numel())
            q = cfg.reset_kappa * (self.joint_lo + eps * (self.joint_hi - self.joint_lo))
        # κ·q_min leaves the range where q_min > 0 (an erratum of the seed): clip
        q = torch.maximum(torch.minimum(q, self.joint_hi), self.joint_lo)
        for f, d, c in self.couplings:
            q[:, f] = c * q[:, d]
        if cfg.reset_posture != "grasp":
            ctrl = torch.where(
                self.act_joint >= 0,
                q[:, self.act_joint.clamp(min=0)],
                0.5 * (self.ctrl_lo + self.ctrl_hi),
            )
            ctrl = torch.clamp(ctrl, self.ctrl_lo, self.ctrl_hi)
        pos = self.start_pos + (rand(n, 3) * 2 - 1) * cfg.start_pos_noise
        quat = random_quat(n, generator, dtype=torch.float32, device=dev)
        self.steps_on_target[ids] = 0
        self.consecutive_successes[ids] = 0
        self.episode_steps[ids] = 0
        self.last_action[ids] = 0
        qvel, cached = None, torch.zeros(n, dtype=torch.bool, device=dev)
        cache = self.reset_cache
        if cache is not None and cache.count >= max(1, cache.size // 4):
            cached = rand(n) < cfg.reset_cache_prob
            if cached.any():
                qvel = self._from_cache(cache.draw(int(cached.sum()), generator), cached, q, pos,
                                        quat, ctrl)  # fmt: skip
        self.cached_start[ids] = cached
        self.target_quat[ids] = self.sample_targets(quat, generator)
        self.remember_angle(quat, ids)
        # a drop is judged from the nominal start height, not from a cached cube's
        self.start_z[ids] = torch.where(cached, self.start_pos[2], pos[:, 2])
        self.ctrl[ids] = ctrl
        o = self.obj_qadr
        cols = torch.cat((self.joint_qadr, torch.arange(o, o + 7, device=dev)))
        return Reset(qpos_cols=cols, qpos=torch.cat((q, pos, quat), -1), ctrl=ctrl, qvel=qvel)

    def _from_cache(self, rows, cached, q, pos, quat, ctrl) -> torch.Tensor:
        """The reset's rows ``cached`` [n] (bool) of ``q``, ``pos``, ``quat`` and ``ctrl``
        (this reset's own tensors) overwritten in place by cached states ``rows``; returns the
        full qvel [n, nv] (0 for the other rows)."""
        j, d = self.joint_lo.numel(), self.obj_dadr
        q[cached], pos[cached] = rows[:, :j], rows[:, 2 * j : 2 * j + 3]
        quat[cached], ctrl[cached] = rows[:, 2 * j + 3 : 2 * j + 7], rows[:, 2 * j + 13 :]
        vel = torch.zeros((q.shape[0], self.nv), device=self.device)
        take = cached.nonzero().flatten()
        vel[take[:, None], self.joint_dadr[None, :]] = rows[:, j : 2 * j]
        vel[take, d : d + 6] = rows[:, 2 * j + 7 : 2 * j + 13]
        return vel

    def record(self, st: ReorientState, keep: torch.Tensor, generator: torch.Generator) -> None:
        """Record up to :attr:`cache_per_step` of the worlds ``keep`` [N] (bool) into the
        reset cache, chosen at random."""
        ids = keep.nonzero().flatten()
        if ids.numel() == 0:
            return
        pick = torch.randperm(ids.numel(), generator=generator, device=self.device)
        ids = ids[pick[: self.cache_per_step]]
        parts = (st.joint_pos, st.joint_vel, st.obj_pos, st.obj_quat, st.obj_linvel,
                 st.obj_angvel, self.ctrl)  # fmt: skip
        self.reset_cache.add(torch.cat([x[ids] for x in parts], -1))

    # ---------------------------------------------------------------------------- actions
    def action_to_ctrl(self, action: torch.Tensor) -> torch.Tensor:
        """action [N, A] in [−1, 1] → ctrl [N, A]: absolute joint targets, EMA-smoothed, or
        relative steps from the current targets, optionally leaking toward the grasp posture
        and kept within a margin of the joints' positions as last read
        (``ReorientConfig.action_mode``, ``relative_leak``, ``relative_margin``)."""
        a = torch.clamp(action, -1.0, 1.0)
        if self.cfg.action_mode == "relative":
            step = self.ctrl + self.cfg.relative_step * a
            if self.cfg.relative_leak:
                step = step - self.cfg.relative_leak * (self.ctrl - self.grasp_ctrl)
            m = self.cfg.relative_margin
            if m and self.act_pos is not None:
                bounded = torch.minimum(torch.maximum(step, self.act_pos - m), self.act_pos + m)
                step = torch.where(self.act_measured, bounded, step)
            self.ctrl = torch.maximum(torch.minimum(step, self.ctrl_hi), self.ctrl_lo)
        else:
            target = self.ctrl_lo + 0.5 * (a + 1.0) * (self.ctrl_hi - self.ctrl_lo)
            alpha = self.cfg.action_ema
            self.ctrl = alpha * target + (1.0 - alpha) * self.ctrl
        self.last_action = a
        return self.ctrl

    # ---------------------------------------------------------------------------- maths
    def reward_terms(self, st: ReorientState) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """Unweighted reward terms [N] each (signed), and the angle to target Δθ [N]."""
        cfg = self.cfg
        angle = quat_angle(st.obj_quat, self.target_quat)
        dist = torch.linalg.vector_norm(st.obj_pos - self.target_pos, dim=-1)
        success = angle < cfg.success_tolerance
        dropped = st.obj_pos[:, 2] < self.start_z - cfg.drop_height
        timeout = (self.steps_on_target + 1 >= cfg.steps_per_target) & ~success
        terms = {
            "dist": -dist,
            "rot": 1.0 / (angle.abs() + cfg.rot_eps),
            "progress": self.angle_progress(angle),
            "success": success.float(),
            "drop": -dropped.float(),
            "timeout": -(timeout & ~dropped).float(),
            "pose": -self.pose_deviation().square().mean(-1),
        }
        return terms, angle

    def pose_deviation(self) -> torch.Tensor:
        """[N, A]: each joint target's distance from the grasp posture's, in units of half its
        control range."""
        return 2.0 * (self.ctrl - self.grasp_ctrl) / (self.ctrl_hi - self.ctrl_lo)

    def evaluate(self, st: ReorientState, generator: torch.Generator) -> StepResult:
        """Advance counters; unweighted terms, ends and metrics of this step.

        On success a new target is drawn and the per-target counter restarts (the paper).
        """
        cfg = self.cfg
        terms, angle = self.reward_terms(st)
        success = terms["success"] > 0
        self.steps_on_target += 1
        self.episode_steps += 1
        self.consecutive_successes += success.long()
        hit = success.nonzero().flatten()
        if hit.numel():
            self.target_quat[hit] = self.sample_targets(st.obj_quat[hit], generator)
            self.steps_on_target[hit] = 0
        self.advance_angle(angle, st.obj_quat, hit)
        dropped = terms["drop"] < 0
        timeout = terms["timeout"] < 0
        finished = self.consecutive_successes >= cfg.max_consecutive_successes
        terminated = dropped | timeout | finished
        truncated = (self.episode_steps >= cfg.max_episode_steps) & ~terminated
        reason = end_reasons(truncated, finished=finished, timeout=timeout, drop=dropped)
        if self.reset_cache is not None:
            held = st.obj_pos[:, 2] >= self.start_z - 0.5 * cfg.drop_height
            keep = held & ~terminated & (self.episode_steps >= cfg.reset_cache_min_steps)
            self.record(st, keep, generator)
        metrics = {
            "angle_to_target": angle,
            "consecutive_successes": self.consecutive_successes.float(),
            "dist_to_target": -terms["dist"],
            "episode_steps": self.episode_steps.float(),
            "targets_reached": success.float(),
            "targets_failed": (dropped | timeout).float(),
            # joint targets within 2.5 % of the range from a limit (a policy that stalls
            # parks its fingers there: bench/reorient_stall.py)
            "ctrl_at_limit": self.ctrl_at_limit().float().mean(-1),
        }
        if self.reset_cache is not None:
            metrics["cached_start"] = self.cached_start.float()
        return StepResult(terms, terminated, truncated, reason, metrics)

    def ctrl_at_limit(self, margin: float = 0.025) -> torch.Tensor:
        """[N, A] bool: joint targets within ``margin`` of their control range from a limit."""
        gap = margin * (self.ctrl_hi - self.ctrl_lo)
        return (self.ctrl <= self.ctrl_lo + gap) | (self.ctrl >= self.ctrl_hi - gap)

    def observe(self, st: ReorientState) -> dict[str, torch.Tensor]:
        """Observation groups: ``policy`` [N, P] and ``critic`` [N, C] (a superset)."""
        span = self.joint_hi - self.joint_lo
        jp = 2.0 * (st.joint_pos - self.joint_lo) / span - 1.0
        rel_pos = st.obj_pos - self.target_pos
        tips = (st.tip_pos - st.obj_pos[:, None, :]).flatten(1)
        ctrl = 2.0 * (self.ctrl - self.ctrl_lo) / (self.ctrl_hi - self.ctrl_lo) - 1.0

        def group(target_quat):
            # q and −q are one orientation; the target is shown in the cube's hemisphere
            # (q_obj · q_target ≥ 0), so that the relative quaternion's w = cos(Δθ/2) ≥ 0. A
            # target turned from the cube (the curriculum's) is there already; a uniform one
            # (w ≥ 0, the protocol's) is not whenever the cube's quaternion has wandered to
            # the other sign, which training at θ_max < π never shows the actor.
            dot = (st.obj_quat * target_quat).sum(-1, keepdim=True)
            target_quat = torch.where(dot < 0, -target_quat, target_quat)
            rel_quat = quat_mul(st.obj_quat, quat_conj(target_quat))
            parts = (jp, tips, rel_pos, rel_quat, st.obj_quat, target_quat, self.last_action, ctrl)
            out = torch.cat(parts, -1)
            if self.cfg.policy_velocities:
                vel = (0.1 * st.joint_vel, st.obj_linvel, 0.1 * st.obj_angvel)
                out = torch.cat((out, *vel), -1)
            return out

        critic_part = group(self.target_quat)
        policy = critic_part
        if self.cfg.target_lookahead is not None:
            # the actor's target is the carrot; the critic keeps the true one, in the same slots
            policy = group(toward_quat(st.obj_quat, self.target_quat, self.cfg.target_lookahead))
        n = st.obj_pos.shape[0]
        left = 1.0 - self.steps_on_target.float() / self.cfg.steps_per_target
        critic = torch.cat(
            (
                critic_part,
                0.1 * st.joint_vel,
                st.obj_pos,
                self.target_pos.expand(n, 3),
                st.obj_linvel,
                0.1 * st.obj_angvel,
                torch.tanh(st.touch),
                left[:, None],
            ),
            -1,
        )
        return {"policy": policy, "critic": critic}
