"""HiFun's pieces below the env (docs/tasks/hifun.md): the task settings, the arm's Cartesian
controller, the hand skills and the scripted demonstrator.

- :class:`ArmController` turns an end-effector increment Δx = [Δp, Δω] of the ``grip`` site
  into the FR3's joint targets by differential inverse kinematics (``mink``, a few iterations
  per control step from the measured joint angles), with the commanded pose kept inside a
  workspace box and within ``max_lag`` of the measured one, so that a blocked hand does not
  wind the command up.
- A hand skill maps the skill clock ``k`` (control steps since the skill was activated) and
  the skill observation to hand joint targets θ_skill. :class:`ReferenceSkill` replays the
  task's reference trajectory θ_ref (the "kinesthetic" demonstration, a file shipped with the
  package: :func:`load_reference`); the residual skill of the learner adds λ_res·δθ to it.
- :func:`demonstrator` is the scripted human: it reads the privileged pose error, moves the
  grip site to the fixture's grip target, activates the skill there and then does the task's
  arm motion (none, a lift or a turn about the chuck's axis). It gives the demonstrations,
  the DMP warm start's single demonstration and the corrector of the interventions.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

from dexrl.models import hifun_scene as hs

PERTURBATIONS = ("pose", "displace", "tighten")
"""The seed's perturbations: randomised object poses (wider fixture noise), an approach-phase
displacement of the fixture, a re-tightened chuck (``unscrew``: friction × ``tighten_factor``)."""

ARM_MOTIONS = {"trigger-press": "hold", "unscrew": "turn", "slot-retrieve": "lift"}
"""What the arm does while the skill holds the part: nothing, turn the chuck about its axis,
or lift the handle out of the slot."""


@dataclass(frozen=True)
class HiFunConfig:
    """Settings of the coordination-level env (``dexrl/HiFun-v0``)."""

    scene: hs.HiFunSceneConfig = field(default_factory=hs.HiFunSceneConfig)
    control_hz: float = 10.0
    """Control rate of the coordination policy (the arm's and the hand's targets)."""
    max_steps: int = 120
    """Steps before truncation (12 s at 10 Hz)."""
    pos_step: float = 0.01
    """m of grip-site motion per step at |Δp| = 1 (0.1 m/s at 10 Hz)."""
    rot_step: float = 0.08
    """rad of grip-site rotation per step at |Δω| = 1."""
    tau: float = 0.5
    """Activation threshold: α > τ runs the skill clock (it holds when α ≤ τ)."""
    mod_bonus: float = 1.0
    """r_mod when α > τ and the task succeeds (the step of success)."""
    mod_penalty: float = 0.02
    """−r_mod when α > τ and the task has not succeeded (every other activated step)."""
    start_lo: tuple[float, float, float] = (-0.16, -0.10, 0.06)
    start_hi: tuple[float, float, float] = (-0.06, 0.10, 0.16)
    """The grip site starts at the fixture's grip target + U(start_lo, start_hi) (m, world)."""
    fixture_noise: tuple[float, float] = (0.02, 0.1)
    """U(−a, a) on the fixture's x and y (m) and its yaw (rad) at every reset."""
    pose_noise: tuple[float, float] = (0.05, 0.3)
    """The same under the ``pose`` perturbation."""
    displace: float = 0.03
    """m the fixture jumps (a random horizontal direction) under ``displace``, once, at a random
    step in [5, 15) while the skill is not active."""
    tighten_factor: float = 3.0
    perturb: tuple[str, ...] = ()
    """Perturbations of :data:`PERTURBATIONS` applied in this env."""
    workspace_lo: tuple[float, float, float] = (0.25, -0.35, 0.04)
    workspace_hi: tuple[float, float, float] = (0.80, 0.35, 0.50)
    """Box (m, world) the commanded grip position stays in."""
    max_tilt: float = 1.6
    """rad the commanded grip rotation may depart from the working rotation."""
    max_lag: float = 0.03
    """m the commanded grip position may lead the measured one."""

    def __post_init__(self) -> None:
        for name in ("control_hz", "pos_step", "rot_step", "mod_bonus", "tighten_factor",
                     "max_tilt", "max_lag"):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"HiFunConfig.{name} must be a finite number > 0, got {v}")
        if not 0 < self.tau < 1:
            raise ValueError(f"HiFunConfig.tau must be in (0, 1), got {self.tau}")
        if self.mod_penalty < 0 or self.displace < 0 or self.max_steps < 1:
            raise ValueError("mod_penalty and displace must be >= 0, max_steps >= 1")
        bad = [p for p in self.perturb if p not in PERTURBATIONS]
        if bad:
            raise ValueError(f"unknown perturbation(s) {bad}; valid: {', '.join(PERTURBATIONS)}")
        if any(lo > hi for lo, hi in zip(self.start_lo, self.start_hi, strict=True)):
            raise ValueError(f"start_lo {self.start_lo} must be <= start_hi {self.start_hi}")
        sub = 1.0 / (self.control_hz * self.scene.timestep)
        if abs(sub - round(sub)) > 1e-6:
            raise ValueError(f"1 / (control_hz · timestep) must be a whole number of physics "
                             f"steps, got {sub:.3f}")  # fmt: skip

    @property
    def substeps(self) -> int:
        return int(round(1.0 / (self.control_hz * self.scene.timestep)))


