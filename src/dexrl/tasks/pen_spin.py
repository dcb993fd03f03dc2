"""Pen spinning (docs/tasks/pen-spin.md): a Shadow hand twirls an upright pen about its own axis.

Batched torch over the N worlds of a ``Sim`` (the task contract of :mod:`dexrl.envs.core`);
the task never steps the simulator. Conventions: MuJoCo quaternions ``wxyz``; the pen is a
cylinder along its body z axis, standing upright (body z = world up) in the grasp of a hand
turned on its side; "rotation" is the signed twist about that axis, accumulated step by step
per world so that it can pass π. Positive is counter-clockwise seen from above.

The scene (:func:`pen_spin_scene`): the hand — Menagerie ``shadow_hand`` when available, else
the procedural ``shadow-like`` hand — on its side (:data:`PALM_QUAT`: fingers forward, index on
top, palm site at the origin), so that the fingers stack along the pen, index at the top and
little finger at the bottom, the thumb opposed near the top; the pen's *start* (body +z) is its
top, its *end* (body −z) its bottom. Touch sensors on the five fingertips and on three thirds of
the pen (start, middle, end) — 8 values —, framepos / framequat / framezaxis sensors of the pen,
and one MuJoCo ``contact`` sensor per fingertip (distal body) against the pen geom, reporting up
to :data:`CONTACT_SLOTS` contact points: the finger × pen-third contact matrix of every world
is read from ``sensordata`` in torch (no loop over contacts), each point classed by its
position along the pen axis.

The start state is a settled grasp (:func:`settled_start`, :data:`GRASPS`); at every reset the
pen slides a little along its axis and turns at random about it. A drop — the pen's centre
``drop_height`` below its start, or its axis ``drop_tilt`` from vertical — ends the episode;
so does a success: rotation ≥ ``success_angle`` forwards with the pen upright (within
``success_tilt``) and held (within ``held_distance`` of where it started).

Observation ``policy``: hand joint positions, pen quaternion, the 8 touch values as
log(1 + N) (``touch=False`` drops them: the no-touch baseline), with ``clock_hz`` > 0 a clock
(episode progress and sin/cos of a ``clock_hz`` rhythm; not in the paper's observation);
with ``pen_quat_noise`` > 0 the pen quaternion is a noisy estimate (a fresh random turn each
step). ``critic`` adds privileged state (and then the true quaternion). Action: the
actuators named in ``actuators`` (default :data:`KEY_ACTUATORS`) in [−1, 1], absolute joint
targets over their whole ctrlrange with 0 at the grasp (−1 → the range's low end, +1 → its
high end, linear on each side); the others hold the grasp. Episodes last 1000 steps and end
early on a drop or a success.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import mujoco
import numpy as np
import torch

from dexrl.models.hands import HandSpec
from dexrl.tasks.base import EndReason, Reset, StepResult
from dexrl.tasks.pen_spin_config import (  # noqa: F401 - the task's public names
    BONUS,
    EXPECTED,
    FINGERS,
    GRASPS,
    KEY_ACTUATORS,
    PALM_QUAT,
    PEN_BODY,
    PEN_GEOM,
    PEN_JOINT,
    PEN_SITES,
    PHASE_TERMS,
    PHASES,
    PRESETS,
    REWARD_TERMS,
    TOUCH_NAMES,
    PenSceneConfig,
    PenSpinConfig,
    default_hand,
    phase_bonus_table,
)
from dexrl.tasks.pen_spin_scene import (  # noqa: F401 - the task's public names
    CONTACT_SLOTS,
    check_actuators,
    grasp_ctrl,
    hand_key,
    palm_frame,
    pen_spin_scene,
    settled_start,
)
from dexrl.tasks.rotations import axis_angle_quat, quat_mul, yaw_quat

# ---------------------------------------------------------------------------------- maths
_CONSTANTS = {"bonus": BONUS, "zsign": (1.0, -1.0, 1.0, -1.0)}
_CACHE: dict[tuple, torch.Tensor] = {}


def _const(name: str, device: torch.device, dtype=torch.float32) -> torch.Tensor:
    """A constant tensor, made once per device and dtype (not at every step)."""
    key = (name, device, dtype)
    if key not in _CACHE:
        _CACHE[key] = torch.as_tensor(np.asarray(_CONSTANTS[name]), dtype=dtype, device=device)
    return _CACHE[key]


def phase_of(step: torch.Tensor, max_steps: int, num_phases: int = 5) -> torch.Tensor:
    """step: [B] (0-based) → phase index [B] in [0, num_phases)."""
    return torch.clamp(torch.as_tensor(step) * num_phases // max_steps, max=num_phases - 1).long()


def axis_rotation_step(q_prev: torch.Tensor, q_cur: torch.Tensor) -> torch.Tensor:
    """Rotation about the pen's own axis between two world orientations [B, 4] → Δθ [B]
    (rad): the twist about body z of ``q_prev⁻¹ ⊗ q_cur`` (swing-twist decomposition), in
    (−π, π]. Summed over steps it gives the total rotation, which may exceed π."""
    w = (q_prev * q_cur).sum(-1)  # the w and z components of q_prev⁻¹ ⊗ q_cur
    z = (q_prev * q_cur.flip(-1) * _const("zsign", q_cur.device, q_cur.dtype)).sum(-1)
    return 2.0 * torch.atan2(torch.where(w < 0, -z, z), w.abs())  # the same rotation, w ≥ 0


def pen_axis(q: torch.Tensor) -> torch.Tensor:
    """q: [B, 4] → the pen's axis (body z) in the world [B, 3]."""
    w, x, y, z = q.unbind(-1)
    return torch.stack((2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)), -1)


