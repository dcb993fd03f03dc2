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
REWARD_TERMS = (
    "rotation",
    *PHASE_TERMS,
    "smooth_spin",
    "reverse",
    "drop",
    "drift",
    "deviation",
    "success",
)

# "7 key joints of thumb, index, middle, ring, little" (the paper does not list them), chosen for
# the upright grasp: the fingertips press the pen against the opposed thumb, and each finger's
# flexion moves its pad across the pen, tangentially to it: the thumb's rotation (THJ5) and
# flexion (THJ2), the index's proximal (J3) and distal (J0 / J2) flexion, and the distal flexion
# of the middle, ring and little fingers. The other actuators hold the grasp.
KEY_ACTUATORS: dict[str, tuple[str, ...]] = {
    "shadow-like": ("A_THJ5", "A_THJ2", "A_FFJ3", "A_FFJ2", "A_MFJ2", "A_RFJ2", "A_LFJ2"),
    "shadow_hand": ("rh_A_THJ5", "rh_A_THJ2", "rh_A_FFJ3", "rh_A_FFJ0", "rh_A_MFJ0",
                    "rh_A_RFJ0", "rh_A_LFJ0"),
}  # fmt: skip

PALM_QUAT = (0.5, -0.5, -0.5, -0.5)
"""Orientation of the palm site in the world (wxyz): palm x (little → thumb) = world +z,
palm y (wrist → fingers) = world +x, palm normal = world +y. The hand is turned on its side,
fingers pointing forward, index on top, so that the fingers stack along a vertical pen."""


@dataclass(frozen=True)
class Grasp:
    """A hand's settled upright grasp: where the pen stands (palm frame, m; its axis along palm
    x, i.e. vertical) and where each actuator sits, as a fraction of its ctrlrange (names
    without the hand's ``A_`` / ``rh_A_`` prefix; unlisted actuators at 0.5, ``LFJ5`` and the
    wrist as given). Found by a local search over the pen position and the thumb and finger
    flexions for a grasp that keeps the pen within 4 mm of its settled height and within 10° of
    vertical over 5 s, with as many fingertips on it as it can, the thumb's first
    (docs/tasks/pen-spin.md "Scene")."""

    pen_pos: tuple[float, float, float]
    ctrl: dict[str, float]


GRASPS: dict[str, Grasp] = {
    "shadow_hand": Grasp(
        pen_pos=(0.0, 0.075, 0.044),
        ctrl={"THJ5": 0.91, "THJ4": 0.81, "THJ3": 0.5, "THJ2": 0.665, "THJ1": 0.684,
              "FFJ3": 0.985, "FFJ0": 0.406, "MFJ3": 1.0, "MFJ0": 0.035, "RFJ3": 0.78,
              "RFJ0": 0.40, "LFJ3": 0.645, "LFJ0": 0.231, "LFJ5": 0.0, "WRJ2": 0.75,
              "WRJ1": 0.59},
    ),
    "shadow-like": Grasp(
        pen_pos=(0.0, 0.073, 0.035),
        ctrl={"THJ5": 1.0, "THJ4": 0.708, "THJ3": 0.5, "THJ2": 0.171, "THJ1": 0.696,
              "FFJ3": 0.901, "FFJ2": 0.217, "MFJ3": 0.594, "MFJ2": 0.179, "RFJ3": 0.755,
              "RFJ2": 0.421, "LFJ3": 0.65, "LFJ2": 0.181, "LFJ5": 0.0},
    ),
}  # fmt: skip


def grasp_ctrl_fraction(hand_key: str, actuator: str) -> float:
    """Where ``actuator`` sits in the grasp of hand ``hand_key``, as a fraction of its range."""
    return GRASPS[hand_key].ctrl.get(actuator.split("A_")[-1], 0.5)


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
    """Half the pen length (m): it spans the index to the little finger."""
    pen_mass: float = 0.015
    """Pen mass (kg)."""
    friction: float = 1.0
    """Sliding friction of the pen. MuJoCo's contact takes the larger of the two geoms'
    frictions, so a value below the fingers' (1.0 on both hands) changes nothing: measured,
    0.6 gave every pen-spinning row to the digit."""
    timestep: float = 0.004
    """Physics step (s). 4 ms steps the Menagerie hand 2.2× faster than 2 ms (its mesh
    collisions dominate a step) and gave the same baselines (docs/tasks/pen-spin.md)."""
    substeps: int = 5
    """Physics steps per control step (control at 50 Hz)."""
    touch_radius: float = 0.016
    """Radius of the fingertip touch zones (m)."""
    grasp_time: float = 0.6
    """Time (s) the pen is held in place while the fingers close on it (start state)."""
    settle_time: float = 3.0
    """Time (s) the released pen settles in the grasp before the start state is taken (after
    1 s the thumb was still closing onto the pen)."""


