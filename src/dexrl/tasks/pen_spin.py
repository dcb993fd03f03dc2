"""Pen spinning (SPEC.md §4): phases, rotation about the pen axis, named reward terms, metrics.

Pure functions over batched numpy arrays (batch dimension first, ``[B, ...]``); nothing here
steps the simulator, so a vector env can call them on all its worlds at once. numpy, not torch:
the pen-spinning system is a single-world Gymnasium env (SPEC.md §4, Stable-Baselines3), where a
torch round trip per step would cost more than the maths.

Conventions: MuJoCo quaternions ``wxyz``; the pen is a cylinder along its body z axis, lying
across the fingers of an upward-facing hand; "rotation" is the twist about that axis,
accumulated step by step so that it can pass π. Positive rotation is the roll the pen makes
towards the palm (see :mod:`dexrl.envs.pen_spin`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dexrl.tasks.rotations import quat_mul

FINGERS = ("thumb", "index", "middle", "ring", "little")
PEN_SITES = ("start", "middle", "end")
TOUCH_NAMES = tuple(f"touch_{f}" for f in FINGERS) + tuple(f"touch_pen_{s}" for s in PEN_SITES)
"""The 8 touch values, in observation order: 5 fingertips then the 3 pen sites."""

# SPEC.md §4: the episode is cut in 5 time phases, each expecting one finger on given pen
# sites: index → start, thumb → middle/start, middle → middle, ring → end/middle,
# little → end. Bonus +10, the thumb up to +15 (15 on the middle, 10 on the start).
PHASES: tuple[tuple[str, dict[str, float]], ...] = (
    ("index", {"start": 10.0}),
    ("thumb", {"middle": 15.0, "start": 10.0}),
    ("middle", {"middle": 10.0}),
    ("ring", {"end": 10.0, "middle": 10.0}),
    ("little", {"end": 10.0}),
)
PHASE_TERMS = tuple(f"phase_{finger}" for finger, _ in PHASES)
REWARD_TERMS = ("rotation", *PHASE_TERMS, "smooth_spin", "reverse", "drop", "drift", "success")


def phase_bonus_table() -> np.ndarray:
    """[5 phases, 5 fingers, 3 pen sites] bonus paid for that contact in that phase (else 0)."""
    table = np.zeros((len(PHASES), len(FINGERS), len(PEN_SITES)))
    for p, (finger, sites) in enumerate(PHASES):
        for site, bonus in sites.items():
            table[p, FINGERS.index(finger), PEN_SITES.index(site)] = bonus
    return table


BONUS = phase_bonus_table()
EXPECTED = BONUS > 0
"""[5, 5, 3]: which (finger, site) contacts each phase expects."""


@dataclass(frozen=True)
class PenSpinConfig:
    """Task parameters and reward weights (SPEC.md §4); every number is overridable."""

    max_episode_steps: int = 1000
    """Episode length in control steps (SPEC.md §4)."""
    num_phases: int = 5
    """Time phases the episode is cut into (SPEC.md §4); must equal len(PHASES)."""
    success_tolerance: float = 0.24
    """Success when the rotation reaches π − this (rad); 0.24 ⇒ ≈ 2.902 rad (SPEC.md §4), just
    above the evaluation's 2.9 rad, so that an episode the env ends as a success always counts
    as one (with 0.25 ⇒ 2.892 rad an episode could end "successful" and score 0)."""
    success_metric_angle: float = 2.9
    """Rotation (rad) counted as a success by the evaluation protocol (SPEC.md §4)."""
    drop_height: float = -0.04
    """The pen has dropped when its centre is this far below the palm plane (m)."""
    drift_margin: float = 0.06
    """Horizontal distance of the pen from the palm centre tolerated without penalty (m)."""
    target_speed: float = 1.0
    """Spin speed (rad/s) the smooth-spin term rewards most."""
    speed_width: float = 1.0
    """Width (rad/s) of the smooth-spin bell."""
    contact_threshold: float = 1e-3
    """Touch value (N) above which a sensor counts as touching."""
    weights: dict[str, float] = field(
        default_factory=lambda: {
            "rotation": 20.0,
            **{t: 1.0 for t in PHASE_TERMS},
            "smooth_spin": 0.1,
            "reverse": 1.0,
            "drop": 50.0,
            "drift": 20.0,
            "success": 100.0,
        }
    )
    """Term → weight; the reward is Σ weight · term. Penalty terms are negative before weights."""
    sparse: bool = False
    """Reward success only (the sparse-reward baseline, SPEC.md §4)."""


def phase_of(step: np.ndarray, max_steps: int, num_phases: int = 5) -> np.ndarray:
    """step: [B] (0-based) → phase index [B] in [0, num_phases)."""
    return np.minimum(np.asarray(step) * num_phases // max_steps, num_phases - 1).astype(np.int64)


def _twist(q: np.ndarray) -> np.ndarray:
    """q: [B, 4] (body-frame rotation) → signed twist about body z [B] in (−π, π]."""
    w = q[:, 0] * np.sign(q[:, 0] + (q[:, 0] == 0))  # the same rotation with w ≥ 0
    z = q[:, 3] * np.sign(q[:, 0] + (q[:, 0] == 0))
    return 2.0 * np.arctan2(z, w)


def axis_rotation_step(q_prev: np.ndarray, q_cur: np.ndarray) -> np.ndarray:
    """Rotation about the pen's own axis between two orientations.

    q_prev, q_cur: [B, 4] world orientations of the pen → Δθ [B] (rad): the twist about the
    body z axis of ``q_prev⁻¹ ⊗ q_cur`` (swing-twist decomposition). Summed over steps it gives
    the total rotation, which may exceed π.
    """
    conj = q_prev * np.array([1.0, -1.0, -1.0, -1.0])
    return _twist(quat_mul(conj, q_cur))


def pen_axis(q: np.ndarray) -> np.ndarray:
    """q: [B, 4] → the pen's axis (body z) in the world [B, 3]."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack((2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)), axis=-1)


