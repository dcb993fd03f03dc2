"""Settings of pen spinning (docs/tasks/pen-spin.md): names, the phase table, the scene and task
configs and their presets."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

FINGERS = ("thumb", "index", "middle", "ring", "little")
PEN_SITES = ("start", "middle", "end")
TOUCH_NAMES = tuple(f"touch_{f}" for f in FINGERS) + tuple(f"touch_pen_{s}" for s in PEN_SITES)
"""The 8 touch values, in observation order: 5 fingertips then the 3 pen sites."""
PEN_BODY = "pen"
PEN_GEOM = "pen_geom"
PEN_JOINT = "pen_free"

# docs/tasks/pen-spin.md: the episode is cut in 5 time phases, each expecting one finger on
# given pen sites: index → start, thumb → middle/start, middle → middle, ring → end/middle,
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

# "7 key joints of thumb, index, middle, ring, little" (docs/tasks/pen-spin.md): the thumb's
# opposition (THJ5) and flexion (THJ4) bring its tip onto the pen; each finger's proximal
# flexion (J3) tilts the surface under the pen; the index also gets its distal flexion.
KEY_ACTUATORS: dict[str, tuple[str, ...]] = {
    "shadow-like": ("A_THJ5", "A_THJ4", "A_FFJ3", "A_FFJ2", "A_MFJ3", "A_RFJ3", "A_LFJ3"),
    "shadow_hand": ("rh_A_THJ5", "rh_A_THJ4", "rh_A_FFJ3", "rh_A_FFJ0", "rh_A_MFJ3",
                    "rh_A_RFJ3", "rh_A_LFJ3"),
}  # fmt: skip

REST: dict[str, float] = {}
"""The ctrl of actuators a policy does not drive (missing → 0 clipped to the ctrlrange, a flat
hand; the thumb then lies beside the palm, clear of the pen)."""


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


def default_hand() -> str:
    """``shadow_hand`` when the Menagerie model is available, else ``shadow-like``."""
    from dexrl.models import menagerie

    return "shadow_hand" if menagerie.available("shadow_hand") else "shadow-like"


# ---------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class PenSceneConfig:
    """The pen and the physics of the scene (docs/tasks/pen-spin.md)."""

    pen_radius: float = 0.008
    """Pen radius (m)."""
    pen_half_length: float = 0.06
    """Half the pen length (m): it spans index to little finger."""
    pen_mass: float = 0.015
    """Pen mass (kg)."""
    pen_y: float = 0.06
    """Where the pen is dropped along the fingers, palm frame (m): near the knuckles."""
    drop_z: float = 0.03
    """Height above the palm plane the pen is dropped from when the start state is made (m)."""
    friction: float = 1.0
    """Sliding friction of the pen."""
    timestep: float = 0.002
    """Physics step (s)."""
    substeps: int = 10
    """Physics steps per control step (control at 50 Hz)."""
    touch_radius: float = 0.016
    """Radius of the fingertip touch zones (m)."""
    settle_time: float = 10.0
    """Longest time (s) the dropped pen is left to settle into the start state; settling stops
    earlier once the pen is at rest (after a fixed 1 s the pen still rolled, and a zero action
    then rolled it by −1.3 rad over ~6 s)."""


def _default_weights() -> dict[str, float]:
    return {"rotation": 20.0, **{t: 1.0 for t in PHASE_TERMS}, "smooth_spin": 0.1,
            "reverse": 1.0, "drop": 50.0, "drift": 20.0, "success": 100.0}  # fmt: skip


@dataclass(frozen=True)
class PenSpinConfig:
    """Everything that defines pen spinning but the hand (docs/tasks/pen-spin.md)."""

    actuators: tuple[str, ...] = ()
    """Actuators the policy drives; empty → :data:`KEY_ACTUATORS` of the hand. A string
    ``"a,b"`` is accepted and split."""
    touch: bool = True
    """Include the 8 touch values in the observation (False: the no-touch baseline)."""
    init_noise: float = 0.005
    """Uniform noise (m) on the pen's initial position along its axis at reset."""
    clock_hz: float = 0.0
    """0 (the paper's observation): no clock. > 0: append the episode progress step/max_steps
    (which tells the policy the reward phase) and sin/cos(2π · clock_hz · t). Used by the
    ``cpu`` preset: without a time input a deterministic policy has no rhythm to drive a
    finger gait with."""
    sparse: bool = False
    """Reward success only (the sparse-reward baseline): every other weight counts as 0."""
    max_episode_steps: int = 1000
    """Episode length in control steps."""
    num_phases: int = 5
    """Time phases the episode is cut into; must equal len(PHASES)."""
    success_tolerance: float = 0.24
    """Success when the rotation reaches π − this (rad); 0.24 ⇒ ≈ 2.902 rad, just above the
    evaluation's 2.9 rad, so that an episode ended as a success always counts as one."""
    success_metric_angle: float = 2.9
    """Rotation (rad) counted as a success by the evaluation protocol."""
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
    weights: dict[str, float] = field(default_factory=_default_weights)
    """Term → weight; the reward is Σ weight · term. Penalty terms are negative before weights."""
    scene: PenSceneConfig = field(default_factory=PenSceneConfig)

    def __post_init__(self) -> None:
        act = self.actuators
        if isinstance(act, str):
            act = tuple(a.strip() for a in act.split(",") if a.strip())
        object.__setattr__(self, "actuators", tuple(act))
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"PenSpinConfig.{f.name} must be finite, got {v}")
        if self.num_phases != len(PHASES):
            raise ValueError(
                f"num_phases must be {len(PHASES)} (the phase table), got {self.num_phases}"
            )
        if self.max_episode_steps < 1 or self.scene.substeps < 1:
            raise ValueError("max_episode_steps and scene.substeps must be >= 1")
        if set(self.weights) != set(REWARD_TERMS):
            raise ValueError(f"weights must name exactly the terms {list(REWARD_TERMS)}, "
                             f"got {list(self.weights)}")  # fmt: skip
        if self.clock_hz < 0 or self.init_noise < 0:
            raise ValueError("clock_hz and init_noise must be >= 0")


PRESETS: dict[str, PenSpinConfig] = {
    "paper": PenSpinConfig(),
    # the clock: without it the deterministic policy reached 1.35 rad / 17 % success (100k
    # steps, seed 0), with it 1.96 rad / 56 % (docs/tasks/pen-spin.md)
    "cpu": PenSpinConfig(clock_hz=1.0),
}