def phase_bonus(contacts: torch.Tensor, phase: torch.Tensor, paid: torch.Tensor) -> torch.Tensor:
    """The five phase contact bonuses, each paid at most once per phase (episode).

    contacts: [B, 5 fingers, 3 sites] bool; phase: [B]; paid: [B, 5] bool, bonuses paid
    already (updated in place). → [B, 5] bonus per phase term this step: only the current
    phase's column can be non-zero, the largest bonus among the expected sites touched.
    """
    table = _const("bonus", contacts.device)[phase]  # [B, 5, 3]
    value = torch.where(contacts, table, 0.0).flatten(1).amax(1)
    col = phase[:, None]
    before = paid.gather(1, col)
    fresh = (value[:, None] > 0) & ~before
    paid.scatter_(1, col, before | fresh)
    return torch.zeros(paid.shape, device=contacts.device).scatter_(1, col, value[:, None] * fresh)


def tilt_of(axis: torch.Tensor) -> torch.Tensor:
    """The pen's axis [B, 3] (world) → its angle from vertical (up) [B] (rad, in [0, π])."""
    return torch.acos(torch.clamp(axis[:, 2], -1.0, 1.0))


def dropped(offset: torch.Tensor, tilt: torch.Tensor, cfg: PenSpinConfig) -> torch.Tensor:
    """offset: [B, 3] pen centre − its start (world); tilt: [B] → [B] bool: fallen
    ``drop_height`` or tipped ``drop_tilt``."""
    return (offset[:, 2] < -cfg.drop_height) | (tilt > cfg.drop_tilt)


def held_upright(offset: torch.Tensor, tilt: torch.Tensor, cfg: PenSpinConfig) -> torch.Tensor:
    """[B] bool: the pen is held (‖offset‖ ≤ ``held_distance``) and upright (tilt ≤
    ``success_tilt``)."""
    return (offset.norm(dim=-1) <= cfg.held_distance) & (tilt <= cfg.success_tilt)


