"""Settings of the reorientation task: its config, presets, the target-position rule and the
grasp posture (docs/tasks/reorient.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dexrl.models.hands import PALM, HandSpec
from dexrl.models.scenes import ReorientSceneConfig
from dexrl.tasks.base import check_finite, check_weights

REWARD_TERMS = ("dist", "rot", "progress", "success", "drop", "timeout", "pose")
TARGET_SAMPLING = ("upper-half", "keep-easy")


def _default_weights() -> dict[str, float]:
    return {
        "dist": 10.0,
        "rot": 1.0,
        "progress": 0.0,
        "success": 250.0,
        "drop": 50.0,
        "timeout": 25.0,
        "pose": 0.0,
    }


@dataclass(frozen=True)
class ReorientConfig:
    """Task parameters; the defaults are the paper's (docs/tasks/reorient.md)."""

    weights: dict[str, float] = field(default_factory=_default_weights)
    """Reward term → weight; r = Σ weight·term. ``dist`` (−‖p_obj − p_target‖, m: 10 per metre,
    the seed's erratum fixed; 0 is the no-target-position ablation), ``rot`` (1/(|Δθ| +
    rot_eps)), ``progress`` (the decrease of |Δθ| since the previous step, rad; 0 in the paper,
    a labelled departure: trial R8), ``success`` (+250), ``drop`` (−50), ``timeout`` (−25),
    ``pose`` (−the mean over actuators of the squared distance of the joint targets from the
    grasp posture's, each in units of half its control range: 0 at the grasp posture, up to
    4 at the far limit; 0 in the paper, a labelled departure: MuJoCo Playground's LEAP cube
    task penalises the hand's pose the same way)."""
    rot_eps: float = 0.1
    success_tolerance: float = 0.4
    """rad; below it the target counts as reached."""
    steps_per_target: int = 160
    """l_max: control steps allowed per target before a timeout."""
    max_consecutive_successes: int = 50
    drop_height: float = 0.1
    """Drop when the object is this far (m) below its start height."""
    reset_kappa: float = 0.2
    """Reset posture q = κ·[q_min + ε(q_max − q_min)] (``reset_posture="flat"``)."""
    reset_posture: str = "flat"
    """"flat": the paper's κ rule. "grasp" (a departure from the paper, labelled): the hand
    starts curled around the cube, each actuator at :func:`grasp_fraction` of its range plus
    U(−grasp_noise, grasp_noise)·range, so that exploration starts with fingers on the cube."""
    grasp_flex: float = 0.35
    """Fraction of the flexion range of the finger joints in the grasp posture."""
    grasp_noise: float = 0.1
    """Per-actuator noise on the grasp posture, as a fraction of its range."""
    start_pos_noise: float = 0.01
    """U(−a, a) per axis on the start position (m)."""
    start_position: tuple[float, float, float] | None = None
    """Mean start position of the cube centre in the palm frame (m); None: the target position
    (the cube starts where the fingers and the thumb hold it: the paper's "above the palm")."""
    action_mode: str = "absolute"
    """"absolute" (the paper): actions in [−1, 1] are joint targets over the actuator range,
    EMA-smoothed. "relative" (a departure, labelled; Hora, LEAP Hand): ctrl ← ctrl +
    relative_step·a, clipped to the range, so that small actions keep the current grasp."""
    relative_step: float = 1.0 / 24.0
    """rad per control step at |a| = 1 (``action_mode="relative"``)."""
    relative_leak: float = 0.0
    """Leak of the relative integrator toward the grasp posture, per control step
    (``action_mode="relative"``): ctrl ← ctrl + relative_step·a − leak·(ctrl − grasp ctrl), so
    that a joint target stays away from the grasp posture only while the policy keeps pushing
    it there (at |a| = 1 at most relative_step / leak rad away). 0 (the default): a pure
    integrator. A departure, labelled: ``bench/reorient_stall.py`` shows trained policies park
    most joint targets at a limit and hold them there; the leak makes letting go the default,
    so that a finger left alone returns toward the grasp (a regrasp)."""
    relative_margin: float = 0.0
    """Bound on each joint target's distance from its joint's measured position, rad
    (``action_mode="relative"``): after the step, ctrl ← clip(ctrl, q − margin, q + margin),
    then to the control range. It bounds how hard a finger blocked by the cube squeezes
    (kp·margin) and how many steps releasing it takes (about margin / relative_step). 0 (the
    default): unbounded, the paper's. A departure, labelled: ``bench/reorient_stall.py`` shows
    trained policies drive most joint targets to a limit, far past where the cube stops the
    finger, and hold the cube by that squeeze; from there letting a finger go to regrasp takes
    as many steps as the target is deep."""
    action_ema: float = 0.3
    """ctrl ← α·target + (1 − α)·ctrl (α = 1: no smoothing); absolute actions only."""
    reset_cache_size: int = 0
    """States kept in a cache of mid-episode grasps to reset worlds from (0: off, the paper).
    Each control step up to one world in 64 that has held the cube for at least
    reset_cache_min_steps (not dropped, not ending, the cube less than half the drop height
    below its start) is recorded: joint and cube positions and velocities and the joint
    targets. Once the cache is a quarter full, each reset starts from a cached state with
    probability reset_cache_prob, with a new target drawn from its cube's orientation. A
    departure, labelled (Isaac Lab's Shadow cube discussions, OpenAI's "resets from saved
    states"): trained policies stall with their fingers parked at the limits
    (``bench/reorient_stall.py``); starting episodes in such postures makes leaving them,
    a regrasp, part of what the policy must learn. Evaluation (``dexrl eval``, shipped
    policies) always sets it to 0. The cache is not checkpointed: a resumed run refills it."""
    reset_cache_prob: float = 0.5
    reset_cache_min_steps: int = 20
    max_episode_steps: int = 8000
    """Time limit (truncation); 50 × 160 by default, so that only the task ends episodes."""
    target_max_angle: float = math.pi
    """Targets are drawn at most this far (rad) from the object's orientation; π (the default,
    the paper) draws them uniformly on SO(3). Below π a target is the current orientation turned
    about a random axis by U(max(tol + 0.05, θ/2), θ): a training curriculum, not the protocol."""
    curriculum_step: float = 0.0
    """Added to target_max_angle after each training iteration in which more than
    curriculum_threshold of the targets were reached (0: no curriculum)."""
    curriculum_threshold: float = 0.4
    curriculum_window: int = 1
    """Iterations whose targets are pooled for the curriculum's criterion (1: each iteration
    alone); the pool restarts after each widening."""
    target_sampling: str = "upper-half"
    """How a target's angle θ is drawn below target_max_angle θ_max: "upper-half" U(max(tol +
    0.05, θ_max/2), θ_max), so that the targets get harder as the curriculum widens; "keep-easy"
    U(tol + 0.05, θ_max), so that easy targets stay in the mix while it widens."""
    target_position: tuple[float, float, float] | None = None
    """Override of the DoA rule, in the palm frame (m)."""
    target_lookahead: float | None = None
    """If set (rad), the actor observes, in place of its target orientation, the point of the
    shortest rotation from the cube to the target at most this far from the cube (a
    "carrot" that moves on as the cube turns; the target itself once within it). Reward,
    success and the curriculum keep the true target, and so does the critic (in the same
    slots of its observation, so that a checkpoint trained without it loads). A
    departure, labelled: a waypoint decomposition that lets a policy which reaches near
    targets chain them toward far ones (``bench/reorient_stall.py`` shows the far ones
    stall). None: the paper's observation."""
    policy_velocities: bool = False
    """Also give the actor the cube's linear and angular velocities and the joint velocities
    (the critic always has them). A departure, labelled: the paper's actor sees positions only
    and must infer motion through its LSTM, which the `cpu` preset's MLP actor cannot; Isaac
    Lab's Shadow cube actor sees them. On a real hand the cube's would come from two successive
    pose estimates."""
    scene: ReorientSceneConfig = field(default_factory=ReorientSceneConfig)

    def __post_init__(self) -> None:
        check_finite(self)
        if not 0 < self.action_ema <= 1:
            raise ValueError(f"action_ema must be in (0, 1], got {self.action_ema}")
        if self.steps_per_target < 1 or self.max_episode_steps < 1:
            raise ValueError("steps_per_target and max_episode_steps must be >= 1")
        if not 0 < self.target_max_angle <= math.pi:
            raise ValueError(f"target_max_angle must be in (0, π], got {self.target_max_angle}")
        if self.target_lookahead is not None and not 0 < self.target_lookahead <= math.pi:
            raise ValueError(
                f"target_lookahead must be None or in (0, π] rad, got {self.target_lookahead}"
            )
        if self.target_sampling not in TARGET_SAMPLING:
            raise ValueError(
                f"target_sampling must be one of {TARGET_SAMPLING}, got {self.target_sampling!r}"
            )
        if self.reset_posture not in ("flat", "grasp"):
            raise ValueError(f"reset_posture must be 'flat' or 'grasp', got {self.reset_posture!r}")
        if self.action_mode not in ("absolute", "relative"):
            raise ValueError(
                f"action_mode must be 'absolute' or 'relative', got {self.action_mode!r}"
            )
        if not 0 <= self.grasp_flex <= 1 or not 0 <= self.grasp_noise <= 1:
            raise ValueError("grasp_flex and grasp_noise must be in [0, 1]")
        if self.relative_step <= 0:
            raise ValueError(f"relative_step must be > 0, got {self.relative_step}")
        if self.reset_cache_size < 0 or self.reset_cache_min_steps < 0:
            raise ValueError(
                f"reset_cache_size and reset_cache_min_steps must be >= 0, got "
                f"{self.reset_cache_size} and {self.reset_cache_min_steps}"
            )
        if not 0 <= self.reset_cache_prob <= 1:
            raise ValueError(f"reset_cache_prob must be in [0, 1], got {self.reset_cache_prob}")
        if not 0 <= self.relative_leak < 1:
            raise ValueError(f"relative_leak must be in [0, 1), got {self.relative_leak}")
        if not self.relative_margin >= 0:
            raise ValueError(f"relative_margin must be >= 0 (0: off), got {self.relative_margin}")
        # frozen: the checked weights, with a term left out by an older config at 0
        object.__setattr__(
            self,
            "weights",
            check_weights(self.weights, REWARD_TERMS, optional=("progress", "pose")),
        )