PRESETS: dict[str, HiFunConfig] = {"paper": HiFunConfig(), "cpu": HiFunConfig()}
"""Named env settings (the same env; the learner presets differ)."""


# -------------------------------------------------------------------------------- rotations
def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (rad)."""
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, w / max(np.linalg.norm(w), 1e-12), float(np.linalg.norm(w)))
    r = np.zeros(9)
    mujoco.mju_quat2Mat(r, q)
    return r.reshape(3, 3)


def so3_log(r: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of the rotation matrix ``r``."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r).ravel())
    w = np.zeros(3)
    mujoco.mju_quat2Vel(w, q, 1.0)
    return w


# ----------------------------------------------------------------------------- arm control
class ArmController:
    """Differential IK of the grip site (``mink``) on the arm + hand model; see the module
    doc. ``target(q, dp, dw)`` returns the arm's joint targets [7]."""

    def __init__(self, cfg: HiFunConfig, iterations: int = 3) -> None:
        import mink

        self.mink, self.cfg, self.iterations = mink, cfg, iterations
        self.model = hs.arm_with_hand(cfg.scene.timestep).compile()
        self.conf = mink.Configuration(self.model)
        self.task = mink.FrameTask(hs.GRIP_SITE, "site", position_cost=1.0,
                                   orientation_cost=0.3, lm_damping=1e-3)  # fmt: skip
        self.posture = mink.PostureTask(self.model, cost=1e-3)
        self.limits = [mink.ConfigurationLimit(self.model)]
        q0 = np.zeros(self.model.nq)
        q0[:7] = WORKING_QPOS
        self.posture.set_target(q0)
        self.site = self.model.site(hs.GRIP_SITE).id
        self.pos = np.zeros(3)
        self.rot = hs.working_rotation()

    def measure(self, arm_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(position [3], rotation [3, 3]) of the grip site at arm angles ``arm_q``."""
        q = self.conf.q.copy()
        q[:7] = arm_q
        self.conf.update(q)
        d = self.conf.data
        return d.site_xpos[self.site].copy(), d.site_xmat[self.site].reshape(3, 3).copy()

    def reset(self, arm_q: np.ndarray) -> None:
        """Command the measured pose."""
        self.pos, self.rot = self.measure(arm_q)

    def solve(self, arm_q: np.ndarray, pos, rot, iterations: int | None = None) -> np.ndarray:
        """Joint angles [7] toward grip pose (pos, rot) from ``arm_q``."""
        mink = self.mink
        q = self.conf.q.copy()
        q[:7] = arm_q
        self.conf.update(q)
        self.task.set_target(mink.SE3.from_rotation_and_translation(
            mink.SO3.from_matrix(rot), np.asarray(pos, dtype=float)))  # fmt: skip
        for _ in range(iterations or self.iterations):
            v = mink.solve_ik(self.conf, [self.task, self.posture], 0.05, "daqp",
                              damping=1e-3, limits=self.limits)  # fmt: skip
            self.conf.integrate_inplace(v, 0.05)
        return self.conf.q[:7].copy()

    def target(self, arm_q: np.ndarray, p_meas: np.ndarray, dp: np.ndarray,
               dw: np.ndarray) -> np.ndarray:  # fmt: skip
        """Advance the commanded pose by (dp, dw) (world frame, about the grip site), keep it in
        the workspace, near the measured grip position ``p_meas`` (the simulator's, so that no
        second kinematics pass runs per step) and within ``max_tilt`` of the working rotation,
        and return the joint targets."""
        cfg = self.cfg
        pos = np.clip(self.pos + dp, cfg.workspace_lo, cfg.workspace_hi)
        lead = pos - p_meas
        n = np.linalg.norm(lead)
        if n > cfg.max_lag:
            pos = p_meas + lead * (cfg.max_lag / n)
        rot = so3_exp(dw) @ self.rot
        tilt = so3_log(rot @ hs.working_rotation().T)
        t = np.linalg.norm(tilt)
        if t > cfg.max_tilt:
            rot = so3_exp(tilt * (cfg.max_tilt / t)) @ hs.working_rotation()
        self.pos, self.rot = pos, rot
        return self.solve(arm_q, pos, rot)


WORKING_QPOS = (0.0, 0.0, 0.0, -2.4, 0.0, 2.4, 0.0)
"""An arm pose with the hand in the working orientation above the table (the IK's posture
target and the seed of its first solve)."""


# ---------------------------------------------------------------------------- hand skills
REFERENCE_POSTURES: dict[str, dict[str, float]] = {
    "trigger-press": {f"{f}_{j}": v for f in ("index", "middle")
                      for j, v in (("MCP_FE", 1.2), ("PIP", 1.0), ("DIP", 0.6))},
    "slot-retrieve": {f"{f}_{j}": v for f in ("index", "middle", "ring", "pinky")
                      for j, v in (("MCP_FE", 1.3), ("PIP", 1.3), ("DIP", 0.9))},
    "unscrew": {**{f"{f}_{j}": v for f in ("index", "middle", "ring", "pinky")
                   for j, v in (("MCP_FE", 1.3), ("PIP", 1.3), ("DIP", 0.9))},
                "thumb_CMC_FE": 1.2, "thumb_MCP_FE": 0.6, "thumb_IP": 0.8},
}  # fmt: skip
"""The closed posture of each task's scripted demonstration (hand joint name without the
``right_`` prefix → rad); the others stay at the open posture."""

CLOSE_STEPS = {"trigger-press": 15, "slot-retrieve": 10, "unscrew": 10}
"""Control steps over which the demonstration closes the hand (then it holds)."""


def hand_joint_names(model: mujoco.MjModel) -> list[str]:
    """The hand's actuated joints (``hand/right_…``), in actuator order after the arm's 7."""
    return [model.joint(int(model.actuator_trnid[a, 0])).name for a in range(7, model.nu)]


def open_posture(model: mujoco.MjModel) -> np.ndarray:
    """θ_reset: every hand joint at 0 clipped into its range (fingers straight, thumb out)."""
    lo, hi = model.actuator_ctrlrange[7:].T
    return np.clip(np.zeros(model.nu - 7), lo, hi)


@dataclass(frozen=True)
class Reference:
    """A task's reference hand trajectory: θ_ref per skill step [K, 22] and the per-finger
    force thresholds F_max (N) of the skill reward, in :data:`hs.FINGERTIPS` order."""

    task: str
    theta: np.ndarray
    force_max: np.ndarray
    joints: tuple[str, ...]

    def at(self, k: int) -> np.ndarray:
        return self.theta[min(max(k, 0), len(self.theta) - 1)]

    def to_json(self) -> str:
        return json.dumps({"task": self.task, "joints": list(self.joints),
                           "theta": np.round(self.theta, 5).tolist(),
                           "force_max": np.round(self.force_max, 4).tolist()}, indent=1)  # fmt: skip

    @classmethod
    def from_json(cls, text: str) -> Reference:
        d = json.loads(text)
        return cls(d["task"], np.asarray(d["theta"], dtype=float),
                   np.asarray(d["force_max"], dtype=float), tuple(d["joints"]))  # fmt: skip


def scripted_reference(model: mujoco.MjModel, task: str, steps: int = 30) -> np.ndarray:
    """θ_ref [steps, 22] of the scripted demonstration: the open posture ramped linearly to
    :data:`REFERENCE_POSTURES` over :data:`CLOSE_STEPS`, then held."""
    names = [n.removeprefix(hs.HAND_PREFIX + "right_") for n in hand_joint_names(model)]
    theta0 = open_posture(model)
    theta1 = theta0.copy()
    for j, v in REFERENCE_POSTURES[task].items():
        theta1[names.index(j)] = v
    lo, hi = model.actuator_ctrlrange[7:].T
    theta1 = np.clip(theta1, lo, hi)
    ramp = np.clip(np.arange(1, steps + 1) / CLOSE_STEPS[task], 0.0, 1.0)[:, None]
    return theta0 + ramp * (theta1 - theta0)


REFERENCE_DIR = "hifun_reference"
"""Package folder (under ``dexrl/tasks``) of the recorded reference trajectories."""


def reference_path(task: str) -> Path:
    return Path(str(resources.files("dexrl.tasks"))) / REFERENCE_DIR / f"{task}.json"


def load_reference(task: str) -> Reference:
    """The task's shipped reference trajectory (recorded by ``dexrl.tasks.hifun_record``)."""
    if task not in hs.TASKS:
        raise ValueError(f"unknown HiFun task '{task}'; valid: {', '.join(hs.TASKS)}")
    path = reference_path(task)
    if not path.is_file():
        raise FileNotFoundError(f"no reference trajectory for '{task}' at {path}; record it "
                                f"with `python -m dexrl.tasks.hifun_record {task}`")  # fmt: skip
    return Reference.from_json(path.read_text())