def succeeded(rotation: torch.Tensor, offset: torch.Tensor, tilt: torch.Tensor,
              cfg: PenSpinConfig) -> torch.Tensor:  # fmt: skip
    """[B] bool: rotation ≥ the success angle (``sparse_success_angle`` with ``sparse``) in
    the rewarded, positive direction, with the pen upright (tilt ≤ ``success_tilt``) and held
    (‖offset‖ ≤ ``held_distance``). Signed, not |rotation|: on ``shadow_hand`` a pen slipping
    out of the thrashing fingers of a random policy turns backwards past 2.9 rad, upright and
    within 2 cm, in 12 of 64 episodes, and never forwards (docs/tasks/pen-spin.md)."""
    angle = cfg.sparse_success_angle if cfg.sparse else cfg.success_angle
    return (rotation >= angle) & held_upright(offset, tilt, cfg)


def reward_terms(d_theta, dt: float, offset, tilt, contacts, phase, paid, rotation,
                 cfg: PenSpinConfig) -> dict[str, torch.Tensor]:  # fmt: skip
    """Every reward term, unweighted, [B] each (docs/tasks/pen-spin.md "Reward").

    d_theta: [B] twist about the pen axis this step (rad); dt: control period (s); offset:
    [B, 3] pen centre − its start position (world, m); tilt: [B] angle of the pen's axis from
    vertical (rad); contacts: [B, 5, 3] bool; phase: [B]; paid: [B, 5] (updated in place);
    rotation: [B] total twist after this step (rad).

    ``rotation`` Δθ while held (within ``held_distance`` and ``success_tilt``, else 0);
    ``phase_<finger>`` the phase bonus (+10, thumb up to +15), once per phase;
    ``smooth_spin`` exp(−((ω − ω*)/σ)²) while held, ω = Δθ/dt; ``reverse`` −max(0, −ω);
    ``drop`` −1 on a drop; ``drift`` −max(0, ‖offset‖ − drift_margin); ``deviation`` −tilt;
    ``success`` 1 on a success (:func:`succeeded`).
    """
    omega = d_theta / dt
    bonus = phase_bonus(contacts, phase, paid)
    # twist progress counts only while the pen is held upright: a pen slipping out of the hand
    # also spins, and a first PPO run learned to fling it forwards (+1.5 rad in 16 steps, then
    # the drop) when that was paid
    held = held_upright(offset, tilt, cfg).float()
    terms = {"rotation": d_theta * held, **dict(zip(PHASE_TERMS, bonus.unbind(1), strict=True))}
    terms["smooth_spin"] = held * torch.exp(-(((omega - cfg.target_speed) / cfg.speed_width) ** 2))
    terms["reverse"] = -torch.clamp(-omega, min=0.0)
    terms["drop"] = -dropped(offset, tilt, cfg).float()
    terms["drift"] = -torch.clamp(offset.norm(dim=-1) - cfg.drift_margin, min=0.0)
    terms["deviation"] = -tilt
    terms["success"] = succeeded(rotation, offset, tilt, cfg).float()
    return terms


def weights_of(cfg: PenSpinConfig) -> dict[str, float]:
    """The weight of every term: with ``cfg.sparse`` only success counts; without ``touch``
    (the no-touch baseline) the phase contact bonuses count 0 too, so that touch is removed
    from both the observation and the reward (the paper's no-touch row)."""
    if cfg.sparse:
        return {k: (v if k == "success" else 0.0) for k, v in cfg.weights.items()}
    if not cfg.touch:
        return {k: (0.0 if k in PHASE_TERMS else v) for k, v in cfg.weights.items()}
    return dict(cfg.weights)


def total_reward(terms: dict[str, torch.Tensor], cfg: PenSpinConfig) -> torch.Tensor:
    """Σ weight · term [B] (what BatchEnv computes from :attr:`PenSpinTask.weights`)."""
    w = weights_of(cfg)
    return sum(w[k] * v for k, v in terms.items())


def touch_accuracy(contacts, phases) -> float:
    """Share of finger–pen contacts made in the phase that expects them.

    contacts: [T, 5, 3] bool over an episode; phases: [T] → accuracy in [0, 1] (0 when no
    contact was made at all). A contact counts once per step per (finger, site) pair.
    """
    contacts = np.asarray(contacts, dtype=bool)
    total = contacts.sum()
    if total == 0:
        return 0.0
    return float((contacts & EXPECTED[np.asarray(phases)]).sum() / total)


