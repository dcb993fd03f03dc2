"""rsl_rl distillation (DAgger): a student learns the actions of a trained rsl-ppo teacher.

The teacher is a finished ``rsl-ppo`` run of the same task and hand (``--set teacher=RUN``),
its actor rebuilt from that run's learner config (``run.json``) exactly as trained, its weights
from the run's ``latest.pt``. The student (LSTM/GRU → MLP, or an MLP) acts, the teacher labels
every visited observation, and the update is behaviour cloning (MSE or Huber, truncated BPTT):
rsl_rl's ``Distillation`` with ``obs_groups={"student": [...], "teacher": [...]}`` (both
``policy`` by default; later tasks give the student its own group, e.g. point clouds).
:func:`train` is the loop: act → step → process_env_step → update → log → checkpoint.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path

from rsl_rl.algorithms import Distillation

from dexrl.learners import rsl_ppo
from dexrl.runtime import CheckpointError


@dataclass(frozen=True)
class Config:
    """Teacher, student network and DAgger parameters."""

    teacher: str = ""
    """Run folder of a trained rsl-ppo run of the same task and hand (required; stored as an
    absolute path). Its ``latest.pt`` gives the teacher's weights, its run.json the network."""
    teacher_obs_group: str = "policy"
    """Env observation group the teacher reads (rsl-ppo actors read ``policy``)."""
    student_obs_group: str = "policy"
    """Env observation group the student reads (with ``point_group``: besides the points)."""
    point_group: str = ""
    """An env observation group of points ([N, P·4]: x, y, z, source) that a PointNet encodes
    before the recurrent layer (:mod:`dexrl.learners.point_student`; Visual Dexterity's
    ``points``); "" for a plain RNN/MLP student."""
    point_features: tuple[int, ...] = (64, 128, 256)
    """Widths of the PointNet's shared per-point layers (``point_group`` only)."""
    point_normalization: bool = True
    """Standardise the points' coordinates per axis by running statistics before the PointNet
    (``point_group`` only; stored in checkpoints). Raw coordinates of a few centimetres carry
    almost no signal through its first layer (trial S5, docs/tasks/visual-dexterity.md)."""
    point_pooling: str = "max"
    """How the PointNet pools its per-point features (``point_group`` only): "max" over all
    points, or "per-source": one max per source (hand, object or scene, goal), concatenated."""
    point_centre_sources: bool = False
    """Each source's points about their own centroid before the PointNet, and the sources'
    centroids and second moments appended to its feature (``point_group`` only;
    :class:`~dexrl.learners.point_student.PointEncoder`)."""
    point_goal_rotation: bool = False
    """Append a classical estimate of the object's rotation against the goal (the principal
    frames of their two clouds) to the PointNet's feature (``point_group`` only; stage 1:
    it needs the object's points apart, :class:`~dexrl.learners.point_student.PointEncoder`)."""
    point_goal_icp: int = 0
    """With ``point_goal_rotation``: refine its estimate, k ≥ 1 = choose the principal
    frame's sign flip whose turned goal cloud fits the object's best, then k steps of ICP
    (:func:`~dexrl.learners.point_student.refine_goal_rotation`); 0: the principal frames'
    estimate as it is."""
    pose_weight: float = 0.0
    """Weight of an auxiliary loss on the point student: a head on the point feature regresses
    the env's privileged ``pose_label`` group (the object's position and its orientation
    against the goal's), added to behaviour cloning (``point_group`` only; 0: no head). It
    tells the point network what to read from the cloud (trials S6 against S8,
    docs/tasks/visual-dexterity.md)."""
    pose_label_group: str = "pose_label"
    """Env observation group that labels the pose head (``pose_weight`` > 0)."""
    init_student: str = ""
    """Run folder of an rsl-distill run whose student (its ``latest.pt``) initialises this
    one: Visual Dexterity's stage 2 on rendered clouds fine-tuned from the stage-1 student on
    synthetic ones (the networks must match; a resumed run keeps its own weights)."""
    teacher_action_clip: float = 1.0
    """The teacher's actions are clipped to [−clip, clip], the range the env clips every
    action to, before they label the student (0: unclipped). A PPO actor's mean is unbounded
    and, in the states the student visits, far outside the range (a Visual Dexterity
    teacher's reached 7): the env applies those as the range's edge, and unclipped they
    dominate the loss (trial S1, docs/tasks/visual-dexterity.md)."""
    done_label: bool = False
    """The student's last action is an auxiliary head labelled with the env's ``aux`` group
    (tol − orientation error), which the env reads as its done action (visual-reorient with
    ``done_action=true``); the teacher acts on the other actions."""
    done_label_clip: float = 0.0
    """rad: the done head's label (tol − error) clipped to [−clip, clip] (0: as the env gives
    it, down to tol − π). Unclipped, the head's squared error is spent on how far a far
    target is, where most of its training states lie, and it under-predicts near the target,
    where the sign decides done (trial S19, docs/tasks/visual-dexterity.md); clipped, every
    state beyond tol + clip has the same label and the fit is spent at the boundary. The
    student's done action stays in rad: its sign, and a shift of it, mean the same. Measured
    negative (trial S21: S14 forked with 0.4 said done less often, held-out 0.04 against its
    control's 0.07); kept as an option, off by default."""
    done_rule: str = "learned"
    """How the student decides its done action when it acts (``done_label`` point students):
    "learned" (the paper: the done head's sign), "estimate" (its point network's rotation
    estimate against the goal is below ``done_angle``; needs ``point_goal_rotation``),
    "both" (the two agree). Training keeps labelling the done head either way
    (:func:`~dexrl.learners.point_student.apply_done_rule`). A labelled departure."""
    done_angle: float = 0.3
    """rad: the estimate's angle below which "estimate" and "both" say done (below the
    success tolerance, 0.4, by the estimate's typical error)."""
    approach_angle: float = 0.0
    """rad: when the student acts, its joint actions are clipped to [−1, 1] and scaled by
    ``approach_scale`` while its point network's rotation estimate against the goal is below
    this angle (0: off), so that it slows near the goal and its done rule has more frames to
    see it there (``done_label`` point students with ``point_goal_rotation``). A labelled
    departure, as ``done_rule``. Measured negative (trial S24-rules: on S24's train objects
    0.29 and 0.22 against 0.30 without it; the slower hand reached the tolerance less often);
    kept as an option, off by default."""
    approach_scale: float = 1.0
    """The factor on the joint actions within ``approach_angle``, in (0, 1]."""
    rnn_type: str = "lstm"
    """Recurrent layer of the student: "lstm" or "gru" ("none": a plain MLP student)."""
    rnn_hidden_dim: int = 1024
    """Hidden units of the student's recurrent layer."""
    hidden_dims: tuple[int, ...] = (512,)
    """Student MLP (after the recurrent layer)."""
    activation: str = "relu"
    """Activation of the student's MLP."""
    obs_normalization: bool = True
    """Running mean/std normalisation of the student's inputs (stored in checkpoints)."""
    action_noise_std: float = 0.0
    """Std of Gaussian noise on the student's actions while collecting (0: the student acts
    deterministically, plain DAgger); fixed, the loss trains the mean only."""
    num_envs: int = 4096
    """Parallel worlds."""
    num_steps_per_env: int = 24
    """Rollout length per env per iteration."""
    num_learning_epochs: int = 1
    """Passes over a rollout per iteration."""
    gradient_length: int = 24
    """Steps per truncated-BPTT gradient step (a divisor of num_learning_epochs ×
    num_steps_per_env)."""
    learning_rate: float = 1e-3
    """Adam learning rate."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip (0: none)."""
    loss_type: str = "mse"
    """Behaviour-cloning loss against the teacher's actions: "mse" or "huber"."""
    max_iterations: int = 2000
    """Total iterations of a run (a resumed run continues up to this count)."""
    save_interval: int = 50
    """Iterations between periodic checkpoints (``latest.pt`` is written every iteration)."""

    def __post_init__(self) -> None:
        if self.teacher:  # no file access here: Run.open must work when the teacher is gone
            object.__setattr__(self, "teacher", os.path.abspath(os.path.expanduser(self.teacher)))
        if self.init_student:
            path = os.path.abspath(os.path.expanduser(self.init_student))
            object.__setattr__(self, "init_student", path)
        if self.rnn_type not in ("lstm", "gru", "none"):
            raise ValueError(f"rnn_type must be 'lstm', 'gru' or 'none', got {self.rnn_type!r}")
        if self.point_group and self.rnn_type == "none":
            raise ValueError("a point student (point_group) needs rnn_type 'lstm' or 'gru'")
        if self.point_group and (not self.point_features or min(self.point_features) < 1):
            raise ValueError(f"point_features must be widths >= 1, got {self.point_features}")
        if self.loss_type not in ("mse", "huber"):
            raise ValueError(f"loss_type must be 'mse' or 'huber', got {self.loss_type!r}")
        for name in ("num_envs", "num_steps_per_env", "num_learning_epochs", "gradient_length",
                     "rnn_hidden_dim", "max_iterations", "save_interval"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.learning_rate < 1 or self.max_grad_norm < 0 or self.action_noise_std < 0:
            raise ValueError("learning_rate must be in (0, 1), max_grad_norm and noise >= 0")
        from dexrl.learners.point_student import POOLINGS

        if self.point_pooling not in POOLINGS:
            raise ValueError(f"point_pooling must be one of {POOLINGS}, got "
                             f"'{self.point_pooling}'")  # fmt: skip
        if self.pose_weight < 0 or (self.pose_weight > 0 and not self.point_group):
            raise ValueError(f"pose_weight must be >= 0, and > 0 only with a point_group "
                             f"(got {self.pose_weight}, point_group '{self.point_group}')")  # fmt: skip
        if self.point_goal_icp < 0 or (self.point_goal_icp and not self.point_goal_rotation):
            raise ValueError(f"point_goal_icp must be 0, or >= 1 with point_goal_rotation=true "
                             f"(got {self.point_goal_icp}, point_goal_rotation="
                             f"{self.point_goal_rotation})")  # fmt: skip
        from dexrl.learners.point_student import DONE_RULES

        if self.done_rule not in DONE_RULES:
            raise ValueError(f"done_rule must be one of {DONE_RULES}, got {self.done_rule!r}")
        if self.done_rule != "learned" and not (self.point_group and self.point_goal_rotation
                                                and self.done_label):  # fmt: skip
            raise ValueError(f"done_rule={self.done_rule!r} needs a point student with "
                             f"point_goal_rotation=true and done_label=true")  # fmt: skip
        if not 0 < self.done_angle < math.pi:
            raise ValueError(f"done_angle must be in (0, π) rad, got {self.done_angle}")
        if not (0 <= self.approach_angle < math.pi and 0 < self.approach_scale <= 1):
            raise ValueError(f"approach_angle must be in [0, π) rad (0: off) and "
                             f"approach_scale in (0, 1], got {self.approach_angle} and "
                             f"{self.approach_scale}")  # fmt: skip
        if self.approach_angle > 0 and not (self.point_group and self.point_goal_rotation
                                            and self.done_label):  # fmt: skip
            raise ValueError(f"approach_angle={self.approach_angle} needs a point student with "
                             f"point_goal_rotation=true and done_label=true")  # fmt: skip
        if self.done_label_clip < 0 or (self.done_label_clip > 0 and not self.done_label):
            raise ValueError(f"done_label_clip must be >= 0 (0: unclipped), and > 0 only with "
                             f"done_label=true (got {self.done_label_clip}, done_label="
                             f"{self.done_label})")  # fmt: skip
        if self.teacher_action_clip < 0:
            raise ValueError(f"teacher_action_clip must be >= 0 (0: unclipped), got "
                             f"{self.teacher_action_clip}")  # fmt: skip


PRESETS: dict[str, Config] = {
    # the student as large as the paper's reorientation teacher (LSTM 1024 → FC 512), 4096
    # envs × 24 steps, one epoch with BPTT over the whole rollout (rsl_rl's distillation lr)
    "paper": Config(),
    # a 2-core CPU: a small recurrent student, 64 worlds × 32 steps in 8-step BPTT chunks (4
    # gradient steps per 2,048 samples: 256 worlds in 16-step chunks gave 2 per 8,192, and its
    # loss did not fall, trials S1 against S2), a PointNet 8× cheaper than the paper-sized
    # one (69 env-steps/s here: docs/tasks/visual-dexterity.md §4)
    "cpu": Config(num_envs=64, num_steps_per_env=32, gradient_length=8, rnn_hidden_dim=128,
                  hidden_dims=(256, 128), point_features=(32, 64, 128), max_iterations=100000,
                  save_interval=25),
}  # fmt: skip


def student_cfg(cfg: Config) -> dict:
    """The student's rsl_rl model config."""
    model = {"class_name": "RNNModel" if cfg.rnn_type != "none" else "MLPModel",
             "hidden_dims": list(cfg.hidden_dims), "activation": cfg.activation,
             "obs_normalization": cfg.obs_normalization}  # fmt: skip
    if cfg.rnn_type != "none":
        model.update(rnn_type=cfg.rnn_type, rnn_hidden_dim=cfg.rnn_hidden_dim, rnn_num_layers=1)
    if cfg.point_group:
        model.update(class_name="dexrl.learners.point_student:PointRNNModel",
                     point_features=list(cfg.point_features),
                     point_normalization=cfg.point_normalization,
                     point_pooling=cfg.point_pooling,
                     point_centre_sources=cfg.point_centre_sources,
                     point_goal_rotation=cfg.point_goal_rotation,
                     point_goal_icp=cfg.point_goal_icp)  # fmt: skip
        if cfg.done_rule != "learned":
            model.update(done_rule=cfg.done_rule, done_angle=cfg.done_angle)
        if cfg.approach_angle > 0:
            model.update(approach_angle=cfg.approach_angle, approach_scale=cfg.approach_scale)
        if cfg.pose_weight > 0:
            model["pose_label_group"] = cfg.pose_label_group
    if cfg.action_noise_std > 0:
        noise = {"init_std": cfg.action_noise_std, "std_type": "scalar"}  # fixed: no gradient
        model["distribution_cfg"] = {"class_name": "GaussianDistribution", **noise}
    return model


def student_groups(cfg: Config) -> list[str]:
    """The env observation groups the student reads, the point group first."""
    return ([cfg.point_group] if cfg.point_group else []) + [cfg.student_obs_group]


def teacher_model_cfg(cfg: Config, teacher_cfg: rsl_ppo.Config) -> dict:
    """The teacher's rsl_rl model config, exactly as trained, wrapped to clip its actions
    (``teacher_action_clip``) and with ``done_label`` to append the error label, clipped by
    ``done_label_clip`` (:mod:`dexrl.learners.point_student`)."""
    model = rsl_ppo.train_cfg(teacher_cfg)["actor"]
    kind = "RNN" if model["class_name"] == "RNNModel" else "MLP"
    if cfg.done_label:
        model["class_name"] = f"dexrl.learners.point_student:{kind}TeacherWithErrorLabel"
        model["label_clip"] = cfg.done_label_clip
    elif cfg.teacher_action_clip > 0:
        model["class_name"] = f"dexrl.learners.point_student:{kind}ClippedTeacher"
    if cfg.done_label or cfg.teacher_action_clip > 0:
        model["action_clip"] = cfg.teacher_action_clip
    return model


def train_cfg(cfg: Config, teacher_cfg: rsl_ppo.Config, multi_gpu: dict | None = None) -> dict:
    """Config + the teacher run's learner config → rsl_rl ``train_cfg`` of ``Distillation``."""
    return {
        "num_steps_per_env": cfg.num_steps_per_env,
        "obs_groups": {"student": student_groups(cfg), "teacher": [cfg.teacher_obs_group]},
        "student": student_cfg(cfg),
        "teacher": teacher_model_cfg(cfg, teacher_cfg),
        "algorithm": {
            "class_name": "Distillation",
            "num_learning_epochs": cfg.num_learning_epochs,
            "gradient_length": cfg.gradient_length,
            "learning_rate": cfg.learning_rate,
            "max_grad_norm": cfg.max_grad_norm or None,
            "loss_type": cfg.loss_type,
        },
        "multi_gpu": multi_gpu,
    }


def make_distill(env, cfg: Config, teacher_cfg, device="cpu", multi_gpu=None) -> Distillation:
    """rsl_rl's Distillation for ``env``; the teacher's weights are not loaded yet."""
    obs, tcfg = env.get_observations(), train_cfg(cfg, teacher_cfg, multi_gpu)
    with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints both models
        return Distillation.construct_algorithm(obs, env, tcfg, str(device))


# ---------------------------------------------------------------------------------- teacher
def check_config(cfg: Config, task: str, hand: str, task_cfg, env=None):
    """The teacher's :class:`~dexrl.runs.lifecycle.Run`, after checking that ``cfg`` can be
    trained on ``task``/``hand`` with the student's ``task_cfg`` (in the teacher's setting too,
    where the task has one: an air teacher labels nothing useful on a table), and, given a
    1-world ``env`` of the task, that the teacher's weights fit it; errors name the teacher's
    path."""
    from dexrl.runs.lifecycle import Run

    if not cfg.teacher:
        raise ValueError(f"rsl-distill needs a teacher: --set teacher=RUN (a trained "
                         f"rsl-ppo run of {task} on '{hand}')")  # fmt: skip
    total = cfg.num_learning_epochs * cfg.num_steps_per_env
    if total % cfg.gradient_length:
        raise ValueError(f"gradient_length ({cfg.gradient_length}) must divide "
                         f"num_learning_epochs × num_steps_per_env ({total})")  # fmt: skip
    path = Path(cfg.teacher)
    if not path.is_dir():
        raise CheckpointError(f"teacher run folder '{path}' does not exist")
    try:
        teacher = Run.open(path)
    except CheckpointError as e:
        raise CheckpointError(f"teacher '{path}': {e}") from e

    def setting(c):  # Visual Dexterity's table / air; None for tasks without a scene
        return getattr(getattr(c, "scene", None), "setting", None)

    for what, got, want in (("task", teacher.task, task), ("hand", teacher.hand, hand),
                            ("learner", teacher.learner, "rsl-ppo"),
                            ("setting", setting(teacher.cfg.task), setting(task_cfg))):  # fmt: skip
        if got != want:
            raise CheckpointError(f"teacher '{path}' is a run of {what} '{got}', not '{want}'")
    if not teacher.checkpoint_path().is_file():
        raise CheckpointError(f"teacher '{path}' has no checkpoint ({teacher.checkpoint_path()})")
    if cfg.init_student:
        init = _student_run(cfg.init_student)
        if init.task != task or init.hand != hand:
            raise CheckpointError(f"init_student '{cfg.init_student}' is a run of "
                                  f"{init.task}/'{init.hand}', not {task}/'{hand}'")  # fmt: skip
    if env is not None:
        from dataclasses import replace

        from dexrl.envs.adapters import RslVecEnv

        small = replace(cfg, num_envs=1, gradient_length=1, num_steps_per_env=1)
        load_teacher(make_distill(RslVecEnv(env), small, teacher.cfg.learner), teacher)
    return teacher


def load_teacher(alg: Distillation, teacher) -> int:
    """The teacher run's ``latest.pt`` into ``alg.teacher``; returns its iteration."""
    ck = teacher.load_checkpoint()
    try:
        alg.load(ck, {"teacher": True}, strict=True)  # the PPO actor's state dict
    except (RuntimeError, KeyError) as e:
        raise CheckpointError(f"teacher '{teacher.dir}' does not fit this env ({e})") from e
    return int(ck["iteration"])


def _student_run(path: str):
    """The rsl-distill run at ``path`` (``init_student``), checked."""
    from dexrl.runs.lifecycle import Run

    if not Path(path).is_dir():
        raise CheckpointError(f"init_student run folder '{path}' does not exist")
    src = Run.open(path)
    if src.learner != "rsl-distill":
        raise CheckpointError(f"init_student '{path}' is a {src.learner} run, not rsl-distill")
    if not src.checkpoint_path().is_file():
        raise CheckpointError(f"init_student '{path}' has no checkpoint")
    return src


def load_student(alg: Distillation, path: str) -> None:
    """The student of the rsl-distill run at ``path`` (its ``latest.pt``) into ``alg``."""
    ck = _student_run(path).load_checkpoint()
    try:
        alg.student.load_state_dict(ck["student_state_dict"], strict=True)
    except (RuntimeError, KeyError) as e:
        raise CheckpointError(f"init_student '{path}' does not fit this student ({e})") from e


# ---------------------------------------------------------------------------------- ckpts
def load_actor(run, env, checkpoint: str | None = None):
    """The trained student (rsl_rl model) of ``run`` for ``env``, in eval mode (the teacher's
    folder is not needed)."""
    from rsl_rl.utils import resolve_class

    ck = run.load_checkpoint(checkpoint)
    cfg: Config = run.cfg.learner
    cls, kw = resolve_class(student_cfg(cfg))
    groups = {"student": student_groups(cfg)}
    model = cls(env.get_observations(), groups, "student", env.num_actions, **kw).to(env.device)
    try:
        model.load_state_dict(ck["student_state_dict"], strict=True)
    except (RuntimeError, KeyError) as e:
        raise CheckpointError(f"checkpoint does not match the student ({e})") from e
    model.eval()
    model.checkpoint_info = {"iteration": ck["iteration"], "env_steps": ck["env_steps"]}
    return model


# ---------------------------------------------------------------------------------- train
class PoseLoss:
    """Behaviour cloning plus ``weight`` × the student's pose-head loss, as one loss function.

    rsl_rl's ``Distillation.update`` computes ``loss_fn(student(obs), teacher_actions)`` right
    after each student forward pass and offers no other hook; this wraps ``loss_fn`` so that
    the student's pose loss of that same pass (:meth:`PointRNNModel.pose_loss`) joins it,
    rather than copying rsl_rl's update here. rsl_rl then reports the mean of the sum as
    ``behavior``; :meth:`split` takes the pose term back out of it."""

    def __init__(self, bc, student, weight: float) -> None:
        self.bc, self.student, self.weight = bc, student, float(weight)
        self.pose_sum, self.calls = 0.0, 0

    def __call__(self, actions, labels):
        loss, pose = self.bc(actions, labels), self.student.pose_loss()
        self.calls += 1
        if pose is not None:
            self.pose_sum += float(pose.detach())
            loss = loss + self.weight * pose
        return loss

    def split(self, losses: dict[str, float]) -> dict[str, float]:
        """rsl_rl's losses of an update → behaviour cloning alone and the pose head's mean."""
        pose = self.pose_sum / max(self.calls, 1)
        self.pose_sum, self.calls = 0.0, 0
        return {**losses, "behavior": losses["behavior"] - self.weight * pose, "pose": pose}


def attach_pose_loss(alg: Distillation, cfg: Config) -> None:
    """With ``pose_weight`` > 0, the pose head's loss joins the update's (:class:`PoseLoss`)."""
    if cfg.pose_weight > 0:
        alg.loss_fn = PoseLoss(alg.loss_fn, alg.student, cfg.pose_weight)


def update(alg: Distillation) -> dict[str, float]:
    """``alg.update()`` (behaviour cloning on the rollout), the teacher's memory kept.

    rsl_rl's update resets the teacher's hidden state to the one it stored at the previous
    update (``None``: it never runs the teacher there), so a recurrent teacher would forget
    every ``num_steps_per_env`` steps; its PPO rollouts kept one memory per episode. With a
    pose head the losses are behaviour cloning and the pose head's, apart."""
    memory = alg.teacher.get_hidden_state()
    losses = alg.update()
    alg.teacher.reset(hidden_state=memory)
    if isinstance(alg.loss_fn, PoseLoss):
        losses = alg.loss_fn.split(losses)
    return losses


def train(run, args) -> int:
    """The DAgger loop for ``run`` (the shared rsl_rl loop, :mod:`dexrl.learners.rsl_loop`):
    the student acts, the teacher labels, behaviour cloning on each rollout."""
    from dexrl.learners import rsl_loop

    cfg: Config = run.cfg.learner
    # also checked before the folder exists
    teacher = check_config(cfg, run.task, run.hand, run.cfg.task)

    def build(env, device, multi_gpu):
        alg = make_distill(env, cfg, teacher.cfg.learner, device, multi_gpu)
        teacher_it = load_teacher(alg, teacher)
        attach_pose_loss(alg, cfg)
        if cfg.init_student:  # a resumed run's checkpoint overrides this afterwards
            load_student(alg, cfg.init_student)
        return rsl_loop.Algorithm(
            alg, {"student": True, "teacher": True, "optimizer": True}, synced=alg.student,
            banner=f"distilling {teacher.dir} (iteration {teacher_it}) into a student on "
                   f"{run.task}/'{run.hand}'",
            update=lambda: update(alg), extra_state={"teacher_iteration": int(teacher_it)},
            loss_label="behavior",
        )  # fmt: skip

    return rsl_loop.train(run, args, cfg, rsl_ppo.make_env, build)


# ---------------------------------------------------------------------------------- export
def export_main(run, out_dir, argv: list[str]) -> int:
    """``dexrl export``: TorchScript + ONNX of the student, checked against PyTorch
    (:mod:`dexrl.learners.rsl_export`)."""
    from dexrl.learners.rsl_export import export_main as _export

    return _export(run, out_dir, argv)
