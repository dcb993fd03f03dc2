"""HiFun at the coordination level as a Gymnasium env (docs/tasks/hifun.md):
``gymnasium.make("dexrl/HiFun-v0", task="trigger-press" | "unscrew" | "slot-retrieve")``.

Action ``[Δx ∈ [−1, 1]⁶, α ∈ [0, 1]]``: Δx = [Δp, Δω] moves the grip site by Δp·pos_step (m,
world frame) and turns it by Δω·rot_step (a rotation vector, rad, about the site), through
:class:`dexrl.tasks.hifun.ArmController`; the hand's targets are θ = α·θ_skill + (1 − α)·θ_reset
(the seed's eq. 2), θ_skill from the frozen skill at its clock k, which runs while α > τ and
holds while α ≤ τ (reset only with the episode): a skill released early and re-activated goes
on where it was, and α itself then blends the hand from open to the skill's posture. Observation (float32 [62]): arm joint angles and velocities (×0.1),
hand joint angles, grip position and rotation (6D: its first two columns), the grip target's
position and rotation relative to the grip site (÷ 5 cm, ÷ 0.2 rad: the error a policy must
close to a centimetre reads on the scale of the joint angles), the fixture's yaw (cos, sin), the part's position (÷ its success
threshold) and velocity, the fingertip touch sensors (log(1 + N)), the skill clock (÷ the
hand's closing steps) and the last α.

Rewards as separate streams (never summed by the env): ``reward`` is R_task (1 on the step of
success, which terminates the episode; the seed's binary terminal task reward) and
``info["reward_mod"]`` is r_mod (the seed's eq. 4 read per step: ``mod_bonus`` when α > τ on
the step of success, −``mod_penalty`` when α > τ before it, else 0). The episode is truncated
after ``max_steps``.

This env steps one MuJoCo world, not a :class:`dexrl.envs.core.BatchEnv` task: every step
solves a differential-IK problem (mink) and the learner (RLPD, off-policy at an
update-to-data ratio of 20) spends its time in updates, not in the env.
"""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np

from dexrl.models import hifun_scene as hs
from dexrl.models.scenes import look_at
from dexrl.tasks import hifun as hf

ENV_ID = "dexrl/HiFun-v0"
OBS_DIM = 62
POS_SCALE = 0.05
"""m per unit of the pose error in the observation (a 5 cm error reads 1)."""
ROT_SCALE = 0.2
"""rad per unit of the rotation error in the observation."""
HANDS = {"sharpa_wave": "Menagerie Sharpa Wave (right), 22 joints"}
"""The hands HiFun's scene is built with (``--hand``)."""