# ---------------------------------------------------------------------------------- task
@dataclass
class PenSpinState:
    """What the task reads from the simulator, [N, …] float32."""

    joint_pos: torch.Tensor  # [N, J]
    pen_pos: torch.Tensor  # [N, 3] world (framepos sensor)
    pen_quat: torch.Tensor  # [N, 4] world, wxyz (framequat sensor)
    pen_axis: torch.Tensor  # [N, 3] world (framezaxis sensor)
    pen_linvel: torch.Tensor  # [N, 3]
    pen_angvel: torch.Tensor  # [N, 3]
    touch: torch.Tensor  # [N, 8] raw touch values (N), TOUCH_NAMES order
    contact_slots: torch.Tensor  # [N, 5 fingers, CONTACT_SLOTS, 4]: found, point (world)
    third: float  # L/6 (m): the pen thirds' boundaries along its axis

    @functools.cached_property
    def tilt(self) -> torch.Tensor:
        """[N] angle of the pen's axis from vertical (rad)."""
        return tilt_of(self.pen_axis)

    @functools.cached_property
    def contacts(self) -> torch.Tensor:
        """[N, 5 fingers, 3 thirds] bool: fingertip f touches the pen's third s (start: the
        contact point lies more than L/6 along the pen axis from its centre, L the pen
        length; end: less than −L/6; middle: between)."""
        slots = self.contact_slots
        rel = slots[..., 1:] - self.pen_pos[:, None, None, :]
        z = (rel * self.pen_axis[:, None, None, :]).sum(-1)  # [N, 5, S]
        start, end = z > self.third, z < -self.third
        hit = torch.stack((start, ~(start | end), end), -1) & (slots[..., :1] > 0)
        return hit.any(2)