class ReferenceSkill:
    """Kinesthetic replay: θ_skill = θ_ref(k), open loop."""

    def __init__(self, ref: Reference) -> None:
        self.ref = ref

    def __call__(self, k: int, obs: np.ndarray) -> np.ndarray:
        return self.ref.at(k)


class ScriptedSkill:
    """The demonstrator's own hand: the scripted closing command (:func:`scripted_reference`),
    which squeezes past the contact where kinesthetic replay of the measured angles does not."""

    def __init__(self, model: mujoco.MjModel, task: str) -> None:
        theta = scripted_reference(model, task, CLOSE_STEPS[task] + 1)
        self.ref = Reference(task, theta, np.zeros(len(hs.FINGERTIPS)), ())

    def __call__(self, k: int, obs: np.ndarray) -> np.ndarray:
        return self.ref.at(k)


# --------------------------------------------------------------------------- demonstrator
@dataclass(frozen=True)
class DemoConfig:
    """The scripted demonstrator (and corrector)."""

    gain: float = 1.0
    """Fraction of the pose error closed per step (before the action clip)."""
    activate_within: float = 0.008
    """m: it activates the skill when the grip site is this close to the grip target."""
    settle_steps: int = 3
    """Steps it holds after the hand has closed before the arm motion starts."""
    lift_speed: float = 1.0
    turn_speed: float = 1.0
    """Action magnitudes of the arm motion (× pos_step, × rot_step)."""