def _default_weights() -> dict[str, float]:
    return {"rotation": 20.0, **{t: 1.0 for t in PHASE_TERMS}, "smooth_spin": 0.1,
            "reverse": 1.0, "drop": 50.0, "drift": 20.0, "deviation": 1.0,
            "success": 100.0}  # fmt: skip


@dataclass(frozen=True)
class PenSpinConfig:
    """Everything that defines pen spinning but the hand (docs/tasks/pen-spin.md)."""

    actuators: tuple[str, ...] = ()
    """Actuators the policy drives; empty → :data:`KEY_ACTUATORS` of the hand. A string
    ``"a,b"`` is accepted and split."""
    touch: bool = True
    """Include the 8 touch values in the observation (False: the no-touch baseline)."""
    init_noise: float = 0.015
    """At reset the pen slides U(−init_noise, init_noise) m along its axis in the grasp and
    turns U(−π, π) about it (its pose re-drawn; the grasp is unchanged). ±1.5 cm of the 12 cm
    pen: wide enough that no open-loop gait twirls it from every start, so that touch (the
    only pen position the policy senses) decides success; 0.005 was the default of trials
    PS1–PS24 (docs/tasks/pen-spin.md)."""
    pen_mass_scale: tuple[float, float] = (1.0, 1.0)
    """At reset each world's pen mass (and inertia) is its nominal ``scene.pen_mass`` × U(lo,
    hi), re-drawn per world and episode (domain randomisation; (1, 1): off, the paper's). The
    policy observes no mass: only touch forces tell a heavier pen from a light one."""
    pen_quat_noise: float = 0.0
    """Observation noise on the pen's pose (rad; 0: off, the paper's): at every step the
    policy's pen quaternion is the true one turned by a fresh random rotation, its axis
    uniform and its angle N(0, pen_quat_noise) — a pose estimate as from a camera, which touch
    must then complement. The critic reads the true quaternion."""
    clock_hz: float = 0.0
    """0 (the paper's observation): no clock. > 0: append the episode progress step/max_steps
    (which tells the policy the reward phase) and sin/cos(2π · clock_hz · t)."""
    sparse: bool = False
    """Reward success only (the sparse-reward baseline): every other weight counts as 0, and
    success is paid at ``sparse_success_angle``."""
    max_episode_steps: int = 1000
    """Episode length in control steps."""
    num_phases: int = 5
    """Time phases the episode is cut into; must equal len(PHASES)."""
    success_angle: float = 2.9
    """Rotation (rad, forwards: the rewarded direction) with the pen held upright that is a
    success (ends the episode)."""
    sparse_success_angle: float = 3.0
    """The success angle of the sparse-reward baseline (the paper: ≥ 3.0 rad)."""
    success_tilt: float = 0.35
    """Largest angle (rad, 20°) of the pen's axis from vertical for a success ("upright")."""
    held_distance: float = 0.02
    """Largest distance (m) of the pen's centre from where it started for a success ("held")."""
    drop_height: float = 0.03
    """Drop: the pen's centre is this far (m) below its start height."""
    drop_tilt: float = 0.7
    """Drop: the pen's axis is this far (rad, 40°) from vertical (it tipped over)."""
    drift_margin: float = 0.01
    """Distance (m) of the pen's centre from where it started tolerated without penalty."""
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
        for name in ("clock_hz", "init_noise", "pen_quat_noise"):
            if getattr(self, name) < 0:
                raise ValueError(f"PenSpinConfig.{name} must be >= 0, got {getattr(self, name)}")
        scale = tuple(float(x) for x in self.pen_mass_scale)
        if len(scale) != 2 or not 0 < scale[0] <= scale[1]:
            raise ValueError(f"pen_mass_scale must be (lo, hi) with 0 < lo <= hi, got "
                             f"{self.pen_mass_scale}")  # fmt: skip
        object.__setattr__(self, "pen_mass_scale", scale)
        for name in ("success_angle", "sparse_success_angle", "success_tilt", "held_distance",
                     "drop_height", "drop_tilt"):  # fmt: skip
            if getattr(self, name) <= 0:
                raise ValueError(f"PenSpinConfig.{name} must be > 0, got {getattr(self, name)}")


PRESETS: dict[str, PenSpinConfig] = {
    "paper": PenSpinConfig(),
    # the recipe of trial PS7 (docs/tasks/pen-spin.md "Measured"), the first to twirl the
    # upright pen: a 0.5 Hz clock in the observation (not the paper's; a rhythm at the
    # frequency of the searched gait), twist progress weighted 50, and a drop that costs
    # more than holding on (reverse 0.1, drop 200)
    "cpu": PenSpinConfig(
        clock_hz=0.5,
        weights={**_default_weights(), "rotation": 50.0, "reverse": 0.1, "drop": 200.0},
    ),
}