class HiFunEnv(gym.Env):
    """See the module doc. ``skill``: a callable ``(k, skill_obs) -> θ [22]`` (default: the
    task's reference trajectory, kinesthetic replay). ``info``: ``success``, ``reward_task``,
    ``reward_mod``, ``activated``, ``alpha``, ``skill_step``, ``grip_error`` (m),
    ``activation_error`` (m, the grip error when the skill was first activated, NaN before;
    ``last_activation_error`` and ``active_steps`` are those of the latest activation),
    ``part`` (the part's joint position), ``perturbed`` (a displacement happened)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, task: str = "trigger-press", cfg: hf.HiFunConfig | None = None,
                 skill=None, render_mode: str | None = None, hand: str = "sharpa_wave",
                 perturb: tuple[str, ...] | str | None = None,
                 reference: bool = True) -> None:  # fmt: skip
        if task not in hs.TASKS:
            raise ValueError(f"unknown HiFun task '{task}'; valid: {', '.join(hs.TASKS)}")
        if hand not in HANDS:
            raise ValueError(f"unknown hand '{hand}' for HiFun; valid: {', '.join(HANDS)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        cfg = cfg or hf.HiFunConfig()
        if perturb is not None:
            from dataclasses import replace

            names = (
                tuple(p for p in perturb.split(",") if p)
                if isinstance(perturb, str)
                else tuple(perturb)
            )
            cfg = replace(cfg, perturb=names)
        self.cfg, self.task, self.render_mode = cfg, task, render_mode
        spec = hs.hifun_scene(task, cfg.scene)
        spec.worldbody.add_camera(name="view", pos=[1.2, -0.7, 0.7],
                                  xyaxes=look_at((1.2, -0.7, 0.7), (0.5, 0.0, 0.15)))  # fmt: skip
        self.model = m = spec.compile()
        self.data = mujoco.MjData(m)
        self.arm = hf.ArmController(cfg)
        # ``reference=False``: no shipped reference needed (the recorder, which makes it)
        self.ref = hf.load_reference(task) if reference else None
        self.skill = skill or (
            hf.ReferenceSkill(self.ref) if self.ref else hf.ScriptedSkill(m, task)
        )
        self.theta_reset = hf.open_posture(m)
        self.arm_qadr = np.array([m.joint(j).qposadr[0] for j in hs.ARM_JOINTS])
        self.arm_dadr = np.array([m.joint(j).dofadr[0] for j in hs.ARM_JOINTS])
        hand_joints = hf.hand_joint_names(m)
        self.hand_qadr = np.array([m.joint(j).qposadr[0] for j in hand_joints])
        part = m.joint(hs.PART_JOINT)
        self.part_qadr, self.part_dadr = int(part.qposadr[0]), int(part.dofadr[0])
        self.part_body = int(part.bodyid[0])
        self.part_friction = float(m.dof_frictionloss[self.part_dadr])
        self.fixture_mocap = int(m.body_mocapid[m.body(hs.FIXTURE_BODY).id])
        self.fixture_home = np.array(m.body(hs.FIXTURE_BODY).pos)
        self.grip_site = m.site(hs.GRIP_SITE).id
        self.target_site = m.site("grip_target").id
        self.touch_adr = np.array([m.sensor(f"touch_{f}").adr[0] for f in hs.FINGERTIPS])
        sc = cfg.scene
        self.threshold = {"trigger-press": sc.trigger_depth, "unscrew": sc.unscrew_angle,
                          "slot-retrieve": sc.retrieve_height}[task]  # fmt: skip
        lo = np.array([-1.0] * 6 + [0.0], dtype=np.float32)
        self.action_space = gym.spaces.Box(lo, np.ones(7, dtype=np.float32), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self._viewer: mujoco.Renderer | None = None
        self.steps = self.skill_step = self.active_steps = 0
        self.alpha = 0.0
        self.activation_error = self.last_activation_error = math.nan
        self.displace_at, self.perturbed = -1, False
        self._fixture_yaw = 0.0
        self._ready = False

    # ---------------------------------------------------------------------------- state
    def grip_pos(self) -> np.ndarray:
        return self.data.site_xpos[self.grip_site].copy()

    def grip_rot(self) -> np.ndarray:
        return self.data.site_xmat[self.grip_site].reshape(3, 3).copy()

    def grip_target_pos(self) -> np.ndarray:
        return self.data.site_xpos[self.target_site].copy()

    def grip_target_rot(self) -> np.ndarray:
        """The grip rotation the skill expects: the working rotation turned by the fixture's
        yaw."""
        return self.data.site_xmat[self.target_site].reshape(3, 3) @ hs.working_rotation()

    def part_value(self) -> float:
        return float(self.data.qpos[self.part_qadr])

    def part_pos(self) -> np.ndarray:
        return self.data.xpos[self.part_body].copy()

    def part_axis(self) -> np.ndarray:
        """World axis of the part's joint."""
        return self.data.xaxis[self.model.joint(hs.PART_JOINT).id].copy()

    def arm_q(self) -> np.ndarray:
        return self.data.qpos[self.arm_qadr].copy()

    def success(self) -> bool:
        return abs(self.part_value()) >= self.threshold

    def skill_obs(self) -> np.ndarray:
        """What a hand skill sees: hand joint angles, touch, the part's state, the clock."""
        d = self.data
        return np.concatenate((
            d.qpos[self.hand_qadr], np.log1p(np.maximum(d.sensordata[self.touch_adr], 0.0)),
            [self.part_value() / self.threshold, d.qvel[self.part_dadr],
             self.skill_step / hf.CLOSE_STEPS[self.task]],
        )).astype(np.float32)  # fmt: skip

    def _observe(self) -> np.ndarray:
        d = self.data
        rot = self.grip_rot()
        yaw = self._fixture_yaw
        obs = np.concatenate((
            d.qpos[self.arm_qadr], 0.1 * d.qvel[self.arm_dadr], d.qpos[self.hand_qadr],
            self.grip_pos(), rot[:, 0], rot[:, 1],
            (self.grip_target_pos() - self.grip_pos()) / POS_SCALE,
            hf.so3_log(self.grip_target_rot() @ rot.T) / ROT_SCALE,
            [math.cos(yaw), math.sin(yaw), self.part_value() / self.threshold,
             d.qvel[self.part_dadr]],
            np.log1p(np.maximum(d.sensordata[self.touch_adr], 0.0)),
            [self.skill_step / hf.CLOSE_STEPS[self.task], self.alpha],
        ))  # fmt: skip
        return obs.astype(np.float32)

    def _info(self, **extra) -> dict:
        return {"success": self.success(), "skill_step": self.skill_step, "alpha": self.alpha,
                "grip_error": float(np.linalg.norm(self.grip_target_pos() - self.grip_pos())),
                "activation_error": self.activation_error, "part": self.part_value(),
                "perturbed": self.perturbed, **extra}  # fmt: skip

    # ---------------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng, cfg, m, d = self.np_random, self.cfg, self.model, self.data
        mujoco.mj_resetData(m, d)
        a, yaw_a = cfg.pose_noise if "pose" in cfg.perturb else cfg.fixture_noise
        pos = self.fixture_home + np.array([rng.uniform(-a, a), rng.uniform(-a, a), 0.0])
        self._fixture_yaw = float(rng.uniform(-yaw_a, yaw_a))
        self._place_fixture(pos)
        tight = self.task == "unscrew" and "tighten" in cfg.perturb
        m.dof_frictionloss[self.part_dadr] = self.part_friction * (
            cfg.tighten_factor if tight else 1.0
        )
        mujoco.mj_forward(m, d)
        start = self.grip_target_pos() + rng.uniform(cfg.start_lo, cfg.start_hi)
        q = self.arm.solve(np.array(hf.WORKING_QPOS), start, self.grip_target_rot(), 30)
        d.qpos[self.arm_qadr] = q
        d.ctrl[:7] = q
        d.qpos[self.hand_qadr] = self.theta_reset
        d.ctrl[7:] = self.theta_reset
        mujoco.mj_forward(m, d)
        self.arm.reset(q)
        self.steps = self.skill_step = self.active_steps = 0
        self.alpha = 0.0
        self.activation_error = self.last_activation_error = math.nan
        self.perturbed = False
        self.displace_at = int(rng.integers(5, 15)) if "displace" in cfg.perturb else -1
        self._ready = True
        return self._observe(), self._info()

    def _place_fixture(self, pos: np.ndarray) -> None:
        q = np.zeros(4)
        mujoco.mju_axisAngle2Quat(q, np.array([0.0, 0.0, 1.0]), self._fixture_yaw)
        self.data.mocap_pos[self.fixture_mocap] = pos
        self.data.mocap_quat[self.fixture_mocap] = q

    def step(self, action):
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (7,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be 7 finite numbers [Δp (3), Δω (3), α], got {action!r}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        cfg, m, d = self.cfg, self.model, self.data
        self.alpha = float(a[6])
        activated = self.alpha > cfg.tau
        if activated and not self.active_steps:  # a rising edge of α over τ
            err = float(np.linalg.norm(self.grip_target_pos() - self.grip_pos()))
            self.last_activation_error = err
            if math.isnan(self.activation_error):
                self.activation_error = err
        self.active_steps = self.active_steps + 1 if activated else 0
        self.skill_step += int(activated)
        theta_skill = np.asarray(self.skill(self.skill_step, self.skill_obs()))
        d.ctrl[:7] = self.arm.target(self.arm_q(), self.grip_pos(), a[:3] * cfg.pos_step,
                                     a[3:6] * cfg.rot_step)  # fmt: skip
        d.ctrl[7:] = self.alpha * theta_skill + (1.0 - self.alpha) * self.theta_reset
        if self.steps == self.displace_at and not activated:
            ang = self.np_random.uniform(0, 2 * math.pi)
            shift = cfg.displace * np.array([math.cos(ang), math.sin(ang), 0.0])
            self._place_fixture(d.mocap_pos[self.fixture_mocap] + shift)
            self.perturbed = True
        mujoco.mj_step(m, d, nstep=cfg.substeps)
        self.steps += 1
        success = self.success()
        r_task = float(success)
        r_mod = (cfg.mod_bonus if success else -cfg.mod_penalty) if activated else 0.0
        truncated = not success and self.steps >= cfg.max_steps
        if success or truncated:
            self._ready = False
        info = self._info(reward_task=r_task, reward_mod=r_mod, activated=activated)
        return self._observe(), r_task, success, truncated, info

    def render(self):
        """An RGB frame from the side (``render_mode="rgb_array"``)."""
        if self._viewer is None:
            self._viewer = mujoco.Renderer(self.model, height=480, width=640)
        self._viewer.update_scene(self.data, camera="view")
        return self._viewer.render().copy()

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


class HandSkillEnv(gym.Env):
    """The hand-skill level: the residual δθ of one task's skill, with the arm played by the
    scripted demonstrator (docs/tasks/hifun.md "Hand skills").

    ``reset`` places the grip site at the grip target (the demonstrator's approach, hand open)
    and activates the skill; a step applies θ = θ_ref(k) + λ_res·δθ (action δθ ∈ [−1, 1]²²)
    while the demonstrator does the arm's part of the task. Observation: the skill observation
    (hand joint angles, fingertip touch, the part, the skill clock). Reward (the seed's):
    −ω_track‖θ_cur − θ_ref(k)‖² on the *measured* angles + ω_force·Σ min(f_i, F_max,i) + the
    success bonus on the step of success, which terminates."""

    def __init__(self, task: str = "unscrew", cfg: hf.HiFunConfig | None = None,
                 skill_cfg: hf.SkillConfig | None = None) -> None:  # fmt: skip
        self.coord = HiFunEnv(task, cfg)
        self.task, self.skill_cfg = task, skill_cfg or hf.SkillConfig()
        self.ref = self.coord.ref
        m = self.coord.model
        self.lo, self.hi = m.actuator_ctrlrange[7:].T
        self._delta = np.zeros(m.nu - 7)
        self.coord.skill = self._theta
        n = len(self.coord.skill_obs())
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (n,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (m.nu - 7,), np.float32)
        self.steps = 0

    def _theta(self, k: int, obs: np.ndarray) -> np.ndarray:
        return np.clip(self.ref.at(k) + self.skill_cfg.residual_scale * self._delta,
                       self.lo, self.hi)  # fmt: skip

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        c, sc = self.coord, self.skill_cfg
        c.reset(seed=seed)
        if self.task == "unscrew":
            f = float(self.np_random.uniform(*sc.tighten))
            c.model.dof_frictionloss[c.part_dadr] = c.part_friction * f
        self._delta[:] = 0.0
        for _ in range(c.cfg.max_steps - sc.max_steps):  # the approach, hand open
            a = hf.demonstrator(c)
            if a[6] > c.cfg.tau:
                break
            c.step(a)
        self.steps = 0
        return c.skill_obs(), {"success": c.success()}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self._delta.shape or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {len(self._delta)} finite numbers, got shape "
                             f"{a.shape}")  # fmt: skip
        c, sc = self.coord, self.skill_cfg
        self._delta[:] = np.clip(a, -1.0, 1.0)
        arm = hf.demonstrator(c)
        arm[6] = 1.0
        _, _, success, trunc, info = c.step(arm)
        self.steps += 1
        k = c.skill_step
        theta = c.data.qpos[c.hand_qadr]
        track = float(np.sum((theta - self.ref.at(k)) ** 2))
        force = np.minimum(np.maximum(c.data.sensordata[c.touch_adr], 0.0), self.ref.force_max)
        r = -sc.w_track * track + sc.w_force * float(force.sum()) + sc.success_bonus * success
        truncated = not success and (trunc or self.steps >= sc.max_steps)
        info = {**info, "track_error": track, "force": float(force.sum())}
        return c.skill_obs(), r, success, truncated, info

    def close(self) -> None:
        self.coord.close()