def approach(e, cfg: DemoConfig) -> np.ndarray | None:
    """The demonstrator's Δx [6] toward the grip target of HiFunEnv ``e``, or None once the
    grip site is there (within ``activate_within`` and 0.05 rad)."""
    c = e.cfg
    err_p = e.grip_target_pos() - e.grip_pos()
    err_w = so3_log(e.grip_target_rot() @ e.grip_rot().T)
    if np.linalg.norm(err_p) <= cfg.activate_within and np.linalg.norm(err_w) <= 0.05:
        return None
    return np.clip(np.concatenate((cfg.gain * err_p / c.pos_step, cfg.gain * err_w / c.rot_step)),
                   -1, 1)  # fmt: skip


def demonstrator(env, cfg: DemoConfig | None = None) -> np.ndarray:
    """The scripted human's action for ``env`` (a :class:`dexrl.envs.hifun.HiFunEnv`) now:
    [Δp, Δω, α] in the env's action space. Privileged: it reads the grip target."""
    cfg = cfg or DemoConfig()
    e = env.unwrapped
    a = np.zeros(7)
    k = e.active_steps
    close = CLOSE_STEPS[e.task]
    # approach (with the hand open) until the grip site is at its target, unless a skill that
    # was activated there is under way (after a premature activation it approaches first)
    mine = k > 0 and e.last_activation_error <= cfg.activate_within + 0.005
    step = None if mine else approach(e, cfg)
    if step is not None:
        a[:6] = step
        return a
    a[6] = 1.0
    if k < close + cfg.settle_steps:
        return a
    a[:6] = arm_motion(e, cfg)
    return a


def arm_motion(e, cfg: DemoConfig) -> np.ndarray:
    """The demonstrator's Δx [6] for the arm's part of the task, once the hand holds the part."""
    c = e.cfg
    out = np.zeros(6)
    motion = ARM_MOTIONS[e.task]
    if motion == "lift":
        out[2] = cfg.lift_speed
    elif motion == "turn":
        axis = e.part_axis()
        dw = -cfg.turn_speed * c.rot_step * axis
        center = e.part_pos()
        p = e.grip_pos()
        dp = so3_exp(dw) @ (p - center) + center - p
        out[:3] = np.clip(dp / c.pos_step, -1, 1)
        out[3:6] = -cfg.turn_speed * axis
    return out