def phase_bonus(contacts: np.ndarray, phase: np.ndarray, paid: np.ndarray) -> np.ndarray:
    """The five phase contact bonuses (SPEC.md §4), each paid at most once per phase.

    contacts: [B, 5 fingers, 3 sites] bool (finger f touches pen site s this step);
    phase: [B] current phase; paid: [B, 5] bool, bonuses already paid (updated in place).
    → [B, 5] bonus per phase term this step (only the current phase's column can be non-zero;
    the bonus is the largest among the expected sites touched, e.g. the thumb 15 on the middle).
    """
    b = np.arange(contacts.shape[0])
    table = BONUS[phase]  # [B, 5, 3]
    value = np.where(contacts, table, 0.0).reshape(contacts.shape[0], -1).max(axis=1)
    out = np.zeros(paid.shape)
    fresh = (value > 0) & ~paid[b, phase]
    out[b, phase] = np.where(fresh, value, 0.0)
    paid[b, phase] |= fresh
    return out


def reward_terms(
    d_theta: np.ndarray,
    dt: float,
    pen_pos: np.ndarray,
    contacts: np.ndarray,
    phase: np.ndarray,
    paid: np.ndarray,
    rotation: np.ndarray,
    cfg: PenSpinConfig,
) -> dict[str, np.ndarray]:
    """Every reward term, unweighted, [B] each (SPEC.md §4).

    d_theta: [B] rotation about the pen axis this step (rad); dt: control period (s);
    pen_pos: [B, 3] pen centre in the palm frame (palm centre at 0, z the palm normal);
    contacts: [B, 5, 3] bool; phase: [B]; paid: [B, 5] (updated in place); rotation: [B]
    total rotation after this step (rad).

    - ``rotation``: Δθ, progress about the pen axis (rad).
    - ``phase_<finger>``: the phase contact bonus (+10, thumb up to +15), once per phase.
    - ``smooth_spin``: exp(−((ω − ω*)/σ)²) with ω = Δθ/dt: rewards a steady forward spin.
    - ``reverse``: −max(0, −ω) (rad/s): penalises backward motion.
    - ``drop``: −1 when the pen is below ``drop_height``.
    - ``drift``: −max(0, ‖pen_xy‖ − drift_margin) (m) from the palm centre.
    - ``success``: 1 when the rotation reaches π − ``success_tolerance``.
    """
    omega = d_theta / dt
    bonus = phase_bonus(contacts, phase, paid)
    terms = {"rotation": d_theta}
    for i, name in enumerate(PHASE_TERMS):
        terms[name] = bonus[:, i]
    terms["smooth_spin"] = np.exp(-(((omega - cfg.target_speed) / cfg.speed_width) ** 2))
    terms["reverse"] = -np.maximum(0.0, -omega)
    terms["drop"] = -dropped(pen_pos, cfg).astype(np.float64)
    terms["drift"] = -np.maximum(0.0, np.linalg.norm(pen_pos[:, :2], axis=1) - cfg.drift_margin)
    terms["success"] = succeeded(rotation, cfg).astype(np.float64)
    return terms


def total_reward(terms: dict[str, np.ndarray], cfg: PenSpinConfig) -> np.ndarray:
    """Σ weight · term [B]; with ``cfg.sparse`` only the success term counts."""
    if cfg.sparse:
        return cfg.weights["success"] * terms["success"]
    return sum(cfg.weights[k] * v for k, v in terms.items())


def dropped(pen_pos: np.ndarray, cfg: PenSpinConfig) -> np.ndarray:
    """pen_pos: [B, 3] in the palm frame → [B] bool."""
    return pen_pos[:, 2] < cfg.drop_height


def succeeded(rotation: np.ndarray, cfg: PenSpinConfig) -> np.ndarray:
    """rotation: [B] total rotation (rad) → [B] bool: ≥ π − tolerance (SPEC.md §4)."""
    return rotation >= np.pi - cfg.success_tolerance


def touch_accuracy(contacts: np.ndarray, phases: np.ndarray) -> float:
    """Share of finger–pen contacts made in the phase that expects them (SPEC.md §4).

    contacts: [T, 5, 3] bool over an episode; phases: [T] → accuracy in [0, 1] (0 when no
    contact was made at all). A contact counts once per step per (finger, site) pair.
    """
    contacts = np.asarray(contacts, dtype=bool)
    total = contacts.sum()
    if total == 0:
        return 0.0
    return float((contacts & EXPECTED[np.asarray(phases)]).sum() / total)