def target_position(hand: HandSpec, cube_size: float = 0.04) -> tuple[float, float, float]:
    """The paper's three principles, read concretely (palm frame, m).

    transverse x: DoA-weighted centroid of the finger bases, Σ DoA_f·x_f / Σ DoA_f, a palm DoA
    counted at the palm centre (x = 0) and wrist DoA ignored;
    longitudinal y: over the distal palm, the cube's distal face a quarter side past the mean
    knuckle line of the four long fingers (y = knuckles − cube/4, 0.034 m on the Shadow
    geometry), where the curled fingers and the opposed thumb reach it together; the former
    reading, one side short of the knuckles, put it at the palm centre (y ≈ 0.004 m) where no
    finger touches it under random actions;
    height z: a quarter side above resting on the palm (0.75·cube = 0.03 m), inside the grasp.
    See docs/tasks/reorient.md (measured contacts per hand).
    """
    num = den = 0.0
    for finger, doa in hand.doa_per_finger.items():
        if finger == PALM:
            num, den = num + 0.0, den + doa
        elif finger in hand.finger_bases:
            num += doa * hand.finger_bases[finger][0]
            den += doa
    x = num / den if den else 0.0
    long_fingers = [hand.finger_bases[f][1] for f in hand.finger_bases if f != "thumb"]
    y = (float(np.mean(long_fingers)) if long_fingers else 0.0) - 0.25 * cube_size
    z = 0.75 * cube_size
    return (float(x), float(y), float(z))