class FlatDemonstrator:
    """The scripted demonstrator in the flat action space [Δx (6), hand targets (22) in
    [−1, 1]] of :class:`dexrl.envs.hifun.FlatHiFunEnv` (the corrector of the flat baseline):
    the same approach, then the reference trajectory θ_ref replayed on its own clock, then the
    same arm motion. Stateful: :meth:`reset` at every episode."""

    def __init__(self, cfg: DemoConfig | None = None) -> None:
        self.cfg = cfg or DemoConfig()
        self.k = 0

    def reset(self) -> None:
        self.k = 0

    def __call__(self, env) -> np.ndarray:
        e = env.unwrapped
        coord, cfg = e.coord, self.cfg
        a = approach(coord, cfg) if self.k == 0 else None
        if a is not None:
            theta = coord.theta_reset
        else:
            a = np.zeros(6)
            self.k += 1
            theta = coord.ref.at(self.k)
            if self.k >= CLOSE_STEPS[coord.task] + cfg.settle_steps:
                a = arm_motion(coord, cfg)
        return np.concatenate((a, e.normalise(theta))).astype(np.float32)


# ----------------------------------------------------------------------------- protocol
def run_episodes(env, policy, episodes: int, seed: int) -> dict[str, float]:
    """``policy(obs, env) -> env action`` on ``episodes`` episodes (seeds ``seed`` + i): success
    rate, cycle time (mean seconds to success), the grip error at skill activation (95th
    percentile, m), and the share of episodes that activated the skill."""
    wins, times, act_err = 0, [], []
    dt = 1.0 / env.unwrapped.cfg.control_hz
    info: dict = {}
    for i in range(episodes):
        obs, info = env.reset(seed=seed + i)
        for _ in range(env.unwrapped.cfg.max_steps):
            obs, _, term, trunc, info = env.step(policy(obs, env))
            if term or trunc:
                break
        wins += bool(info["success"])
        if info["success"]:
            times.append(env.unwrapped.steps * dt)
        if not math.isnan(info["activation_error"]):
            act_err.append(info["activation_error"])
    return {"success_rate": wins / episodes,
            "cycle_time_s": float(np.mean(times)) if times else math.nan,
            "activation_error_p95": float(np.percentile(act_err, 95)) if act_err else math.nan,
            "activated": len(act_err) / episodes, "episodes": episodes}  # fmt: skip


# ------------------------------------------------------------------------- residual skill
@dataclass(frozen=True)
class SkillConfig:
    """The hand-skill level (the residual SAC skill, docs/tasks/hifun.md "Hand skills")."""

    residual_scale: float = 0.3
    """λ_res (rad): θ = θ_ref(k) + λ_res·δθ, δθ ∈ [−1, 1]²²."""
    w_track: float = 1.0
    """ω_track of −ω_track‖θ_cur − θ_ref(k)‖² (measured joint angles, rad²)."""
    w_force: float = 0.02
    """ω_force of ω_force·Σ min(‖f_i‖, F_max,i) (fingertip touch, N)."""
    success_bonus: float = 10.0
    max_steps: int = 40
    """Skill steps before truncation (4 s at 10 Hz)."""
    tighten: tuple[float, float] = (1.0, 6.0)
    """``unscrew``: the chuck's friction × U(lo, hi) per episode (randomisation that a skill
    robust to a re-tightened chuck needs; (1, 1) leaves it nominal)."""

    def __post_init__(self) -> None:
        for name in ("residual_scale", "success_bonus"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"SkillConfig.{name} must be a finite number > 0, got {v}")
        if self.w_track < 0 or self.w_force < 0 or self.max_steps < 1:
            raise ValueError("w_track and w_force must be >= 0 and max_steps >= 1")
        lo, hi = self.tighten
        if not 0 < lo <= hi:
            raise ValueError(f"tighten must be (lo, hi) with 0 < lo <= hi, got {self.tighten}")


class ResidualSkill:
    """θ_skill = θ_ref(k) + λ_res·δθ(skill obs), δθ from a frozen actor (``act(obs) -> [22]``
    in [−1, 1], deterministic), clipped to the hand's ranges."""

    def __init__(self, ref: Reference, actor, scale: float, lo: np.ndarray, hi: np.ndarray):
        self.ref, self.actor, self.scale, self.lo, self.hi = ref, actor, scale, lo, hi

    def __call__(self, k: int, obs: np.ndarray) -> np.ndarray:
        delta = np.asarray(self.actor(obs), dtype=float)
        return np.clip(self.ref.at(k) + self.scale * delta, self.lo, self.hi)
