"""Continuous in-hand rotation of the cube about the palm normal (docs/tasks/rotate-z.md).

The in-hand rotation benchmark of Hora (Qi et al., 2022) and MuJoCo Playground's LEAP
``RotateZ``, on the reorientation scene and hands: the hand faces up, so the palm normal is
world z, and the cube is rewarded for turning about +z (counter-clockwise seen from above) for
as long as the episode lasts, without drifting, wobbling or falling.

:class:`RotateZTask` subclasses :class:`~dexrl.tasks.reorient.ReorientTask` for what the two
tasks share: the name binding (``__init__``), reading the simulator (``read``), the hand
posture and cube position of a reset (``sample_reset``) and the action mapping
(``action_to_ctrl``, absolute + EMA or relative). Everything about targets is replaced: there
are none, the target marker is hidden, and the reward, ends, metrics and observations are this
task's own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import mujoco
import torch

from dexrl.models.hands import HandSpec
from dexrl.models.scenes import TARGET_BODY, ReorientSceneConfig, reorient_scene
from dexrl.tasks.base import Reset, StepResult, check_finite, check_weights, end_reasons
from dexrl.tasks.reorient import ReorientState, ReorientTask
from dexrl.tasks.reorient_config import grasp_fraction, target_position  # noqa: F401 - shared
from dexrl.tasks.rotations import quat_mul, quat_rotate, yaw_quat

REWARD_TERMS = ("rotate", "linvel", "drift", "wobble", "action", "drop")


def _default_weights() -> dict[str, float]:
    return {"rotate": 1.0, "linvel": 0.3, "drift": 10.0, "wobble": 0.1, "action": 0.005,
            "drop": 50.0}  # fmt: skip


@dataclass(frozen=True)
class RotateZConfig:
    """Task parameters (docs/tasks/rotate-z.md); the defaults are the ``paper`` preset."""

    weights: dict[str, float] = field(default_factory=_default_weights)
    """Reward term → weight (magnitudes; terms carry their sign): ``rotate`` (clip(ω_z, −ω_max,
    ω_max), rad/s), ``linvel`` (−‖v_obj‖, m/s), ``drift`` (−max(0, ‖p − p_start‖ − margin), m),
    ``wobble`` (−‖ω_xy‖, rad/s), ``action`` (−‖a‖²) and ``drop`` (−1 on a drop)."""
    omega_max: float = 1.0
    """ω_max (rad/s): the rotation reward saturates here (Hora clips at 0.5 rad/s; 1 rad/s is
    a brisk but reachable rate for a 4 cm cube at 20–30 Hz control)."""
    omega_source: str = "state"
    """Where ``rotate`` takes ω_z from. "state" (as Hora's code does): the cube's angular
    velocity read from the simulator at the end of the control step, in the world frame.
    "finite_difference" (an option of ours): the yaw turned over the control step divided by its
    duration, Δψ/Δt, which no jitter within a step can alias (docs/tasks/rotate-z.md)."""
    drift_margin: float = 0.02
    """Distance (m) from the start position that costs nothing (half a cube side)."""
    drop_height: float = 0.1
    """Drop (terminated) when the cube is this far (m) below its start height."""
    max_episode_steps: int = 400
    """Time limit in control steps (truncation): 20 s at 20 Hz, Hora's 400 steps."""
    max_tilt: float = 0.1
    """The start orientation is a uniform yaw, then a tilt of U(0, max_tilt) rad about a
    random horizontal axis."""
    reset_posture: str = "grasp"
    """"grasp": the hand curled around the cube (:func:`grasp_fraction`, ``grasp_flex``,
    ``grasp_noise``); "flat": the reorientation paper's κ rule (``reset_kappa``)."""
    grasp_flex: float = 0.35
    """Fraction of the flexion range of the finger joints in the grasp posture."""
    grasp_noise: float = 0.1
    """Per-actuator noise on the grasp posture, as a fraction of its range."""
    reset_kappa: float = 0.2
    """κ of the flat posture q = κ·[q_min + ε(q_max − q_min)]."""
    start_pos_noise: float = 0.01
    """U(−a, a) per axis on the start position (m)."""
    start_position: tuple[float, float, float] | None = None
    """Mean start position of the cube centre (palm frame, m); None: the reorientation
    target position (:func:`target_position`), over the distal palm inside the grasp."""
    target_position: tuple[float, float, float] | None = None
    """Override of the DoA rule that places the start position (palm frame, m)."""
    action_mode: str = "absolute"
    """"absolute": actions are joint targets over the actuator range, EMA-smoothed;
    "relative": ctrl ← clip(ctrl + relative_step·a)."""
    relative_step: float = 1.0 / 24.0
    """rad per control step at |a| = 1 (``action_mode="relative"``)."""
    relative_leak: float = 0.0
    """Leak toward the grasp posture per control step, as ``ReorientConfig.relative_leak``."""
    relative_margin: float = 0.0
    """Bound on a joint target's distance from its joint's position, as
    ``ReorientConfig.relative_margin``."""
    action_ema: float = 0.3
    """ctrl ← α·target + (1 − α)·ctrl (absolute actions only)."""
    scene: ReorientSceneConfig = field(default_factory=ReorientSceneConfig)

    # read by ReorientTask.__init__; this task draws no targets (not a field: not settable)
    target_max_angle: ClassVar[float] = math.pi
    reset_cache_size: ClassVar[int] = 0

    def __post_init__(self) -> None:
        check_finite(self)
        if self.omega_source not in ("state", "finite_difference"):
            raise ValueError(
                f"omega_source must be 'state' or 'finite_difference', got {self.omega_source!r}"
            )
        if self.omega_max <= 0 or self.drop_height <= 0 or self.drift_margin < 0:
            raise ValueError("omega_max and drop_height must be > 0 and drift_margin >= 0")
        if self.max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {self.max_episode_steps}")
        if not 0 <= self.max_tilt <= math.pi:
            raise ValueError(f"max_tilt must be in [0, π], got {self.max_tilt}")
        if self.reset_posture not in ("flat", "grasp"):
            raise ValueError(f"reset_posture must be 'flat' or 'grasp', got {self.reset_posture!r}")
        if self.action_mode not in ("absolute", "relative"):
            raise ValueError(
                f"action_mode must be 'absolute' or 'relative', got {self.action_mode!r}"
            )
        if not 0 < self.action_ema <= 1 or self.relative_step <= 0:
            raise ValueError("action_ema must be in (0, 1] and relative_step > 0")
        if not 0 <= self.relative_leak < 1:
            raise ValueError(f"relative_leak must be in [0, 1), got {self.relative_leak}")
        if not self.relative_margin >= 0:
            raise ValueError(f"relative_margin must be >= 0 (0: off), got {self.relative_margin}")
        if not 0 <= self.grasp_flex <= 1 or not 0 <= self.grasp_noise <= 1:
            raise ValueError("grasp_flex and grasp_noise must be in [0, 1]")
        check_weights(self.weights, REWARD_TERMS)


# "paper": there is no one paper for this task on these hands; it is the reorientation
# paper's physics and control (30 Hz, 8 × 4.2 ms, absolute targets + EMA 0.3). "cpu": the
# recipe that learned reorientation on a CPU (relative targets, 1/24 rad per step at |a| = 1,
# 20 Hz × 5 × 10 ms). Both start from the grasp posture.
PRESETS: dict[str, RotateZConfig] = {
    "paper": RotateZConfig(),
    "cpu": RotateZConfig(
        action_mode="relative", scene=ReorientSceneConfig(control_hz=20.0, substeps=5)
    ),
}


def yaw_step(q: torch.Tensor, prev: torch.Tensor) -> torch.Tensor:
    """Signed rotation about world z from ``prev`` to ``q`` ([N, 4] wxyz → [N], rad in [−π, π)):
    the twist about z of Δq = q ⊗ prev⁻¹, 2·atan2(Δq_z, Δq_w), wrapped. Summed step by step it
    unwraps the yaw, so that turns past ±π keep counting."""
    pw, pv = prev[:, :1], -prev[:, 1:]
    dq = quat_mul(q, torch.cat((pw, pv), -1))
    d = 2.0 * torch.atan2(dq[:, 3], dq[:, 0])
    return torch.remainder(d + math.pi, 2 * math.pi) - math.pi


def yaw_tilt_quat(yaw: torch.Tensor, tilt: torch.Tensor, tilt_dir: torch.Tensor) -> torch.Tensor:
    """q = tilt ⊗ yaw: a turn ``yaw`` about z, then ``tilt`` about the horizontal axis at angle
    ``tilt_dir`` from x ([n] each → [n, 4] wxyz)."""
    z = torch.zeros_like(yaw)
    q_yaw = yaw_quat(yaw)
    s = torch.sin(tilt / 2)
    q_tilt = torch.stack(
        (torch.cos(tilt / 2), s * torch.cos(tilt_dir), s * torch.sin(tilt_dir), z), -1
    )
    return quat_mul(q_tilt, q_yaw)


class RotateZTask(ReorientTask):
    """Rotation about world z for N worlds: reward terms, ends, metrics, observations."""

    name = "rotate-z"

    @staticmethod
    def scene(hand: HandSpec, cfg: RotateZConfig) -> mujoco.MjSpec:
        """The reorientation scene with its target marker made invisible (it stays a mocap
        body, unused)."""
        spec = reorient_scene(hand, cfg.scene)
        for g in spec.body(TARGET_BODY).geoms:
            g.rgba = [0.0, 0.0, 0.0, 0.0]
        return spec

    def __init__(self, hand: HandSpec, sim, num_envs: int, cfg: RotateZConfig | None = None,
                 device: str | torch.device = "cpu") -> None:  # fmt: skip
        super().__init__(hand, sim, num_envs, cfg or RotateZConfig(), device)
        n, dev = num_envs, self.device
        self.control_dt = float(sim.model.opt.timestep) * self.substeps
        self.start_xyz = self.start_pos.expand(n, 3).clone()
        """[N, 3]: where each world's cube started (the drift reference)."""
        self.prev_quat = torch.zeros((n, 4), device=dev)
        self.prev_quat[:, 0] = 1
        self.rotation = torch.zeros(n, device=dev)
        """[N]: accumulated signed yaw of this episode (rad)."""

    # ---------------------------------------------------------------------------- resets
    def sample_targets(self, current: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """No targets: identity quaternions (ReorientTask.sample_reset calls this)."""
        q = torch.zeros_like(current)
        q[:, 0] = 1
        return q

    def sample_reset(self, ids: torch.Tensor, generator: torch.Generator) -> Reset:
        """ReorientTask's posture and position; the cube at a uniform yaw and a small tilt;
        the rotation counter cleared."""
        init = super().sample_reset(ids, generator)
        n, dev = ids.numel(), self.device

        def rand(lo, hi):
            return lo + (hi - lo) * torch.rand(n, generator=generator, device=dev)

        quat = yaw_tilt_quat(
            rand(-math.pi, math.pi), rand(0.0, self.cfg.max_tilt), rand(-math.pi, math.pi)
        )
        init.qpos[:, -4:] = quat  # the cube's free joint is the last 7 columns
        self.start_xyz[ids] = init.qpos[:, -7:-4]
        self.prev_quat[ids] = quat
        self.rotation[ids] = 0
        return init

    def desynchronise(self, generator: torch.Generator) -> None:
        """Spread the worlds over the episode clock (training), so that they do not all reach
        the time limit in the same step."""
        self.episode_steps[:] = torch.randint(
            0, self.max_episode_steps, (self.num_envs,), generator=generator, device=self.device
        )

    def curriculum(self, stats: dict[str, float],
                   since_reset: int | None = None) -> dict[str, float]:  # fmt: skip
        """No curriculum (replaces the reorientation target curriculum)."""
        return {}

    def state_dict(self) -> dict[str, float]:
        return {}

    def load_state_dict(self, state: dict[str, float]) -> None:
        pass

    def mocap(self) -> dict[int, tuple[torch.Tensor, torch.Tensor]]:
        return {}  # the target marker is not used

    # ---------------------------------------------------------------------------- maths
    def world_angvel(self, st: ReorientState) -> torch.Tensor:
        """The cube's angular velocity in the world frame [N, 3] (a free joint's qvel holds it
        in the body frame: ω_world = R(q)·ω_body)."""
        return quat_rotate(st.obj_quat, st.obj_angvel)

    def reward_terms(
        self, st: ReorientState, dyaw: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Unweighted, signed reward terms [N] each (docs/tasks/rotate-z.md, reward table);
        ``dyaw`` [N]: the yaw turned this step (default: from ``prev_quat`` to the state)."""
        cfg = self.cfg
        w = self.world_angvel(st)
        if cfg.omega_source == "finite_difference":
            if dyaw is None:
                dyaw = yaw_step(st.obj_quat, self.prev_quat)
            omega_z = dyaw / self.control_dt
        else:
            omega_z = w[:, 2]
        dist = torch.linalg.vector_norm(st.obj_pos - self.start_xyz, dim=-1)
        dropped = st.obj_pos[:, 2] < self.start_xyz[:, 2] - cfg.drop_height
        return {
            "rotate": torch.clamp(omega_z, -cfg.omega_max, cfg.omega_max),
            "linvel": -torch.linalg.vector_norm(st.obj_linvel, dim=-1),
            "drift": -torch.clamp(dist - cfg.drift_margin, min=0.0),
            "wobble": -torch.linalg.vector_norm(w[:, :2], dim=-1),
            "action": -(self.last_action**2).sum(-1),
            "drop": -dropped.float(),
        }

    def evaluate(self, st: ReorientState, generator: torch.Generator) -> StepResult:
        """Advance the episode clock and the rotation; terms, ends (drop: terminated; time
        limit: truncated) and metrics of this step."""
        dyaw = yaw_step(st.obj_quat, self.prev_quat)
        terms = self.reward_terms(st, dyaw)
        self.episode_steps += 1
        self.rotation += dyaw
        self.prev_quat = st.obj_quat.clone()
        terminated = terms["drop"] < 0
        truncated = (self.episode_steps >= self.max_episode_steps) & ~terminated
        reason = end_reasons(truncated, drop=terminated)
        metrics = {
            "angvel_z": self.world_angvel(st)[:, 2],
            "rotation": self.rotation.clone(),
            "episode_steps": self.episode_steps.float(),
        }
        return StepResult(terms, terminated, truncated, reason, metrics)

    def info(self, st: ReorientState) -> dict[str, torch.Tensor]:
        """Per-world Gymnasium ``info``: cube pose (palm = world frame, wxyz), the rotation so
        far (rad) and ω_z (rad/s)."""
        return {
            "object_pos": st.obj_pos,
            "object_quat": st.obj_quat,
            "rotation": self.rotation.clone(),
            "angvel_z": self.world_angvel(st)[:, 2],
        }

    def observe(self, st: ReorientState) -> dict[str, torch.Tensor]:
        """``policy`` [N, P]: joint positions, fingertips relative to the cube, the cube's offset
        from its start and its orientation, the last action, the ctrl. ``critic`` [N, C]: that,
        plus joint velocities, cube position and velocities (world frame) and touch."""
        span = self.joint_hi - self.joint_lo
        jp = 2.0 * (st.joint_pos - self.joint_lo) / span - 1.0
        tips = (st.tip_pos - st.obj_pos[:, None, :]).flatten(1)
        ctrl = 2.0 * (self.ctrl - self.ctrl_lo) / (self.ctrl_hi - self.ctrl_lo) - 1.0
        offset = st.obj_pos - self.start_xyz
        policy = torch.cat((jp, tips, offset, st.obj_quat, self.last_action, ctrl), -1)
        critic = torch.cat(
            (
                policy,
                0.1 * st.joint_vel,
                st.obj_pos,
                st.obj_linvel,
                0.1 * self.world_angvel(st),
                torch.tanh(st.touch),
            ),
            -1,
        )
        return {"policy": policy, "critic": critic}