def grasp_fraction(actuator: str) -> float | None:
    """Where an actuator sits in the grasp posture, as a fraction of its range: spread
    (J4, LFJ5) centred, thumb rotated towards the fingers and opposed; None for flexion joints
    (``ReorientConfig.grasp_flex``). Names are Shadow's (a leading ``A_`` / ``rh_A_`` ignored)."""
    j = actuator.split("A_")[-1].upper()
    fixed = {"THJ5": 0.75, "THJ4": 0.9, "THJ3": 0.5, "THJ2": 0.5, "THJ1": 0.5, "LFJ5": 0.3}
    if j in fixed:
        return fixed[j]
    if j.endswith("J4") or j.endswith("J0"):
        return 0.5
    return None


# Named task configs. "paper" is the seed's setting (with its errata fixed). "cpu" is the recipe
# for a laptop CPU's budget, every departure from the paper labelled (docs/tasks/reorient.md,
# trials in docs/tasks/reorient-trials.md):
# - a target curriculum: targets near the cube's orientation first (≤ 0.8 rad), widened by
#   0.1 rad whenever more than 30 % of the targets of an iteration were reached; evaluation
#   always uses the paper's uniform SO(3) targets;
# - relative joint targets from a grasp posture around the cube (trial T1 against T2: on
#   targets ≤ 0.8 rad, 0.64 consecutive successes against random's 0.31 after 2.1 M steps,
#   where absolute targets + EMA gave 0.31 against 0.30), 1/12 rad per step at |a| = 1 (trial
#   R15 against R12's 1/24: the curriculum at 1.9–2.0 rad by 4.5–5.6 M steps against 1.6);
# - 20 Hz control with 5 physics steps of 10 ms (the seed's own 8 s / 160 steps);
# - a progress term, 100 per radian turned toward the target (trial R9 against R3: on targets
#   ≤ 0.8 rad 1.49 targets per episode after 15.1 M steps, where R3 had 1.28 after 19.6 M;
#   level on the protocol, 0.073 against 0.070);
# - with rsl-ppo, :data:`LEARNER_PRESETS`' changes to its ``cpu`` preset.
# Together they are trial R15's recipe, the shipped policy's first 38.3 M steps (then forked
# with ``entropy_coef=0.005``, trial R22, and at 58.5 M with 0.002, trial R23: 1.88 on the
# protocol at 91.4 M steps; random 0.020).
PRESETS: dict[str, ReorientConfig] = {
    "paper": ReorientConfig(),
    "cpu": ReorientConfig(
        weights={**_default_weights(), "progress": 100.0},
        target_max_angle=0.8,
        curriculum_step=0.1,
        curriculum_threshold=0.3,
        reset_posture="grasp",
        action_mode="relative",
        relative_step=1.0 / 12.0,
        scene=ReorientSceneConfig(control_hz=20.0, substeps=5),
    ),
}

# This task's changes to its learners' presets of the same name (``dexrl.registry``): for
# rsl-ppo's ``cpu`` preset an MLP actor in place of the LSTM (trial R3 against R4: level or
# ahead at equal steps, 1.3× the env-steps/s) and more exploration noise at the start,
# init_std 0.8 in place of 0.5 (trial R12 against R9: ahead at equal steps throughout).
LEARNER_PRESETS: dict[str, dict[str, dict]] = {
    "rsl-ppo": {"cpu": {"rnn_type": "none", "init_std": 0.8}},
}