class PenSpinTask:
    """Rotation, phases and rewards of pen spinning for N worlds (see the module doc)."""

    name = "pen-spin"

    @staticmethod
    def scene(hand: HandSpec, cfg: PenSpinConfig) -> mujoco.MjSpec:
        return pen_spin_scene(hand, cfg.scene)

    def __init__(self, hand: HandSpec, sim, num_envs: int, cfg: PenSpinConfig | None = None,
                 device: str | torch.device = "cpu") -> None:  # fmt: skip
        self.cfg = cfg = cfg or PenSpinConfig()
        self.hand = hand
        model = self.model = sim.model
        self.num_envs = n = num_envs
        self.device = dev = torch.device(device)
        obj = mujoco.mjtObj

        def tensor(x, dtype=torch.float32):
            return torch.as_tensor(np.asarray(x), dtype=dtype, device=dev)

        valid = [model.actuator(i).name for i in range(model.nu)]
        self.actuators = check_actuators(cfg.actuators or KEY_ACTUATORS[hand_key(hand)], valid)
        act = np.array([sim.name2id(obj.mjOBJ_ACTUATOR, a) for a in self.actuators])
        rng = model.actuator_ctrlrange
        grasp = grasp_ctrl(model, hand_key(hand))
        self.act_ids = tensor(act, torch.long)
        # ctrl and the start state in float64, as MuJoCo has them
        f64 = torch.float64
        self.ctrl_lo, self.ctrl_hi = tensor(rng[act, 0], f64), tensor(rng[act, 1], f64)
        self.grasp_ctrl = tensor(grasp, f64)
        self.act_grasp = self.grasp_ctrl[self.act_ids]
        jid = [sim.name2id(obj.mjOBJ_JOINT, j) for j in hand.joints]
        self.joint_qadr = tensor(model.jnt_qposadr[jid], torch.long)
        pj = sim.name2id(obj.mjOBJ_JOINT, PEN_JOINT)
        self.pen_qadr, self.pen_dadr = int(model.jnt_qposadr[pj]), int(model.jnt_dofadr[pj])
        self.sim = sim
        self.pen_body = sim.name2id(obj.mjOBJ_BODY, PEN_BODY)
        self.pen_mass = torch.full((n,), float(model.body_mass[self.pen_body]), device=dev)
        """Each world's pen mass (kg) this episode (``pen_mass_scale`` × the nominal)."""

        def adr(name, dim):
            return int(model.sensor_adr[sim.name2id(obj.mjOBJ_SENSOR, name)]) + np.arange(dim)

        # every sensor value the task reads, gathered at once: pos 3, quat 4, axis 3, touch 8,
        # then the contact slots (5 × CONTACT_SLOTS × 4)
        self.sensor_idx = tensor(np.concatenate(
            [adr("pen_pos", 3), adr("pen_quat", 4), adr("pen_axis", 3)]
            + [adr(t, 1) for t in TOUCH_NAMES]
            + [adr(f"contact_{f}", 4 * CONTACT_SLOTS) for f in FINGERS]), torch.long)  # fmt: skip
        self.third = cfg.scene.pen_half_length / 3
        self._gen: torch.Generator | None = None
        """The env's generator (from the last reset), drawing the observation noise."""
        palm_pos, palm_rot = palm_frame(model, hand.palm_site)
        self.palm_pos, self.palm_rot = tensor(palm_pos), tensor(palm_rot)
        qpos0, ctrl0 = settled_start(model, grasp, cfg.scene)
        self.start_qpos, self.start_ctrl = tensor(qpos0, f64), tensor(ctrl0, f64)
        self.start_quat = self.start_qpos[self.pen_qadr + 3 : self.pen_qadr + 7].float()
        self.start_pos = self.start_qpos[self.pen_qadr : self.pen_qadr + 3].float().repeat(n, 1)
        """Each world's pen centre at its reset (world, m): drops, drift and "held" refer to it."""
        self.expected = tensor(EXPECTED, torch.bool)
        self.num_actions = len(self.actuators)
        self.substeps = cfg.scene.substeps
        self.max_episode_steps = cfg.max_episode_steps
        self.control_dt = cfg.scene.timestep * cfg.scene.substeps
        self.weights = weights_of(cfg)
        self.rotation = torch.zeros(n, device=dev)
        self.prev_quat = self.start_quat.repeat(n, 1)
        self.paid = torch.zeros((n, len(PHASES)), dtype=torch.bool, device=dev)
        self.episode_steps = torch.zeros(n, dtype=torch.long, device=dev)
        self.last_state: PenSpinState | None = None
        """The state the last :meth:`evaluate` saw (before any autoreset): for recordings."""
        self.last_phase = torch.zeros(n, dtype=torch.long, device=dev)
        """The phase of the step :meth:`evaluate` last scored."""

    # ---------------------------------------------------------------------------- reading
    def read(self, sim) -> PenSpinState:
        """Simulator views (float64 on cpu, float32 on warp) → PenSpinState (float32 copies)."""
        sd = sim.sensordata[:, self.sensor_idx].float()
        d, n = self.pen_dadr, sd.shape[0]
        v = sim.qvel[:, d : d + 6].to(torch.float32, copy=True)
        return PenSpinState(
            joint_pos=sim.qpos[:, self.joint_qadr].float(),
            pen_pos=sd[:, 0:3],
            pen_quat=sd[:, 3:7],
            pen_axis=sd[:, 7:10],
            pen_linvel=v[:, :3],
            pen_angvel=v[:, 3:],
            touch=sd[:, 10:18],
            contact_slots=sd[:, 18:].view(n, len(FINGERS), CONTACT_SLOTS, 4),
            third=self.third,
        )

    # ---------------------------------------------------------------------------- resets
    def sample_reset(self, ids: torch.Tensor, generator: torch.Generator) -> Reset:
        """The settled grasp, the pen slid U(−init_noise, init_noise) m along its axis and
        turned U(−π, π) about it; per-world counters cleared."""
        k, dev = ids.numel(), self.device
        self._gen = generator
        qpos = self.start_qpos.repeat(k, 1)
        u = torch.rand((k, 2), generator=generator, device=dev, dtype=torch.float64) * 2 - 1
        a = self.pen_qadr
        axis = pen_axis(self.start_quat[None].double())  # [1, 3]
        qpos[:, a : a + 3] += self.cfg.init_noise * u[:, :1] * axis
        twist = yaw_quat(math.pi * u[:, 1])
        qpos[:, a + 3 : a + 7] = quat_mul(self.start_qpos[a + 3 : a + 7].expand(k, 4), twist)
        quat = qpos[:, a + 3 : a + 7].float()
        # out of place: the last StepResult's metrics and state still refer to the old tensors
        self.rotation = self.rotation.index_fill(0, ids, 0.0)
        self.prev_quat = self.prev_quat.index_copy(0, ids, quat)
        self.start_pos = self.start_pos.index_copy(0, ids, qpos[:, a : a + 3].float())
        self.paid[ids] = False
        self.episode_steps[ids] = 0
        if self.cfg.pen_mass_scale != (1.0, 1.0):
            self._draw_pen_mass(ids, generator)
        cols = torch.arange(qpos.shape[1], device=dev)
        return Reset(qpos_cols=cols, qpos=qpos, ctrl=self.start_ctrl.repeat(k, 1))

    def _draw_pen_mass(self, ids: torch.Tensor, generator: torch.Generator) -> None:
        """Pen mass and inertia of worlds ``ids`` × U(pen_mass_scale), written to their
        per-world model fields (torch views, on either backend); ``set_const`` on those rows
        (the mass feeds derived constants)."""
        lo, hi = self.cfg.pen_mass_scale
        u = lo + (hi - lo) * torch.rand(ids.numel(), generator=generator, device=self.device)
        b = self.pen_body
        self.pen_mass = self.pen_mass.index_copy(0, ids, float(self.model.body_mass[b]) * u)
        for name, nominal in (("body_mass", self.model.body_mass[b]),
                              ("body_inertia", self.model.body_inertia[b])):  # fmt: skip
            f = self.sim.model_field(name)
            rows = ids.to(f.device)
            scale = u.to(f.device, f.dtype).reshape(-1, *([1] * (np.ndim(nominal))))
            f[rows, b] = torch.as_tensor(nominal, dtype=f.dtype, device=f.device) * scale
        self.sim.set_const(ids)

    # ---------------------------------------------------------------------------- actions
    def action_to_ctrl(self, action: torch.Tensor) -> torch.Tensor:
        """action [N, A] in [−1, 1] → ctrl [N, nu]: the driven actuators' absolute targets over
        their whole range with 0 at the grasp (linear from the grasp to each end), the others
        at the grasp."""
        a = torch.clamp(action.double(), -1.0, 1.0)
        ctrl = self.grasp_ctrl.repeat(a.shape[0], 1)
        g = self.act_grasp
        ctrl[:, self.act_ids] = g + torch.where(a >= 0, self.ctrl_hi - g, g - self.ctrl_lo) * a
        return ctrl

    # ---------------------------------------------------------------------------- maths
    def evaluate(self, st: PenSpinState, generator: torch.Generator) -> StepResult:
        """Accumulate the rotation, pay the phase bonuses; terms, ends and metrics."""
        cfg = self.cfg
        d_theta = axis_rotation_step(self.prev_quat, st.pen_quat)
        self.prev_quat = st.pen_quat
        self.rotation = self.rotation + d_theta
        phase = phase_of(self.episode_steps, cfg.max_episode_steps, cfg.num_phases)
        contacts = st.contacts
        offset, tilt = st.pen_pos - self.start_pos, st.tilt
        terms = reward_terms(d_theta, self.control_dt, offset, tilt, contacts, phase, self.paid,
                             self.rotation, cfg)  # fmt: skip
        self.episode_steps += 1
        self.last_state, self.last_phase = st, phase
        drop, success = terms["drop"] < 0, terms["success"] > 0
        terminated = drop | success
        truncated = (self.episode_steps >= cfg.max_episode_steps) & ~terminated
        reason = torch.where(drop, int(EndReason.DROP), torch.where(
            success, int(EndReason.SUCCESS), torch.where(
                truncated, int(EndReason.TIME_LIMIT), int(EndReason.RUNNING)))).to(torch.int8)  # fmt: skip
        num = contacts.flatten(1).sum(1).float()
        expected = (contacts & self.expected[phase]).flatten(1).sum(1).float()
        metrics = {
            "rotation": self.rotation,
            "phase": phase.float(),
            "is_success": terms["success"],
            "dropped": -terms["drop"],
            "tilt": tilt,
            "num_contacts": num,
            "num_expected_contacts": expected,
        }
        return StepResult(terms, terminated, truncated, reason, metrics)

    def observe(self, st: PenSpinState) -> dict[str, torch.Tensor]:
        """``policy``: joints, pen quat (noisy with ``pen_quat_noise`` > 0), log1p(touch)
        (with ``touch``), clock (``clock_hz`` > 0). ``critic``: policy + pen position (palm
        frame), pen velocities, rotation so far and episode progress, then the true pen quat
        when the policy's is noisy."""
        progress = self.episode_steps.float() / self.cfg.max_episode_steps
        parts = [st.joint_pos, self._noisy_quat(st.pen_quat)]
        if self.cfg.touch:
            parts.append(torch.log1p(st.touch))
        if self.cfg.clock_hz > 0:
            w = (2 * math.pi * self.cfg.clock_hz * self.control_dt) * self.episode_steps.float()
            parts.append(torch.stack((progress, torch.sin(w), torch.cos(w)), -1))
        policy = torch.cat(parts, -1)
        offset = (st.pen_pos - self.start_pos) @ self.palm_rot  # palm frame
        critic = torch.cat((policy, offset, st.pen_linvel, 0.1 * st.pen_angvel,
                            self.rotation[:, None], progress[:, None]), -1)  # fmt: skip
        if self.cfg.pen_quat_noise > 0:  # the critic's pen pose is the true one
            critic = torch.cat((critic, st.pen_quat), -1)
        return {"policy": policy, "critic": critic}

    def _noisy_quat(self, quat: torch.Tensor) -> torch.Tensor:
        """``quat`` [N, 4] turned by a random rotation per world (axis uniform, angle
        N(0, ``pen_quat_noise``)); ``quat`` itself when the noise is off."""
        sigma = self.cfg.pen_quat_noise
        if sigma == 0:
            return quat
        n = quat.shape[0]
        axis = torch.randn((n, 3), generator=self._gen, device=quat.device)
        angle = sigma * torch.randn(n, generator=self._gen, device=quat.device)
        return quat_mul(axis_angle_quat(axis, angle).to(quat.dtype), quat)

    def info(self, st: PenSpinState) -> dict[str, torch.Tensor]:
        """Per-world Gymnasium info entries. The adapters add the terms and the metrics, and a
        metric of the same name (``rotation``, ``phase``, ``is_success``, ``dropped``) then
        gives the value of the step just taken (of the ended episode, on an autoreset)."""
        offset, tilt = st.pen_pos - self.start_pos, st.tilt
        out = {
            "pen_pos": st.pen_pos,
            "pen_quat": st.pen_quat,
            "rotation": self.rotation,
            "phase": phase_of(self.episode_steps, self.cfg.max_episode_steps, self.cfg.num_phases),
            "step": self.episode_steps,
            "contacts": st.contacts,
            "is_success": succeeded(self.rotation, offset, tilt, self.cfg),
            "dropped": dropped(offset, tilt, self.cfg),
            "tilt": tilt,
        }
        out.update({name: st.touch[:, i] for i, name in enumerate(TOUCH_NAMES)})
        return out
