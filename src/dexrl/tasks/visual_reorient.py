"""Visual Dexterity's task: a downward-facing hand reorients many objects to SO(3) targets
(docs/tasks/visual-dexterity.md).

:class:`VisualReorientTask` is the privileged level the teacher learns on (the observation
``policy`` is the full state), on the task contract of docs/architecture.md §3. What it adds to
that contract:

- **per-world objects and randomisation**: at each reset a world draws a shape of its split and
  its physical parameters, written as per-world model fields (``sim.model_field``): the object's
  geoms (mesh, frame, bounds, contact flags, friction), mass and inertia, the hand's position
  gains and joint damping, and gravity;
- **external forces** (:meth:`VisualReorientTask.xfrc`): with probability ``force_prob`` per
  control step a world's object gets a random force of ``force_scale``·m N (about 1.5 × its
  weight), decaying by ``force_decay``^(dt / 0.08 s) per step (the reference code's);
- the teacher's reward terms c1…c7 of the paper, each weighted and logged on its own;
- a ``done`` action (``done_action=True``): one more action whose sign declares the episode
  done, as the student does (the paper's evaluation counts success when the policy says done).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np
import torch

from dexrl.models import dclaw
from dexrl.models import objects as objects_mod
from dexrl.models.hands import HandSpec
from dexrl.models.visual_scene import (
    OBJECT_BODY,
    OBJECT_PREFIX,
    SUPPORT_BODY,
    TARGET_BODY,
    VisualSceneConfig,
    object_variants,
    visual_scene,
)
from dexrl.tasks.base import Reset, StepResult, check_finite, check_weights, end_reasons
from dexrl.tasks.curriculum import TargetCurriculum
from dexrl.tasks.rotations import (
    quat_angle,
    quat_conj,
    quat_mul,
    quat_rotate,
    random_quat,
    yaw_quat,
)

REWARD_TERMS = (
    "success", "rot", "progress", "fingertip", "energy", "pushed", "table", "tip_height", "drop"
)  # fmt: skip
OBJECT_SPLITS = ("train", "held-out", "symmetric", "all")
OBS_MODES = ("state", "synthetic-points", "depth-points")


def _default_weights() -> dict[str, float]:
    return {"success": 250.0, "rot": 1.0, "progress": 0.0, "fingertip": 20.0, "energy": 0.003,
            "pushed": 2.0, "table": 0.0, "tip_height": 0.5, "drop": 50.0}  # fmt: skip


@dataclass(frozen=True)
class Randomization:
    """Domain randomisation, per world at each reset (the reference code's ranges)."""

    enabled: bool = True
    friction: tuple[float, float] = (0.3, 2.0)
    """× the object's nominal sliding friction."""
    mass: tuple[float, float] = (0.3, 1.8)
    """× the object's nominal mass (and inertia)."""
    kp: tuple[float, float] = (0.8, 1.2)
    """× each actuator's position gain."""
    damping: tuple[float, float] = (0.8, 1.2)
    """× each joint's damping."""
    gravity_noise: float = 0.3
    """Std (m/s²) of a per-world offset added to each gravity component."""
    obs_noise: float = 0.005
    """Std of Gaussian noise on the observed joint positions (rad) and object position (m)."""
    action_noise: float = 0.02
    """Std of Gaussian noise added to each action (before clipping to [−1, 1])."""
    force_prob: float = 0.2
    """Probability per control step that a new random force is applied to the object."""
    force_scale: float = 15.0
    """Force magnitude = force_scale · m (N): 1.5 × the object's weight."""
    force_decay: float = 0.99
    """The force decays by force_decay^(dt / 0.08 s) per control step."""

    def __post_init__(self) -> None:
        for name in ("friction", "mass", "kp", "damping"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"randomization.{name} must be (lo, hi) with 0 < lo <= hi")
        for name in ("gravity_noise", "obs_noise", "action_noise", "force_scale"):
            if getattr(self, name) < 0:
                raise ValueError(f"randomization.{name} must be >= 0")
        if not 0 <= self.force_prob <= 1 or not 0 < self.force_decay <= 1:
            raise ValueError("force_prob must be in [0, 1] and force_decay in (0, 1]")


@dataclass(frozen=True)
class VisualReorientConfig:
    """Task parameters (docs/tasks/visual-dexterity.md)."""

    objects: str = "train"
    """Which shapes the worlds draw from: "train", "held-out", "symmetric" or "all"."""
    obs: str = "state"
    """Observation mode: "state" (the teacher's privileged state), "synthetic-points" (the
    student's stage 1: the groups ``points`` and ``student`` as well) or "depth-points" (stage
    2: ``points`` from the rendered depth camera, the hand's forward kinematics and the goal;
    rendering is one world at a time, :class:`~dexrl.tasks.visual_points.DepthClouds`)."""
    depth_width: int = 80
    """depth-points: image width (px); the height is 3/4 of it."""
    depth_points: int = 256
    """depth-points: points drawn from the camera's valid pixels."""
    depth_noise: float = 0.002
    """depth-points: std (m) of Gaussian depth noise."""
    depth_dropout: float = 0.1
    """depth-points: share of valid pixels dropped at random."""
    depth_segment: bool = False
    """depth-points: keep only the camera points off every geom the robot knows (the table,
    the support, the hand posed by forward kinematics): the object as the camera sees it.
    False (the paper's input) keeps table, hand and object alike."""
    depth_segment_margin: float = 0.008
    """depth-points with ``depth_segment``: a point this close (m) to a known geom is that
    geom's: 4σ of ``depth_noise``, so that noise lifts few table points off the table (at
    2σ, 4 mm, about as many survived as the object's own pixels)."""
    depth_fit: bool = False
    """depth-points with ``depth_segment``: register the camera's object points to the
    object's shape (known: the goal cloud is it), point to face, from many starting
    rotations and the last step's fit (:class:`~dexrl.tasks.shape_fit.ShapeFit`), and give
    the student the shape's ``points_object`` points at the fitted pose in place of the
    camera's: the stage-1 layout (hand, object, goal), so that a stage-1 student acts on it
    unchanged and is fine-tuned on the fit's errors. A labelled departure: the paper's
    network reads the camera's cloud itself."""
    depth_fit_starts: int = 32
    """depth_fit: starting rotations per world and step (a quarter near the last fit)."""
    depth_fit_rounds: int = 2
    """depth_fit: rounds of keeping the best eighth and turning it by smaller rotations."""
    points_hand: int = 128
    """synthetic-points: points sampled on the hand's geoms."""
    points_object: int = 128
    """synthetic-points: points on the object, and as many on the goal (the object in the
    target orientation)."""
    points_noise: float = 0.002
    """synthetic-points: std (m) of Gaussian noise on every point."""
    weights: dict[str, float] = field(default_factory=_default_weights)
    """Reward term → weight (magnitudes; terms carry their sign), the paper's c1…c7:
    ``success`` c1 (+1 on reaching a target), ``rot`` c2 (1/(|Δθ| + rot_eps)), ``progress`` (not
    the paper's, 0 by default: the decrease of |Δθ| since the previous step, rad), ``fingertip``
    c3 (−Σ‖p_tip − p_obj‖², m²), ``energy`` c4 (−|q̇|ᵀ|τ|, W), ``pushed`` c5 (−1 while the
    object is beyond ``push_radius`` of the centre), ``table`` c6 (−1 while the object touches
    the table; the seed gives no sign, 0 by default), ``tip_height`` c7 (−Σ_i 1(tip_i above
    the object's centre + tip_height_margin): the penultimate joint used instead of the
    fingertip), and ``drop`` (−1 on a drop)."""
    rot_eps: float = 0.1
    target_max_angle: float = math.pi
    """Targets are drawn at most this far (rad) from the object's orientation; π (the default,
    the paper) draws them uniformly on SO(3). Below π a target is the current orientation turned
    about a random axis by U(max(tol + 0.05, θ/2), θ): a training curriculum, as the
    reorientation task's; evaluation always uses π."""
    curriculum_step: float = 0.0
    """Added to target_max_angle after each training iteration in which more than
    curriculum_threshold of the targets were reached (0: no curriculum)."""
    curriculum_threshold: float = 0.3
    curriculum_window: int = 1
    """Iterations whose targets are pooled for the curriculum's criterion (1: each iteration
    alone); the pool restarts after each widening."""
    success_tolerance: float = 0.4
    """rad; the paper's success: orientation error below 0.4 rad."""
    steps_per_target: int = 120
    """Control steps allowed per target (10 s at 12 Hz) before a timeout ends the episode."""
    max_episode_steps: int = 600
    """Time limit (truncation), 50 s at 12 Hz."""
    push_radius: float = 0.06
    """m from the hand's axis beyond which ``pushed`` costs."""
    drop_radius: float = 0.12
    """m from the hand's axis beyond which the object counts as dropped."""
    drop_height: float = 0.05
    """air: dropped when the object falls this far (m) below its start height."""
    tip_height_margin: float = 0.0
    action_scale: float = 0.29
    """Largest joint-target change per control step (rad) at |a| = 1 (the reference code's
    Δq ≤ ~0.29 rad)."""
    action_ema: float = 0.8
    """ctrl ← α·target + (1 − α)·ctrl (the reference code's α = 0.8)."""
    reset_posture: tuple[float, float, float] = (0.0, -0.35, 0.5)
    """[abduction, proximal, distal] of every finger at reset (rad): the fingers open around
    the object."""
    reset_noise: float = 0.1
    """U(−a, a) rad per joint on the reset posture."""
    start_orientation: str = "stable"
    """"stable": the object starts resting on one of its stable faces (trimesh's stable poses
    of its convex hull, drawn by their probability) turned by a uniform yaw, so that it does
    not tip over in its first steps; "uniform": a uniform random orientation, dropped onto the
    table or the support."""
    start_pos_noise: float = 0.01
    """U(−a, a) m on the object's start x and y."""
    air_reset_posture: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """air: the reset posture: the fingers hang straight, their tips (5 cm from the axis,
    2 cm up) around the object's equator, so that a small flexion grips it."""
    air_start_height: float = 0.03
    """air: the object's start height (m) on the support, between the fingertips."""
    support_steps: int = 12
    """air: control steps after which the support is withdrawn (1 s at 12 Hz)."""
    air_hold_speed: float = 0.3
    """air: a target counts as reached (reward, new target, success) only once the support
    is withdrawn and the object moves slower than this (m/s), so that an object tumbling
    through its target as it falls (0.8 m/s one control step after it leaves the fingers),
    or turned on the support, is not a success. 0: no speed rule."""
    air_hold_tips: int = 0
    """air: with the rule above, also at least this many fingertips touching the object
    (0: any hold, a cradle of finger links too)."""
    success_hold_steps: int = 1
    """Without ``done_action`` (the teacher's training and evaluation): a target counts as
    reached (reward, new target, success) only after the object has been within the
    tolerance for this many consecutive control steps (after the air rules above). 1: at
    once, as the paper. Students pass through their targets in about 3 steps, too few for
    their done head (trial S17); one distilled from a teacher trained with 3 (V6) stayed 9.6
    (S19). A student's declared done is judged by the bare tolerance, as the paper's."""
    target_pos: tuple[float, float, float] = (0.16, 0.0, 0.06)
    """Where the target marker is drawn (m, world; visual only)."""
    done_action: bool = False
    """One more action: a value > 0 declares the episode done (terminated, FINISHED). Adds the
    observation group ``aux``: tol − orientation error (rad), privileged, the label of a
    student's done head (rsl-distill ``done_label``)."""
    done_hold: bool = False
    """With ``done_action``: on the control step the policy declares done, its joint targets
    are not moved (the hand holds where it is, ``ctrl`` unchanged) while the step that judges
    the declaration runs, as a real hand stops when its policy says done. Off (the default,
    as every trial before it): that step also applies the declaring action's joint targets,
    so an object the policy is still turning moves on before the declaration is judged. The
    done head's label is the error of the state the policy observed, and the students pass
    through their targets in 2–3 control steps (trial S20), so that one more step's turn can
    carry the object out of the tolerance. Measured gain: 0 to +0.02 (trial S14-hold)."""
    randomization: Randomization = field(default_factory=Randomization)
    scene: VisualSceneConfig = field(default_factory=VisualSceneConfig)

    def __post_init__(self) -> None:
        check_finite(self)
        if self.start_orientation not in ("stable", "uniform"):
            raise ValueError(
                f"start_orientation must be 'stable' or 'uniform', got {self.start_orientation!r}"
            )
        if self.objects not in OBJECT_SPLITS:
            raise ValueError(f"objects must be one of {OBJECT_SPLITS}, got {self.objects!r}")
        if self.obs not in OBS_MODES:
            raise ValueError(f"obs must be one of {OBS_MODES}, got {self.obs!r}")
        # frozen: the checked weights, with a term left out by an older config at 0
        object.__setattr__(
            self, "weights", check_weights(self.weights, REWARD_TERMS, optional=("progress",))
        )
        if self.steps_per_target < 1 or self.max_episode_steps < 1:
            raise ValueError(
                "steps_per_target and max_episode_steps must be >= 1, got "
                f"{self.steps_per_target} and {self.max_episode_steps}"
            )
        if self.support_steps < 0 or self.air_hold_tips < 0 or not self.air_hold_speed >= 0:
            raise ValueError(
                "support_steps, air_hold_tips and air_hold_speed must be >= 0, got "
                f"{self.support_steps}, {self.air_hold_tips} and {self.air_hold_speed}"
            )
        if self.success_hold_steps < 1:
            raise ValueError(f"success_hold_steps must be >= 1, got {self.success_hold_steps}")
        if self.done_hold and not self.done_action:
            raise ValueError("done_hold=True needs done_action=True (it holds the hand on the "
                             "step the policy declares done)")  # fmt: skip
        if not 0 < self.action_ema <= 1 or self.action_scale <= 0:
            raise ValueError("action_ema must be in (0, 1] and action_scale > 0")
        if self.depth_width < 8 or self.depth_points < 1 or not 0 <= self.depth_dropout < 1:
            raise ValueError("depth_width must be >= 8, depth_points >= 1, depth_dropout in [0, 1)")
        if self.depth_segment_margin < 0:
            raise ValueError(f"depth_segment_margin must be >= 0, got {self.depth_segment_margin}")
        if self.depth_fit and not (self.obs == "depth-points" and self.depth_segment):
            raise ValueError(f"depth_fit=True registers the camera's object points: it needs "
                             f"obs='depth-points' and depth_segment=True, got obs={self.obs!r}, "
                             f"depth_segment={self.depth_segment}")  # fmt: skip
        if self.depth_fit_starts < 8 or self.depth_fit_rounds < 0:
            raise ValueError(f"depth_fit_starts must be >= 8 and depth_fit_rounds >= 0, got "
                             f"{self.depth_fit_starts} and {self.depth_fit_rounds}")  # fmt: skip
        if self.points_hand < 1 or self.points_object < 1 or self.points_noise < 0:
            raise ValueError("points_hand and points_object must be >= 1, points_noise >= 0")
        if not 0 < self.target_max_angle <= math.pi or self.curriculum_step < 0:
            raise ValueError("target_max_angle must be in (0, π] and curriculum_step >= 0")
        if not 0 < self.push_radius < self.drop_radius:
            raise ValueError("need 0 < push_radius < drop_radius")


PRESETS: dict[str, VisualReorientConfig] = {
    "paper": VisualReorientConfig(scene=VisualSceneConfig(object_scales=(0.95, 1.0, 1.05))),
    # what a teacher learns first on a CPU: no randomisation or forces, the reorientation
    # task's target curriculum (targets ≤ 0.8 rad first, +0.1 rad whenever more than 30 % of
    # an iteration's targets were reached; evaluation uses uniform SO(3) targets), and lighter
    # contact penalties (tip_height 0.1, pushed 0.5: trial V5 against V2, whose heavier ones
    # paid the policy for keeping its fingers off the object)
    "cpu": VisualReorientConfig(
        randomization=Randomization(enabled=False),
        target_max_angle=0.8,
        curriculum_step=0.1,
        weights={**_default_weights(), "tip_height": 0.1, "pushed": 0.5},
    ),
}


POSE_LABEL_SCALE = 0.05
"""Metres per unit of the object's position in :func:`pose_label`."""


def pose_label(obj_pos: torch.Tensor, rel_quat: torch.Tensor) -> torch.Tensor:
    """[N, 9]: the object's position (world, in units of 5 cm) and the first two columns of
    the rotation matrix of its orientation relative to the target's (the 6-D representation
    of Zhou et al., 2019, continuous over SO(3), unlike a quaternion's sign). Both are what a
    point network can read from the object's cloud against the goal's, whatever the shape's
    own frame: the label of a student's auxiliary pose head."""
    ex = torch.tensor([1.0, 0.0, 0.0], device=rel_quat.device).expand(len(rel_quat), 3)
    ey = torch.tensor([0.0, 1.0, 0.0], device=rel_quat.device).expand(len(rel_quat), 3)
    cols = (quat_rotate(rel_quat, ex), quat_rotate(rel_quat, ey))
    return torch.cat((obj_pos / POSE_LABEL_SCALE, *cols), -1)


@dataclass
class VisualState:
    joint_pos: torch.Tensor
    joint_vel: torch.Tensor
    obj_pos: torch.Tensor
    obj_quat: torch.Tensor
    obj_linvel: torch.Tensor
    obj_angvel: torch.Tensor
    tip_pos: torch.Tensor
    """[N, F, 3] fingertip centres (world)."""
    tip_touch: torch.Tensor
    """[N, F] 1 where a fingertip touches the object."""
    on_table: torch.Tensor
    """[N] 1 where the object touches the table (0 in the air)."""
    body_pos: torch.Tensor | None = None
    """[N, nbody, 3] body positions (synthetic-points only)."""
    body_quat: torch.Tensor | None = None


class VisualReorientTask(TargetCurriculum):
    """See the module doc string."""

    @staticmethod
    def scene(hand: HandSpec, cfg: VisualReorientConfig) -> mujoco.MjSpec:
        return visual_scene(hand, cfg.scene)

    def __init__(self, hand: HandSpec, sim, num_envs: int, cfg: VisualReorientConfig | None = None,
                 device="cpu") -> None:  # fmt: skip
        self.cfg = cfg = cfg or VisualReorientConfig()
        if set(hand.joints) != set(dclaw.joint_names(len(hand.fingers))):
            raise ValueError(
                f"visual-reorient needs a D'Claw-like hand (three-finger or four-finger); hand "
                f"{hand.name!r} has joints {list(hand.joints)[:4]}…"
            )
        self.hand, self.sim, self.num_envs = hand, sim, num_envs
        self.device = dev = torch.device(device)
        model = sim.model
        obj = mujoco.mjtObj

        def ids(kind, names):
            return torch.as_tensor([sim.name2id(kind, n) for n in names], device=dev)

        jid = ids(obj.mjOBJ_JOINT, hand.joints)
        self.joint_qadr = torch.as_tensor(model.jnt_qposadr[jid.cpu()], device=dev)
        self.joint_dadr = torch.as_tensor(model.jnt_dofadr[jid.cpu()], device=dev)
        self.joint_lo = torch.as_tensor(model.jnt_range[jid.cpu(), 0], dtype=torch.float32,
                                        device=dev)  # fmt: skip
        self.joint_hi = torch.as_tensor(model.jnt_range[jid.cpu(), 1], dtype=torch.float32,
                                        device=dev)  # fmt: skip
        self.act_ids = ids(obj.mjOBJ_ACTUATOR, hand.actuators)
        if not torch.equal(self.act_ids.cpu(), torch.arange(model.nu)):
            raise ValueError("the hand's actuators must be the model's, in order")
        self.ctrl_lo = torch.as_tensor(model.actuator_ctrlrange[:, 0], dtype=torch.float32,
                                       device=dev)  # fmt: skip
        self.ctrl_hi = torch.as_tensor(model.actuator_ctrlrange[:, 1], dtype=torch.float32,
                                       device=dev)  # fmt: skip
        self.kp0 = torch.as_tensor(model.actuator_gainprm[:, 0], dtype=torch.float32, device=dev)
        self.effort = torch.as_tensor(model.actuator_forcerange[:, 1], dtype=torch.float32,
                                      device=dev)  # fmt: skip
        act_dof = model.jnt_dofadr[model.actuator_trnid[:, 0]]
        self.damp_dofs_np = np.asarray(act_dof)
        self.damping0 = torch.as_tensor(model.dof_damping[act_dof], dtype=torch.float32,
                                        device=dev)  # fmt: skip
        body = sim.name2id(obj.mjOBJ_BODY, OBJECT_BODY)
        ja = model.body_jntadr[body]
        self.obj_qadr, self.obj_dadr = int(model.jnt_qposadr[ja]), int(model.jnt_dofadr[ja])
        self.target_mocap = int(model.body_mocapid[sim.name2id(obj.mjOBJ_BODY, TARGET_BODY)])
        self.air = cfg.scene.setting == "air"
        if self.air:
            sb = sim.name2id(obj.mjOBJ_BODY, SUPPORT_BODY)
            self.support_mocap = int(model.body_mocapid[sb])
        self.tip_sites = ids(obj.mjOBJ_SITE, [hand.fingertips[f] for f in hand.fingers])
        self.num_fingers = len(hand.fingers)
        adr = model.sensor_adr

        def sensor(name):
            return int(adr[sim.name2id(obj.mjOBJ_SENSOR, name)])

        self.touch_adr = torch.as_tensor([sensor(f"{f}_touch") for f in hand.fingers],
                                         device=dev)  # fmt: skip
        self.table_adr = None if self.air else sensor("object_table")
        # the object set: all shapes are in the model; the split picks which a world draws
        shapes = objects_mod.objects("all", seed=cfg.scene.object_seed)
        pick = objects_mod.objects(cfg.objects, seed=cfg.scene.object_seed)
        names = {s.name for s in pick}
        self.split_ids = torch.as_tensor(
            [i for i, s in enumerate(shapes) if s.name in names], device=dev
        )
        prefix = OBJECT_PREFIX
        # the model fields come per variant (a shape at one scale); the rest is per shape and
        # scaled per world (self.scale)
        variants = object_variants(cfg.scene)
        mesh_ids = objects_mod.find_mesh_ids(model, variants, prefix)
        self.table_np = objects_mod.shape_table(variants, mesh_ids, prefix=prefix, model=model)
        scales = list(cfg.scene.object_scales)
        self.scales = torch.tensor(scales, dtype=torch.float32, device=dev)
        self.nominal_scale = min(range(len(scales)), key=lambda k: abs(scales[k] - 1.0))
        slots = [objects_mod.slot_name(prefix, k) for k in range(objects_mod.MAX_PARTS)]
        self.obj_body, self.obj_geoms_np = objects_mod.check_slots(model, OBJECT_BODY, slots)
        # every shape's vertices (object frame = body frame), padded by repeating the first:
        # the lowest point of a rotated shape places it on the table or the support
        verts = [np.asarray(s.vertices, dtype=np.float32) for s in shapes]
        vmax = max(len(v) for v in verts)
        pad = [np.concatenate((v, np.repeat(v[:1], vmax - len(v), 0))) for v in verts]
        self.shape_verts = torch.as_tensor(np.stack(pad), device=dev)
        quats, probs = objects_mod.stable_table(cfg.scene.object_seed)
        self.stable_quat = torch.as_tensor(quats, dtype=torch.float32, device=dev)
        self.stable_prob = torch.as_tensor(probs, dtype=torch.float32, device=dev)
        self.shape_extent = torch.as_tensor(np.stack([s.extent for s in shapes]),
                                            dtype=torch.float32, device=dev)  # fmt: skip
        self.target_geoms_np = np.array(
            [sim.name2id(obj.mjOBJ_GEOM, f"target_g{i}") for i in range(objects_mod.MAX_PARTS)]
        )
        self.target_pos = torch.tensor(cfg.target_pos, dtype=torch.float32, device=dev)
        self.num_actions = model.nu + (1 if cfg.done_action else 0)
        self.substeps = cfg.scene.substeps
        self.control_dt = model.opt.timestep * cfg.scene.substeps
        self.max_episode_steps = cfg.max_episode_steps
        self.weights = dict(cfg.weights)
        self.target_max_angle = float(cfg.target_max_angle)
        self.gravity0 = torch.as_tensor(model.opt.gravity, dtype=torch.float32, device=dev)
        n = num_envs
        z = torch.zeros
        self.shape = z(n, dtype=torch.long, device=dev)
        self.scale = torch.ones(n, device=dev)
        """[N] the object's scale in each world (``cfg.scene.object_scales``)."""
        self.variant = z(n, dtype=torch.long, device=dev)
        """[N] the row of ``table_np`` each world shows (shape × scales + scale index)."""
        self.mass = z(n, device=dev)
        self.friction = z(n, device=dev)
        self.kp = self.kp0.expand(n, -1).clone()
        self.target_quat = z((n, 4), device=dev)
        self.target_quat[:, 0] = 1
        self.prev_angle = z(n, device=dev)
        self.start_z = z(n, device=dev)
        self.lowest = z(n, device=dev)
        self.steps_on_target = z(n, dtype=torch.long, device=dev)
        self.steps_within = z(n, dtype=torch.long, device=dev)  # consecutive, within tol
        self.episode_steps = z(n, dtype=torch.long, device=dev)
        self.consecutive_successes = z(n, dtype=torch.long, device=dev)
        self.target = z((n, model.nu), device=dev)
        self.ctrl = z((n, model.nu), device=dev)
        self.last_action = z((n, self.num_actions), device=dev)
        self.declared = z(n, dtype=torch.bool, device=dev)
        self.force = z((n, 6), device=dev)
        self._gen: torch.Generator | None = None
        # the depth pipeline draws on the host (rendering is there): its own seeded generator
        self._cpu_gen = torch.Generator().manual_seed(int(cfg.scene.object_seed) + 7919)
        self.clouds = None
        self.depth = None
        if cfg.obs in ("synthetic-points", "depth-points"):
            from dexrl.models.visual_scene import palm_quat
            from dexrl.tasks.visual_points import SyntheticClouds

            root = int(model.body_rootid[sim.name2id(obj.mjOBJ_BODY, "claw_base")])
            self.clouds = SyntheticClouds(
                model, root, shapes, (0.0, 0.0, cfg.scene.hand_height), palm_quat(),
                n_hand=cfg.points_hand, n_object=cfg.points_object, noise=cfg.points_noise,
                seed=cfg.scene.object_seed, device=dev,
            )  # fmt: skip
        if cfg.obs == "depth-points":
            from dexrl.models.visual_scene import CAMERA
            from dexrl.tasks.visual_points import DepthClouds

            self.depth = DepthClouds(
                model, CAMERA, width=cfg.depth_width, height=cfg.depth_width * 3 // 4,
                n_camera=cfg.depth_points, depth_noise=cfg.depth_noise,
                dropout=cfg.depth_dropout, segment=cfg.depth_segment,
                segment_margin=cfg.depth_segment_margin,
                object_body=sim.name2id(obj.mjOBJ_BODY, OBJECT_BODY),
            )  # fmt: skip
        self.fit = None
        if cfg.depth_fit:
            from dexrl.tasks.shape_fit import ShapeFit

            self.fit = ShapeFit(shapes, starts=cfg.depth_fit_starts, rounds=cfg.depth_fit_rounds,
                                seed=int(cfg.scene.object_seed) + 104729, device=dev)  # fmt: skip
            # the last step's fit per world (rotation, translation, whether there is one)
            self.fit_prev = (torch.eye(3, device=dev).repeat(n, 1, 1), z((n, 3), device=dev),
                             z(n, dtype=torch.bool, device=dev))  # fmt: skip
        self.randomized = cfg.randomization.enabled

    def close(self) -> None:
        """Release the depth camera's renderer (``BatchEnv.close`` calls it)."""
        if self.depth is not None:
            self.depth.close()
            self.depth = None

    # ---------------------------------------------------------------------------- model fields
    def _write_world_fields(self, ids: torch.Tensor, generator: torch.Generator) -> None:
        """Shape and randomised parameters of rows ``ids`` → per-world model fields, then
        ``set_const`` on those rows (the masses feed derived constants)."""
        rz, dev = self.cfg.randomization, self.device
        n = ids.numel()

        def u(lo_hi, *shape):
            if not self.randomized:
                return torch.ones(shape or (n,), device=dev)
            lo, hi = lo_hi
            return lo + (hi - lo) * torch.rand(shape or (n,), generator=generator, device=dev)

        pick = torch.randint(0, self.split_ids.numel(), (n,), generator=generator, device=dev)
        shape = self.split_ids[pick]
        self.shape[ids] = shape
        k = len(self.scales)
        if self.randomized and k > 1:
            which = torch.randint(0, k, (n,), generator=generator, device=dev)
        else:
            which = torch.full((n,), self.nominal_scale, dtype=torch.long, device=dev)
        self.scale[ids] = self.scales[which]
        self.variant[ids] = shape * k + which
        rows, sh = ids.cpu().numpy(), self.variant[ids].cpu().numpy()
        t = self.table_np

        def field(name):
            return self.sim.model_field(name).numpy()

        def randomise() -> None:
            """Over the shape's nominal values just written: friction, mass (inertia scaled
            with it), gains, damping, gravity; and the target marker shows the same shape."""
            sel = np.ix_(rows, self.target_geoms_np)
            for name in ("geom_dataid", "geom_pos", "geom_quat", "geom_size"):
                field(name)[sel] = t[name][sh]
            field("geom_rgba")[sel] = [0.2, 0.85, 0.3, 0.35]
            field("geom_rgba")[sel + (slice(3, 4),)] = 0.35 * t["geom_used"][sh][..., None]
            fr = torch.as_tensor(t["friction"][sh], device=dev, dtype=torch.float32)
            fr = fr * u(rz.friction)
            self.friction[ids] = fr
            field("geom_friction")[np.ix_(rows, self.obj_geoms_np) + (0,)] = (
                fr.cpu().numpy()[:, None])  # fmt: skip
            m = u(rz.mass).cpu().numpy()
            b = self.obj_body
            field("body_mass")[rows, b] = t["body_mass"][sh] * m
            field("body_inertia")[rows, b] = t["body_inertia"][sh] * m[:, None]
            self.mass[ids] = torch.as_tensor(t["body_mass"][sh] * m, dtype=torch.float32,
                                             device=dev)  # fmt: skip
            kp = self.kp0 * u(rz.kp, n, self.kp0.numel())
            self.kp[ids] = kp
            field("actuator_gainprm")[rows, :, 0] = kp.cpu().numpy()
            field("actuator_biasprm")[rows, :, 1] = -kp.cpu().numpy()
            d = self.damping0 * u(rz.damping, n, self.damping0.numel())
            field("dof_damping")[np.ix_(rows, self.damp_dofs_np)] = d.cpu().numpy()
            grav = self.gravity0.expand(n, 3)
            if self.randomized and rz.gravity_noise > 0:
                grav = grav + rz.gravity_noise * torch.randn((n, 3), generator=generator,
                                                             device=dev)  # fmt: skip
            field("opt.gravity")[rows] = grav.cpu().numpy()

        objects_mod.swap_shapes(field, lambda r: self.sim.set_const(torch.as_tensor(r)), t, rows,
                                sh, self.obj_body, self.obj_geoms_np,
                                before_set_const=randomise)  # fmt: skip

    # ---------------------------------------------------------------------------- reading
    def read(self, sim) -> VisualState:
        q = sim.qpos.to(torch.float32, copy=True)
        v = sim.qvel.to(torch.float32, copy=True)
        o, d = self.obj_qadr, self.obj_dadr
        sd = sim.sensordata.float()
        on_table = (sd[:, self.table_adr] > 0).float() if self.table_adr is not None else (
            torch.zeros(q.shape[0], device=self.device))  # fmt: skip
        return VisualState(
            joint_pos=q[:, self.joint_qadr],
            joint_vel=v[:, self.joint_dadr],
            obj_pos=q[:, o : o + 3],
            obj_quat=q[:, o + 3 : o + 7],
            obj_linvel=v[:, d : d + 3],
            obj_angvel=v[:, d + 3 : d + 6],
            tip_pos=sim.site_xpos.float()[:, self.tip_sites],
            tip_touch=(sd[:, self.touch_adr] > 0).float(),
            on_table=on_table,
            body_pos=sim.xpos.float() if self.clouds is not None else None,
            body_quat=sim.xquat.float() if self.clouds is not None else None,
        )

    def info(self, st: VisualState) -> dict[str, torch.Tensor]:
        """Gymnasium ``info``: object and target poses (world, wxyz), success, declared done,
        and the index of the object's shape (``objects.objects("all")`` order)."""
        angle = quat_angle(st.obj_quat, self.target_quat)
        return {
            "object_pos": st.obj_pos,
            "object_quat": st.obj_quat,
            "target_quat": self.target_quat,
            "success": angle < self.cfg.success_tolerance,
            "declared_done": self.declared,
            "object_id": self.shape,
        }

    def mocap(self) -> dict[int, tuple[torch.Tensor, torch.Tensor]]:
        out = {self.target_mocap: (self.target_pos.expand(self.num_envs, 3), self.target_quat)}
        if self.air:
            pos = torch.zeros((self.num_envs, 3), device=self.device)
            top = self.cfg.air_start_height + self.lowest
            pos[:, 2] = torch.where(self.episode_steps < self.cfg.support_steps, top, -1.0)
            quat = torch.zeros((self.num_envs, 4), device=self.device)
            quat[:, 0] = 1
            out[self.support_mocap] = (pos, quat)
        return out

    def xfrc(self) -> dict[int, torch.Tensor]:
        """The external force on the object [N, 6] (world frame), applied during the next
        control step (randomisation only)."""
        rz = self.cfg.randomization
        if not self.randomized or rz.force_prob == 0 or rz.force_scale == 0:
            return {}
        gen = self._gen
        n, dev = self.num_envs, self.device
        self.force *= rz.force_decay ** (self.control_dt / 0.08)
        new = torch.rand(n, generator=gen, device=dev) < rz.force_prob
        if bool(new.any()):
            d = torch.randn((n, 3), generator=gen, device=dev)
            d = d / d.norm(dim=-1, keepdim=True).clamp(min=1e-9)
            f = rz.force_scale * self.mass[:, None] * d
            self.force[:, :3] = torch.where(new[:, None], f, self.force[:, :3])
        return {self.obj_body: self.force}

    # ---------------------------------------------------------------------------- resets
    def sample_reset(self, ids: torch.Tensor, generator: torch.Generator) -> Reset:
        cfg, dev = self.cfg, self.device
        self._gen = generator
        n = ids.numel()

        def rand(*shape):
            return torch.rand(shape, generator=generator, device=dev)

        self._write_world_fields(ids, generator)
        posture = cfg.air_reset_posture if self.air else cfg.reset_posture
        post = torch.tensor(posture, dtype=torch.float32, device=dev)
        q = post.repeat(self.num_fingers).expand(n, -1)
        q = q + cfg.reset_noise * (2 * rand(n, q.shape[1]) - 1)
        q = torch.maximum(torch.minimum(q, self.joint_hi), self.joint_lo)
        ctrl = torch.maximum(torch.minimum(q, self.ctrl_hi), self.ctrl_lo)
        if cfg.start_orientation == "uniform":
            quat = random_quat(n, generator, dtype=torch.float32, device=dev)
        else:
            shape = self.shape[ids]
            k = torch.multinomial(self.stable_prob[shape], 1, generator=generator).flatten()
            yaw = 2 * math.pi * rand(n)
            quat = quat_mul(yaw_quat(yaw), self.stable_quat[shape, k])
        v = self.shape_verts[self.shape[ids]] * self.scale[ids, None, None]  # [n, V, 3]
        lowest = quat_rotate(quat[:, None, :].expand(-1, v.shape[1], -1), v)[..., 2].amin(-1)
        self.lowest[ids] = lowest
        pos = torch.zeros((n, 3), device=dev)
        pos[:, :2] = (2 * rand(n, 2) - 1) * cfg.start_pos_noise
        if self.air:  # on the support, whose top is at the shape's lowest point
            pos[:, 2] = cfg.air_start_height
        else:  # on the table, its lowest point 1 mm above it
            pos[:, 2] = 0.001 - lowest
        self.target_quat[ids] = self.sample_targets(quat, generator)
        self.remember_angle(quat, ids)
        if self.fit is not None:  # a new episode: the object is placed anew, not tracked
            self.fit_prev[2][ids] = False
        self.start_z[ids] = pos[:, 2]
        self.steps_on_target[ids] = 0
        self.steps_within[ids] = 0
        self.episode_steps[ids] = 0
        self.consecutive_successes[ids] = 0
        self.target[ids] = ctrl
        self.ctrl[ids] = ctrl
        self.last_action[ids] = 0
        self.declared[ids] = False
        self.force[ids] = 0
        o = self.obj_qadr
        cols = torch.cat((self.joint_qadr, torch.arange(o, o + 7, device=dev)))
        return Reset(qpos_cols=cols, qpos=torch.cat((q, pos, quat), -1), ctrl=ctrl)

    # ---------------------------------------------------------------------------- actions
    def action_to_ctrl(self, action: torch.Tensor) -> torch.Tensor:
        """Relative joint targets, EMA-smoothed: target ← clip(target + action_scale·a),
        ctrl ← α·target + (1 − α)·ctrl. With ``done_action`` the last entry declares done."""
        rz = self.cfg.randomization
        a = action
        nu = self.ctrl.shape[1]
        if self.randomized and rz.action_noise > 0:  # on the joints, not on the done entry
            noise = torch.zeros_like(a)
            noise[:, :nu] = torch.randn((a.shape[0], nu), generator=self._gen, device=a.device)
            a = a + rz.action_noise * noise
        a = torch.clamp(a, -1.0, 1.0)
        if self.cfg.done_action:
            self.declared = a[:, nu] > 0
        step = self.target + self.cfg.action_scale * a[:, :nu]
        target = torch.maximum(torch.minimum(step, self.ctrl_hi), self.ctrl_lo)
        alpha = self.cfg.action_ema
        ctrl = alpha * target + (1 - alpha) * self.ctrl
        if self.cfg.done_hold:
            # the declaring step holds the hand: neither its targets nor its ctrl move
            hold = self.declared[:, None]
            target = torch.where(hold, self.target, target)
            ctrl = torch.where(hold, self.ctrl, ctrl)
        self.target, self.ctrl = target, ctrl
        self.last_action = a
        return self.ctrl

    # ---------------------------------------------------------------------------- maths
    def reward_terms(self, st: VisualState) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        cfg = self.cfg
        angle = quat_angle(st.obj_quat, self.target_quat)
        radial = st.obj_pos[:, :2].norm(dim=-1)
        if self.air:
            dropped = st.obj_pos[:, 2] < self.start_z - cfg.drop_height
        else:
            dropped = (radial > cfg.drop_radius) | (st.obj_pos[:, 2] < -0.02)
        # the position actuator's torque: clip(kp·(ctrl − q)) (joint damping is passive)
        tau = torch.clamp(self.kp * (self.ctrl - st.joint_pos), -self.effort, self.effort)
        tip_d2 = ((st.tip_pos - st.obj_pos[:, None, :]) ** 2).sum(-1)
        high = st.tip_pos[:, :, 2] > (st.obj_pos[:, 2:3] + cfg.tip_height_margin)
        terms = {
            "success": (angle < cfg.success_tolerance).float(),
            "rot": 1.0 / (angle + cfg.rot_eps),
            "progress": self.angle_progress(angle),
            "fingertip": -tip_d2.sum(-1),
            "energy": -(st.joint_vel.abs() * tau.abs()).sum(-1),
            "pushed": -(radial > cfg.push_radius).float(),
            "table": -st.on_table,
            "tip_height": -high.float().sum(-1),
            "drop": -dropped.float(),
        }
        return terms, angle

    def evaluate(self, st: VisualState, generator: torch.Generator) -> StepResult:
        """New target on success (the teacher's training); ends: drop, per-target timeout,
        declared done, time limit."""
        cfg = self.cfg
        self._gen = generator
        terms, angle = self.reward_terms(st)
        self.steps_on_target += 1
        self.episode_steps += 1
        success = angle < cfg.success_tolerance
        if self.air and (cfg.air_hold_speed > 0 or cfg.air_hold_tips > 0):
            # held by the hand: the support gone during the step just run, not falling
            held = self.episode_steps > cfg.support_steps
            if cfg.air_hold_speed > 0:
                held = held & (st.obj_linvel.norm(dim=-1) < cfg.air_hold_speed)
            if cfg.air_hold_tips > 0:
                held = held & (st.tip_touch.sum(-1) >= cfg.air_hold_tips)
            success = success & held
            terms["success"] = success.float()
        if cfg.success_hold_steps > 1 and not cfg.done_action:
            # held at the target: within the tolerance for the last success_hold_steps steps
            self.steps_within = torch.where(success, self.steps_within + 1, 0)
            success = self.steps_within >= cfg.success_hold_steps
            terms["success"] = success.float()
        declared = self.declared.clone()
        hit = success.new_zeros(0, dtype=torch.long)
        if cfg.done_action:
            # success is judged when the policy says done; no new target is drawn
            reached = success & declared
            terms["success"] = reached.float()
        else:
            reached = success
            hit = success.nonzero().flatten()
            if hit.numel():
                self.target_quat[hit] = self.sample_targets(st.obj_quat[hit], generator)
                self.steps_on_target[hit] = 0
                self.steps_within[hit] = 0
        self.advance_angle(angle, st.obj_quat, hit)
        self.consecutive_successes += reached.long()
        dropped = terms["drop"] < 0
        timeout = (self.steps_on_target >= cfg.steps_per_target) & ~reached & ~dropped
        terminated = dropped | timeout | declared
        truncated = (self.episode_steps >= cfg.max_episode_steps) & ~terminated
        reason = end_reasons(truncated, finished=declared, timeout=timeout, drop=dropped)
        metrics = {
            "angle_to_target": angle,
            "targets_reached": reached.float(),
            # a "done" declared away from the target fails it: the curriculum's share of
            # targets reached counts it among the ended targets, not as if it never ended
            "targets_failed": (dropped | timeout | (declared & ~reached)).float(),
            "consecutive_successes": self.consecutive_successes.float(),
            "tips_touching": st.tip_touch.sum(-1),
            "on_table": st.on_table,
            "radial": st.obj_pos[:, :2].norm(dim=-1),
            "episode_steps": self.episode_steps.float(),
            "declared_success": (success & declared).float(),
        }
        return StepResult(terms, terminated, truncated, reason, metrics)

    def observe(self, st: VisualState) -> dict[str, torch.Tensor]:
        """``policy`` (the teacher's privileged state), ``critic`` (the same) and ``teacher``
        (an alias, for distillation); with synthetic points also ``points`` ([N, P·4]: x, y, z
        in the base frame and the source, :mod:`dexrl.tasks.visual_points`) and ``student``
        (what the student senses besides the cloud: joint positions, joint targets, the last
        action), ``student_vel`` (``student``, the joint velocities and the share of the
        current target's time left: what a real hand also measures), ``student_pose`` (a
        diagnostic: ``student`` and the object's position and
        orientation, the target's and their difference, what a perfect point encoder would
        read from the cloud), ``student_relpose`` (a diagnostic: ``student`` and
        :func:`pose_label`, what the clouds show of the pose without a model of the shape)
        and ``pose_label`` (privileged, :func:`pose_label`: the label of
        a point student's auxiliary pose head)."""
        rz, dev = self.cfg.randomization, self.device
        jp, op = st.joint_pos, st.obj_pos
        if self.randomized and rz.obs_noise > 0:
            jp = jp + rz.obs_noise * torch.randn(jp.shape, generator=self._gen, device=dev)
            op = op + rz.obs_noise * torch.randn(op.shape, generator=self._gen, device=dev)
        span = self.joint_hi - self.joint_lo
        jn = 2.0 * (jp - self.joint_lo) / span - 1.0
        last = self.last_action[:, : self.ctrl.shape[1]]  # the joints' (not the done entry)
        tn = 2.0 * (self.target - self.ctrl_lo) / (self.ctrl_hi - self.ctrl_lo) - 1.0
        rel = quat_mul(st.obj_quat, quat_conj(self.target_quat))
        rel = rel * torch.where(rel[:, :1] < 0, -1.0, 1.0)  # one of ±q: w ≥ 0
        tips = (st.tip_pos - op[:, None, :]).flatten(1)
        left = 1.0 - self.steps_on_target.float() / self.cfg.steps_per_target
        up = quat_rotate(st.obj_quat, torch.tensor([0.0, 0.0, 1.0], device=dev).expand_as(op))
        shape = torch.cat(
            (
                self.shape_extent[self.shape] * self.scale[:, None],
                self.mass[:, None],
                self.friction[:, None],
            ),
            -1,
        )
        policy = torch.cat(
            (jn, 0.1 * st.joint_vel, tn, last, op, st.obj_quat, self.target_quat,
             rel, up, st.obj_linvel, 0.1 * st.obj_angvel, tips, st.tip_touch,
             st.on_table[:, None], shape, left[:, None]),
            -1,
        )  # fmt: skip
        out = {"policy": policy, "critic": policy, "teacher": policy}
        if self.cfg.done_action:
            err = quat_angle(st.obj_quat, self.target_quat)
            out["aux"] = (self.cfg.success_tolerance - err)[:, None]
        # the camera's noise is drawn on the CPU, where it renders
        cam_gen = self._gen if self._gen is not None and self._gen.device.type == "cpu" else (
            self._cpu_gen)  # fmt: skip
        if self.fit is not None:
            cam = self.depth.camera_points(self.sim, cam_gen).to(dev)
            counts = self.depth.last_counts.to(dev)
            rot, pos, _ = self.fit.fit(cam, counts, self.shape, self.scale, self.fit_prev)
            self.fit_prev = (rot, pos, self.fit_prev[2] | (counts > 0))
            pts = self.clouds.placed(st.body_pos, st.body_quat, rot, pos, self.target_quat,
                                     self.shape, self._gen, scale=self.scale)  # fmt: skip
        elif self.depth is not None:
            pts = self.depth(
                self.sim, self.clouds, self.target_quat, self.shape, cam_gen, scale=self.scale
            )
        elif self.clouds is not None:
            pts = self.clouds(st.body_pos, st.body_quat, st.obj_pos, st.obj_quat,
                              self.target_quat, self.shape, self._gen, scale=self.scale)  # fmt: skip
        if self.clouds is not None:
            out["points"] = pts.flatten(1)
            out["student"] = torch.cat((jn, tn, last), -1)
            # what a real hand also measures: the joint velocities (scaled as the teacher's)
            # and the clock of the current target (the share of its time left)
            out["student_vel"] = torch.cat((out["student"], 0.1 * st.joint_vel, left[:, None]),
                                           -1)  # fmt: skip
            # a diagnostic: the student's senses plus what a perfect point encoder would
            # read from its cloud (the object's pose, the target, their difference)
            out["student_pose"] = torch.cat((out["student"], op, st.obj_quat, self.target_quat,
                                             rel), -1)  # fmt: skip
            # the label of a point student's pose head (rsl-distill ``pose_label``): what the
            # cloud shows of the object's pose against the goal's, each entry of order 1
            out["pose_label"] = pose_label(op, rel)
            # a diagnostic: the student's senses plus only what the clouds show without a
            # model of the shape (the object's position, its rotation against the goal's),
            # not its orientation in its mesh frame, which ``student_pose`` also gives
            out["student_relpose"] = torch.cat((out["student"], out["pose_label"]), -1)
        return out