class FlatHiFunEnv(gym.Env):
    """The flat baseline's env (HIL-SERL-like): one policy over the full arm and hand,
    action ``[Δx ∈ [−1, 1]⁶, hand targets ∈ [−1, 1]²²]`` (each joint's range), no skill and
    no α; the same scene, observation, perturbations and R_task as ``dexrl/HiFun-v0`` (r_mod
    does not exist here). ``info`` as HiFunEnv's, without the activation figures (NaN)."""

    metadata = HiFunEnv.metadata

    def __init__(self, task: str = "trigger-press", cfg: hf.HiFunConfig | None = None,
                 render_mode: str | None = None) -> None:  # fmt: skip
        self.coord = HiFunEnv(task, cfg, render_mode=render_mode)
        self.task, self.cfg = task, self.coord.cfg
        m = self.coord.model
        self.lo, self.hi = m.actuator_ctrlrange[7:].T
        self._theta = self.coord.theta_reset.copy()
        self.coord.skill = lambda k, obs: self._theta
        self.observation_space = self.coord.observation_space
        self.action_space = gym.spaces.Box(-1.0, 1.0, (6 + m.nu - 7,), np.float32)

    def __getattr__(self, name: str):
        # the scene's state (grip_pos, grip_target_pos, part_value, …) is the inner env's
        if name == "coord":
            raise AttributeError(name)
        return getattr(self.coord, name)

    def normalise(self, theta: np.ndarray) -> np.ndarray:
        """Hand joint targets (rad) → [−1, 1] over each joint's range."""
        return 2.0 * (np.asarray(theta) - self.lo) / (self.hi - self.lo) - 1.0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._theta = self.coord.theta_reset.copy()
        obs, info = self.coord.reset(seed=seed)
        return obs, self._flat_info(info)

    @staticmethod
    def _flat_info(info: dict) -> dict:
        return {**info, "activation_error": math.nan, "last_activation_error": math.nan}

    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        n = self.action_space.shape[0]
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be {n} finite numbers [Δx (6), hand (22)], got "
                             f"shape {a.shape}")  # fmt: skip
        a = np.clip(a, -1.0, 1.0)
        self._theta = self.lo + 0.5 * (a[6:] + 1.0) * (self.hi - self.lo)
        obs, r, term, trunc, info = self.coord.step(np.concatenate((a[:6], [1.0])))
        info = self._flat_info({**info, "reward_mod": 0.0, "activated": False})
        return obs, r, term, trunc, info

    def render(self):
        return self.coord.render()

    def close(self) -> None:
        self.coord.close()
