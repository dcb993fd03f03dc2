"""HiFun's coordination learner (docs/tasks/hifun.md): DMP warm start, SAC + BC pre-training,
then RLPD online with a multi-head critic and intervention-weighted BC (the ``rlpd`` family).

1. **One demonstration** (:func:`record_demo`): the scripted demonstrator does the task once;
   its grip-site poses (in the fixture's grip-target frame) and its α schedule are kept.
2. **DMP warm start** (:func:`dmp_rollouts`): a Cartesian DMP (``movement-primitives``) is
   fitted to the demonstration's poses; ``dmp_rollouts`` rollouts start from the env's
   randomised start poses with the goal fixed (in the target frame), and are executed in the
   env: Δx labels are the clipped differences to the next DMP waypoint, α is the
   demonstration's at the same task progress (fraction of the DMP's duration). Their
   transitions, with both reward streams, are the offline buffer D_dmp.
   ``warm_start=demonstrations`` fills it with as many episodes of the scripted demonstrator
   instead (:func:`demonstration_rollouts`: the seed's "w/ Human" warm start).
3. **Pre-training** on D_dmp alone: SAC + a behaviour-cloning term (``pretrain_bc``).
4. **Online RLPD**: every env step is followed by ``utd_ratio`` critic updates on batches drawn
   50/50 from D_dmp and the online buffer (:mod:`dexrl.learners.rlpd_core`). Heads: ``nav``
   on R_task with gradients through Δx only, ``mod`` on r_mod with gradients through α only
   (``multi_head=False``: one head on R_task + r_mod, the seed's ablation).
5. **Interventions**: the scripted corrector (:func:`dexrl.tasks.hifun.demonstrator`, acting in
   the same [Δx, α] space with α ∈ {0, 1}) takes over for ``intervene_steps`` steps (and until
   its own skill is done) when the
   policy strays (:meth:`Corrector.strays`: the grip site more than ``intervene_distance``
   from its target and no closer than ``intervene_patience`` steps before, or the skill
   activated farther than ``activation_margin`` from the target). Its transitions are stored
   with ``intervened=True`` and imitated with IAW weights. A real teleoperation device plugs
   in as another ``Corrector`` (``act(env)`` and ``strays(env, history)``).

Actions: the agent acts in [−1, 1]⁷; the env's α is (a₇ + 1)/2.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from dexrl.learners.rlpd_core import ReplayBuffer, RLPDAgent, RLPDConfig
from dexrl.tasks import hifun as hf

HIFUN_HEAD_DIMS = {"nav": (0, 1, 2, 3, 4, 5), "mod": (6,)}
STAGES = ("coordination", "skill")
WARM_STARTS = ("dmp", "demonstrations")


def _skill_agent() -> RLPDConfig:
    return RLPDConfig(heads=("skill",), hidden_dims=(128, 128), num_critics=5, utd_ratio=4,
                      batch_size=128, init_temperature=0.05, target_entropy=-22.0,
                      backup_entropy=False, bc_sampled=True)  # fmt: skip


def _paper_agent() -> RLPDConfig:
    # RLPD's settings (no entropy bonus in the TD target: RLPD's own default, and with a
    # terminal success reward a per-step entropy bonus pays the policy for not finishing)
    # imitation on the sampled action (bc_sampled), so that it narrows the policy's noise too
    return RLPDConfig(head_action_dims=HIFUN_HEAD_DIMS, backup_entropy=False, bc_sampled=True)


@dataclass(frozen=True)
class Config:
    """The coordination learner's settings (``--set agent.utd_ratio=…`` etc.)."""

    task: str = "trigger-press"
    """HiFun task (``--task``): trigger-press | unscrew | slot-retrieve."""
    stage: str = "coordination"
    """``coordination`` (the RLPD policy over [Δx, α]) or ``skill`` (``--stage skill``: the
    residual SAC hand skill, :class:`dexrl.envs.hifun.HandSkillEnv`)."""
    skill_run: str = ""
    """Coordination stage: a trained ``skill`` run whose residual skill is frozen and used
    (its actor is copied into this run's checkpoints); empty: kinesthetic replay of θ_ref."""
    agent: RLPDConfig = field(default_factory=_paper_agent)
    flat: bool = False
    """The flat baseline (HIL-SERL-like): one RLPD policy over the arm and the 22 hand targets
    (:class:`dexrl.envs.hifun.FlatHiFunEnv`), one critic head on R_task, the same DMP buffer
    and the same intervention interface (the corrector in the flat action space)."""
    multi_head: bool = True
    """False: one critic head trained on R_task + r_mod (the seed's "without multi-head")."""
    bc_demos: int = 0
    """The BC baseline when > 0: behaviour cloning alone (no RL, no critic) on this many
    successful scripted demonstrations from the env's randomised starts (the seed: 200), in
    the flat action space with ``flat=true`` (the seed's BC) or in [Δx, α]; ``bc_steps``
    updates of the actor's MSE on the sampled action."""
    bc_steps: int = 3000
    warm_start: str = "dmp"
    """Where the offline buffer comes from: ``dmp`` (the seed's: ``dmp_rollouts`` DMP rollouts
    fitted to one demonstration) or ``demonstrations`` (the seed's "w/ Human" row of Table 2:
    as many whole episodes of the scripted demonstrator, the stand-in for the human, from the
    same randomised starts; successful or not, as they were recorded)."""
    dmp_rollouts: int = 100
    """Episodes of the warm start (DMP rollouts, or demonstrations with
    ``warm_start=demonstrations``)."""
    dmp_weights: int = 10
    """DMP basis functions per dimension."""
    pretrain_steps: int = 1000
    pretrain_bc: float = 20.0
    """BC weight of the offline pre-training (SAC + BC)."""
    online_bc: float = 2.5
    """BC weight on the offline rows during online training."""
    total_steps: int = 10_000
    """Online env steps of a run (``--timesteps`` overrides it)."""
    buffer_size: int = 200_000
    interventions: bool = True
    intervene_distance: float = 0.05
    intervene_patience: int = 6
    activation_margin: float = 0.025
    intervene_steps: int = 30
    """Steps the corrector keeps control once it took over (not counting the steps its own
    skill is under way: it hands back between skills)."""
    eval_every: int = 1000
    eval_episodes: int = 10
    checkpoint_every: int = 500
    skill_env: hf.SkillConfig = field(default_factory=hf.SkillConfig)
    """Skill stage: the hand-skill env (λ_res, reward weights, chuck randomisation)."""
    skill_agent: RLPDConfig = field(default_factory=_skill_agent)
    """Skill stage: SAC with one head, replay seeded with the demonstration (50/50)."""
    skill_steps: int = 3000
    """Skill stage: env steps of a run (``--timesteps`` overrides it)."""
    skill_demos: int = 10
    """Skill stage: kinesthetic-replay episodes (δθ = 0) that seed the replay."""
    skill_pretrain_steps: int = 500
    """Skill stage: SAC + BC updates on the demonstrations before the first step (weight
    ``pretrain_bc``; ``online_bc`` after), so that the skill starts as kinesthetic replay."""

    def __post_init__(self) -> None:
        from dexrl.models.hifun_scene import TASKS

        if self.stage not in STAGES:
            raise ValueError(f"stage must be one of {STAGES}, got {self.stage!r}")
        if self.warm_start not in WARM_STARTS:
            raise ValueError(f"warm_start must be one of {WARM_STARTS}, got {self.warm_start!r}")
        if self.task not in TASKS:
            raise ValueError(f"unknown HiFun task '{self.task}'; valid: {', '.join(TASKS)}")
        for name in ("dmp_weights", "total_steps", "buffer_size", "intervene_patience",
                     "intervene_steps", "eval_every", "eval_episodes", "checkpoint_every"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.bc_demos < 0 or self.bc_steps < 1:
            raise ValueError(f"bc_demos must be >= 0 and bc_steps >= 1, got {self.bc_demos}, "
                             f"{self.bc_steps}")  # fmt: skip
        if self.dmp_rollouts < 0 or self.pretrain_steps < 0:
            raise ValueError("dmp_rollouts and pretrain_steps must be >= 0")
        if self.multi_head and tuple(self.agent.heads) != ("nav", "mod"):
            raise ValueError(f"multi_head needs agent.heads ('nav', 'mod'), got {self.agent.heads}")

    def agent_config(self) -> RLPDConfig:
        """The agent's config: one ``task`` head on the summed rewards without multi-head (and
        for the flat baseline, whose env has no r_mod)."""
        if self.multi_head and not self.flat:
            return self.agent
        return replace(self.agent, heads=("task",), head_action_dims=None)

    @property
    def streams(self) -> bool:
        """Separate reward streams (R_task, r_mod) for the critic's heads."""
        return self.multi_head and not self.flat


PRESETS: dict[str, Config] = {
    "paper": Config(),
    # the CPU budget: smaller critics, 5 of them, 4 updates per env step; a low temperature
    # and entropy target (−1 nat per action dim), as the precise approach needs
    "cpu": Config(
        agent=replace(
            _paper_agent(),
            hidden_dims=(128, 128),
            num_critics=5,
            utd_ratio=4,
            batch_size=128,
            init_temperature=0.05,
            target_entropy=-7.0,
        )
    ),  # fmt: skip
}


class _Task(argparse.Action):
    def __call__(self, parser, namespace, value, option_string=None):
        namespace.sets = [*getattr(namespace, "sets", []), f"learner.task={value}"]


class _Stage(argparse.Action):
    def __call__(self, parser, namespace, value, option_string=None):
        namespace.sets = [*getattr(namespace, "sets", []), f"learner.stage={value}"]


def add_train_args(p: argparse.ArgumentParser) -> None:
    """``dexrl train hifun`` options: ``--task`` (``learner.task``), ``--stage``
    (``learner.stage``)."""
    from dexrl.models.hifun_scene import TASKS

    p.add_argument("--task", choices=list(TASKS), action=_Task, default=None,
                   help="HiFun task (default trigger-press; sets learner.task)")  # fmt: skip
    p.add_argument("--stage", choices=list(STAGES), action=_Stage, default=None,
                   help="coordination (default) or skill (the residual hand skill)")  # fmt: skip


# -------------------------------------------------------------------------------- actions
def to_env(a: np.ndarray, flat: bool = False) -> np.ndarray:
    """Agent action [−1, 1]ⁿ → env action (α = (a₇ + 1)/2; the flat env's as it is)."""
    out = np.array(a, dtype=np.float32)
    if not flat:
        out[6] = 0.5 * (out[6] + 1.0)
    return out


def to_agent(a: np.ndarray, flat: bool = False) -> np.ndarray:
    out = np.array(a, dtype=np.float32)
    if not flat:
        out[6] = 2.0 * out[6] - 1.0
    return np.clip(out, -1.0, 1.0)


def act_dim(cfg: Config) -> int:
    """7 ([Δx, α]) or, for the flat baseline, 28 ([Δx, 22 hand targets])."""
    return 28 if cfg.flat else 7


def rewards_of(info: dict, multi_head: bool) -> np.ndarray:
    """The reward streams of a step: [R_task, r_mod], or [R_task + r_mod] for one head."""
    r = np.array([info["reward_task"], info["reward_mod"]], dtype=np.float32)
    return r if multi_head else r.sum(keepdims=True)


# ------------------------------------------------------------------------------ DMP start
def _target_frame(env) -> tuple[np.ndarray, np.ndarray]:
    e = env.unwrapped
    return e.grip_target_pos(), e.grip_target_rot()


def _pose_in_target(env) -> np.ndarray:
    """The grip pose [7] (position, quaternion wxyz) in the grip target's frame."""
    import mujoco

    p_t, r_t = _target_frame(env)
    e = env.unwrapped
    p = r_t.T @ (e.grip_pos() - p_t)
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(r_t.T @ e.grip_rot()).ravel())
    return np.concatenate((p, q))


def record_demo(env, seed: int = 0, flat: bool = False) -> dict[str, np.ndarray]:
    """One scripted demonstration: grip poses [T + 1, 7] in the target frame and the rest of
    its actions [T, n] (α, or the flat baseline's hand targets)."""
    from dexrl.tasks import hifun as hf

    demo_act = hf.FlatDemonstrator() if flat else hf.demonstrator
    env.reset(seed=seed)
    poses, alphas = [_pose_in_target(env)], []
    success = False
    for _ in range(env.unwrapped.cfg.max_steps):
        a = demo_act(env)
        _, _, term, trunc, info = env.step(a)
        poses.append(_pose_in_target(env))
        alphas.append(np.asarray(a[6:], dtype=float))
        success = info["success"]
        if term or trunc:
            break
    if not success:
        raise RuntimeError("the scripted demonstration failed; no DMP can be fitted to it")
    poses = np.array(poses)
    for i in range(1, len(poses)):  # one hemisphere, so that the DMP's quaternions are smooth
        if poses[i, 3:] @ poses[i - 1, 3:] < 0:
            poses[i, 3:] *= -1
    return {"poses": poses, "alpha": np.array(alphas)}


def fit_dmp(demo: dict[str, np.ndarray], dt: float, n_weights: int):
    """A Cartesian DMP (movement-primitives) imitating the demonstration's poses."""
    from movement_primitives.dmp import CartesianDMP

    y = demo["poses"]
    t = np.arange(len(y)) * dt
    dmp = CartesianDMP(execution_time=float(t[-1]), dt=dt, n_weights_per_dim=n_weights)
    dmp.imitate(t, y)
    return dmp


def dmp_rollouts(env, demo, n: int, seed: int, buffer: ReplayBuffer, multi_head: bool,
                 n_weights: int = 10, flat: bool = False) -> dict[str, float]:  # fmt: skip
    """Execute ``n`` DMP rollouts from randomised starts (the env's reset) with the goal fixed;
    store their transitions in ``buffer``. Returns the rollouts' success rate. The actions
    besides Δx (α, or the flat hand targets) are the demonstration's at the same progress."""
    import mujoco

    from dexrl.tasks import hifun as hf

    e = env.unwrapped
    cfg = e.cfg
    dt = 1.0 / cfg.control_hz
    dmp = fit_dmp(demo, dt, n_weights)
    goal = demo["poses"][-1]
    alpha = demo["alpha"]
    wins = 0
    for i in range(n):
        obs, _ = env.reset(seed=seed + i)
        dmp.configure(start_y=_pose_in_target(env), goal_y=goal)
        _, ys = dmp.open_loop()
        info = {"success": False}
        for t in range(cfg.max_steps):
            p_t, r_t = _target_frame(env)
            y = ys[min(t + 1, len(ys) - 1)]
            p_des = p_t + r_t @ y[:3]
            r_des = np.zeros(9)
            mujoco.mju_quat2Mat(r_des, y[3:] / np.linalg.norm(y[3:]))
            r_des = r_t @ r_des.reshape(3, 3)
            a = np.zeros(6 + alpha.shape[1], dtype=np.float32)
            a[:3] = np.clip((p_des - e.grip_pos()) / cfg.pos_step, -1, 1)
            a[3:6] = np.clip(hf.so3_log(r_des @ e.grip_rot().T) / cfg.rot_step, -1, 1)
            progress = min(t / max(len(ys) - 1, 1), 1.0)
            a[6:] = alpha[min(int(round(progress * (len(alpha) - 1))), len(alpha) - 1)]
            nobs, _, term, trunc, info = env.step(a)
            buffer.add(obs, to_agent(a, flat), rewards_of(info, multi_head), nobs, term)
            obs = nobs
            if term or trunc:
                break
        wins += bool(info["success"])
    return {"dmp_success": wins / max(n, 1)}


def demonstrator_episode(env, seed: int, flat: bool = False) -> tuple[list[tuple], bool]:
    """One episode of the scripted demonstrator from the env's randomised start ``seed``: its
    transitions (obs, env action, info, next obs, terminated) and whether it succeeded."""
    demo = hf.FlatDemonstrator() if flat else None
    obs, _ = env.reset(seed=seed)
    rows, info = [], {}
    for _ in range(env.unwrapped.cfg.max_steps):
        a = demo(env) if demo is not None else hf.demonstrator(env)
        nobs, _, term, trunc, info = env.step(a)
        rows.append((obs, a, info, nobs, term))
        obs = nobs
        if term or trunc:
            break
    return rows, bool(info.get("success"))


def demonstration_rollouts(env, n: int, seed: int, buffer: ReplayBuffer, multi_head: bool,
                           flat: bool = False) -> dict[str, float]:  # fmt: skip
    """The "w/ Human" warm start: ``n`` whole episodes of the scripted demonstrator from the
    env's randomised starts (the same seeds as :func:`dmp_rollouts`) into ``buffer``. Returns
    their success rate."""
    wins = 0
    for i in range(n):
        rows, ok = demonstrator_episode(env, seed + i, flat)
        for obs, a, info, nobs, term in rows:
            buffer.add(obs, to_agent(a, flat), rewards_of(info, multi_head), nobs, term)
        wins += ok
    return {"demo_success": wins / max(n, 1)}


# ---------------------------------------------------------------------------- corrector
class Corrector:
    """The scripted human of the interventions (see the module doc)."""

    def __init__(self, cfg: Config) -> None:
        from dexrl.tasks import hifun as hf

        self.cfg = cfg
        self._flat = hf.FlatDemonstrator() if cfg.flat else None

    def reset(self) -> None:
        """A new episode (the flat demonstrator keeps its own skill clock)."""
        if self._flat is not None:
            self._flat.reset()

    def strays(self, env, errors: list[float], activated: bool) -> bool:
        """Does the policy go astray now? ``errors``: the grip errors of this episode so far."""
        c = self.cfg
        err = errors[-1]
        if activated and env.unwrapped.active_steps == 1 and err > c.activation_margin:
            return True  # the skill activated before the hand was there
        k = c.intervene_patience
        return err > c.intervene_distance and len(errors) > k and err >= errors[-1 - k] - 1e-3

    def act(self, env) -> np.ndarray:
        from dexrl.tasks import hifun as hf

        return self._flat(env) if self._flat is not None else hf.demonstrator(env)


# ---------------------------------------------------------------------------- evaluation
def evaluate(env, agent: RLPDAgent, episodes: int, seed: int, flat: bool = False):
    """The deterministic policy, no interventions (:func:`dexrl.tasks.hifun.run_episodes`)."""
    from dexrl.tasks import hifun as hf

    return hf.run_episodes(env, lambda obs, _: to_env(agent.act(obs, deterministic=True), flat),
                           episodes, seed)  # fmt: skip


# ---------------------------------------------------------------------------- the loop
def skill_of(state: dict | None, task: str, model) -> object | None:
    """The frozen residual skill stored in a checkpoint (``state["skill"]``), or None."""
    if not state:
        return None
    from dexrl.learners.rlpd_core import TanhGaussianActor

    actor = TanhGaussianActor(state["obs_dim"], state["act_dim"], tuple(state["hidden_dims"]))
    actor.load_state_dict(state["actor"])
    actor.eval()

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return actor.deterministic(torch.as_tensor(obs, dtype=torch.float32)[None])[0].numpy()

    lo, hi = model.actuator_ctrlrange[7:].T
    return hf.ResidualSkill(hf.load_reference(task), act, float(state["scale"]), lo, hi)


def skill_state(run) -> dict:
    """The residual skill of a ``skill`` run, in the form a coordination checkpoint keeps."""
    from dexrl.runs.lifecycle import Run

    srun = run if hasattr(run, "load_checkpoint") else Run.open(run)
    if srun.cfg.learner.stage != "skill":
        raise ValueError(f"'{srun.dir}' is a {srun.cfg.learner.stage} run, not a skill run")
    ck = srun.load_checkpoint()
    a = ck["agent"]
    return {"actor": a["actor"], "obs_dim": a["obs_dim"], "act_dim": a["act_dim"],
            "hidden_dims": list(srun.cfg.learner.skill_agent.hidden_dims),
            "scale": srun.cfg.learner.skill_env.residual_scale, "task": srun.cfg.learner.task,
            "from": str(srun.dir)}  # fmt: skip


def make_env(run, skill: dict | None = None, perturb: tuple[str, ...] | None = None):
    """The run's HiFun env: its task and env config, with the frozen residual skill ``skill``
    (:func:`skill_state`; None: the run checkpoint's own, else kinesthetic replay)."""
    from dexrl.envs.hifun import FlatHiFunEnv, HiFunEnv

    cfg = run.cfg.task if perturb is None else replace(run.cfg.task, perturb=perturb)
    if run.cfg.learner.flat:
        return FlatHiFunEnv(run.cfg.learner.task, cfg)
    env = HiFunEnv(run.cfg.learner.task, cfg)
    if skill is None and run.checkpoint_path().is_file():
        skill = run.load_checkpoint().get("skill")
    if skill:
        env.skill = skill_of(skill, run.cfg.learner.task, env.model)
    return env


def _buffers_path(run):
    return run.dir / "checkpoints" / "buffers.npz"


def save(run, agent: RLPDAgent, state: dict, online: ReplayBuffer, offline: ReplayBuffer,
         periodic: bool, **extra) -> None:  # fmt: skip
    """The agent and counters (``latest.pt``) and both replay buffers (``buffers.npz``, written
    atomically beside it), so that a killed run resumes where it stopped."""
    import io

    from dexrl.runtime import atomic_write_bytes

    buf = io.BytesIO()
    on, off = online.state_dict(), offline.state_dict()
    np.savez_compressed(buf, **{f"online/{k}": np.asarray(v) for k, v in on.items()},
                        **{f"offline/{k}": np.asarray(v) for k, v in off.items()})  # fmt: skip
    ck = {"agent": agent.state_dict(), **state, **extra}
    run.save_checkpoint(ck)
    atomic_write_bytes(_buffers_path(run), buf.getvalue())
    if periodic:
        run.save_checkpoint(ck, f"model_{state['steps']}")


def _load_buffers(run, online: ReplayBuffer, offline: ReplayBuffer) -> bool:
    path = _buffers_path(run)
    if not path.is_file():
        return False
    z = np.load(path)
    for name, b in (("online", online), ("offline", offline)):
        s = {k.split("/", 1)[1]: z[k] for k in z.files if k.startswith(name + "/")}
        b.load_state_dict({k: (v.item() if v.ndim == 0 else v) for k, v in s.items()})
    return True


def train(run, args) -> int:
    """Warm start (once), then the online loop; logs a row per episode, evaluates every
    ``eval_every`` steps, checkpoints, honours ``--minutes``, resumes from ``latest.pt``."""
    from dexrl.runtime import sigterm_as_interrupt

    cfg: Config = run.cfg.learner
    if cfg.stage == "skill":
        return train_skill(run, args)
    torch.set_num_threads(int(args.threads or 1))
    torch.manual_seed(run.seed)
    resumed = run.checkpoint_path().is_file()
    skill = run.load_checkpoint().get("skill") if resumed else None
    if not resumed and cfg.skill_run:
        skill = skill_state(cfg.skill_run)
        if skill["task"] != cfg.task:
            raise ValueError(f"skill run '{cfg.skill_run}' is for '{skill['task']}', not "
                             f"'{cfg.task}'")  # fmt: skip
    env = make_env(run, skill or {})
    if cfg.bc_demos > 0:
        return train_bc(run, args, env)
    obs_dim, ad, flat = env.observation_space.shape[0], act_dim(cfg), cfg.flat
    acfg = cfg.agent_config()
    agent = RLPDAgent(obs_dim, ad, acfg, seed=run.seed)
    nh = acfg.num_heads
    online = ReplayBuffer(obs_dim, ad, nh, cfg.buffer_size)
    offline = ReplayBuffer(obs_dim, ad, nh, max(cfg.buffer_size // 4, 1000))
    state = {"steps": 0, "episodes": 0, "warm": False, "interventions": 0}
    metrics = run.metrics()
    if run.checkpoint_path().is_file():
        ck = run.load_checkpoint()
        agent.load_state_dict(ck["agent"])
        state.update({k: ck[k] for k in state if k in ck})
        if not _load_buffers(run, online, offline):
            print("dexrl: no replay buffers beside the checkpoint; they start empty", flush=True)
    metrics.truncate_after("steps", state["steps"])
    rng = np.random.default_rng(run.seed + state["steps"])
    end = args.timesteps or cfg.total_steps
    budget = args.minutes * 60 if args.minutes is not None else math.inf
    t0 = time.time()
    t_prev = float(metrics.rows[-1].get("time_s") or 0) if metrics.rows else 0.0
    kind = "flat baseline" if flat else ("multi" if cfg.multi_head else "single") + "-head"
    print(f"dexrl: training hifun/{cfg.task} with RLPD ({kind}, {acfg.num_critics} critics, "
          f"UTD {acfg.utd_ratio}) → {run.dir}"
          + (f" (resumed at {state['steps']} steps)" if state["steps"] else ""), flush=True)  # fmt: skip
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run.dir / "tb"))
    interrupted = False
    corrector = Corrector(cfg)
    env_eval = make_env(run, skill or {})
    with sigterm_as_interrupt():
        try:
            if not state["warm"]:
                if cfg.warm_start == "dmp":
                    demo = record_demo(env, seed=run.seed, flat=flat)
                    warm = dmp_rollouts(env, demo, cfg.dmp_rollouts, 1_000_000 + run.seed,
                                        offline, cfg.streams, cfg.dmp_weights, flat)  # fmt: skip
                else:
                    warm = demonstration_rollouts(env, cfg.dmp_rollouts, 1_000_000 + run.seed,
                                                  offline, cfg.streams, flat)  # fmt: skip
                warm["warm_time_s"] = time.time() - t0
                pre_agent = replace(acfg, bc_weight=cfg.pretrain_bc)
                agent.cfg = pre_agent
                pre = agent.pretrain(offline, cfg.pretrain_steps, rng) if cfg.pretrain_steps else {}
                agent.cfg = replace(acfg, bc_weight=cfg.online_bc)
                ev = evaluate(env, agent, cfg.eval_episodes, 2_000_000, flat)
                row = {"steps": 0, "episodes": 0, "offline_transitions": len(offline),
                       **warm, **{f"pretrain/{k}": v for k, v in pre.items()},
                       **{f"eval/{k}": v for k, v in ev.items()},
                       "time_s": time.time() - t0}  # fmt: skip
                metrics.log(row)
                state["warm"] = True
                save(run, agent, state, online, offline, periodic=False, skill=skill)
                if not args.quiet:
                    kind, ok = ("DMP", warm.get("dmp_success")) if cfg.warm_start == "dmp" else (
                        "demonstration", warm.get("demo_success"))  # fmt: skip
                    print(f"dexrl: warm start: {len(offline)} {kind} transitions, {kind} success "
                          f"{ok:.2f} ({warm['warm_time_s']:.0f} s); after pre-training the "
                          f"policy succeeds {ev['success_rate']:.2f}", flush=True)  # fmt: skip
            agent.cfg = replace(acfg, bc_weight=cfg.online_bc)
            obs, _ = env.reset(seed=run.seed * 7919 + state["episodes"])
            corrector.reset()
            errors, ep_int, ep_steps, take_over, upd = [], 0, 0, 0, {}
            while state["steps"] < end and time.time() - t0 <= budget:
                e = env.unwrapped
                if take_over > 0:
                    a_env, intervened = corrector.act(env), True
                    # it hands back only between skills, never with its own skill under way
                    take_over -= int(flat or e.active_steps == 0)
                else:
                    a_env, intervened = to_env(agent.act(obs), flat), False
                nobs, _, term, trunc, info = env.step(a_env)
                errors.append(info["grip_error"])
                if (not intervened and cfg.interventions and not term
                        and corrector.strays(env, errors, info["activated"])):  # fmt: skip
                    take_over = cfg.intervene_steps
                online.add(obs, to_agent(a_env, flat), rewards_of(info, cfg.streams), nobs,
                           term, intervened)  # fmt: skip
                upd = agent.update(online, offline, rng)
                state["steps"] += 1
                ep_steps += 1
                ep_int += intervened
                obs = nobs
                if term or trunc:
                    state["episodes"] += 1
                    state["interventions"] += ep_int
                    row = {"steps": state["steps"], "episodes": state["episodes"],
                           "success": float(info["success"]), "episode_steps": ep_steps,
                           "intervention_rate": ep_int / ep_steps,
                           "activation_error": info["activation_error"],
                           **{f"train/{k}": v for k, v in upd.items()},
                           "time_s": t_prev + time.time() - t0}  # fmt: skip
                    metrics.log(row)
                    for k, v in row.items():
                        if k != "steps" and isinstance(v, float) and math.isfinite(v):
                            writer.add_scalar(f"hifun/{k}", v, state["steps"])
                    obs, _ = env.reset(seed=run.seed * 7919 + state["episodes"])
                    corrector.reset()
                    errors, ep_int, ep_steps, take_over = [], 0, 0, 0
                if state["steps"] % cfg.eval_every == 0:
                    ev = evaluate(env_eval, agent, cfg.eval_episodes, 2_000_000, flat)
                    metrics.log({"steps": state["steps"], "episodes": state["episodes"],
                                 **{f"eval/{k}": v for k, v in ev.items()},
                                 "time_s": t_prev + time.time() - t0})  # fmt: skip
                    if not args.quiet:
                        print(f"dexrl: {state['steps']} steps, {state['episodes']} episodes | "
                              f"eval success {ev['success_rate']:.2f} | interventions "
                              f"{state['interventions']} | {time.time() - t0:.0f} s", flush=True)  # fmt: skip
                if state["steps"] % cfg.checkpoint_every == 0:
                    save(run, agent, state, online, offline, periodic=True, skill=skill)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            save(run, agent, state, online, offline, periodic=False, skill=skill)
            writer.close()
            env.close()
    print(f"dexrl: {'interrupted; ' if interrupted else ''}saved {state['steps']} steps to "
          f"{run.checkpoint_path()}", flush=True)  # fmt: skip
    return 130 if interrupted else 0


def train_bc(run, args, env) -> int:
    """The BC baseline: ``bc_demos`` successful demonstrations, then ``bc_steps`` of BC (the
    actor alone; the agent's BC term with no Q and no entropy), evaluated and checkpointed.
    A run that has its checkpoint is done (BC has no online phase)."""
    cfg: Config = run.cfg.learner
    torch.set_num_threads(int(args.threads or 1))
    torch.manual_seed(run.seed)
    flat = cfg.flat
    obs_dim, ad = env.observation_space.shape[0], act_dim(cfg)
    agent = RLPDAgent(obs_dim, ad, cfg.agent_config(), seed=run.seed)
    if run.checkpoint_path().is_file():
        print(f"dexrl: {run.dir} is trained already (BC has no online phase)", flush=True)
        return 0
    t0 = time.time()
    demos = ReplayBuffer(obs_dim, ad, 1, cfg.bc_demos * env.unwrapped.cfg.max_steps)
    kept = tried = 0
    while kept < cfg.bc_demos and tried < 3 * cfg.bc_demos:
        rows, ok = demonstrator_episode(env, 6_000_000 + run.seed * 10_000 + tried, flat)
        tried += 1
        if ok:
            kept += 1
            for o, a, _, n, t in rows:
                demos.add(o, to_agent(a, flat), [0.0], n, t)
    rng = np.random.default_rng(run.seed)
    opt = agent.actor_opt
    loss = math.nan
    for _ in range(cfg.bc_steps):
        batch = demos.sample(cfg.agent.batch_size, rng)
        sample, _ = agent.actor.sample(batch["obs"], agent.generator)
        bc = (sample - batch["action"]).pow(2).sum(-1).mean()
        opt.zero_grad(set_to_none=True)
        bc.backward()
        opt.step()
        loss = bc.item()
    ev = evaluate(env, agent, cfg.eval_episodes, 2_000_000, flat)
    run.metrics().log({"steps": 0, "episodes": 0, "bc_demos": kept, "bc_tried": tried,
                       "bc_transitions": len(demos), "bc_loss": loss,
                       **{f"eval/{k}": v for k, v in ev.items()},
                       "time_s": time.time() - t0})  # fmt: skip
    run.save_checkpoint({"agent": agent.state_dict(), "steps": 0, "episodes": 0,
                         "warm": True, "bc_demos": kept})  # fmt: skip
    env.close()
    if not args.quiet:
        print(f"dexrl: BC on {kept} successful demonstrations ({len(demos)} transitions, "
              f"{tried} tried): evaluation success {ev['success_rate']:.2f}; saved "
              f"{run.checkpoint_path()}", flush=True)  # fmt: skip
    return 0


def train_skill(run, args) -> int:
    """The residual SAC hand skill (:class:`dexrl.envs.hifun.HandSkillEnv`): replay seeded
    with ``skill_demos`` kinesthetic-replay episodes (δθ = 0), ``skill_pretrain_steps`` of
    SAC + BC on them, then SAC with ``utd_ratio`` updates per step, sampling 50/50 from the
    demonstrations and its own experience (a BC term on the demonstration rows)."""
    from dexrl.envs.hifun import HandSkillEnv
    from dexrl.runtime import sigterm_as_interrupt

    cfg: Config = run.cfg.learner
    torch.set_num_threads(int(args.threads or 1))
    torch.manual_seed(run.seed)
    env = HandSkillEnv(cfg.task, run.cfg.task, cfg.skill_env)
    od, ad = env.observation_space.shape[0], env.action_space.shape[0]
    agent = RLPDAgent(od, ad, cfg.skill_agent, seed=run.seed)
    online = ReplayBuffer(od, ad, 1, cfg.buffer_size)
    demos = ReplayBuffer(od, ad, 1, max(cfg.skill_demos * cfg.skill_env.max_steps, 1))
    state = {"steps": 0, "episodes": 0, "warm": False}
    metrics = run.metrics()
    if run.checkpoint_path().is_file():
        ck = run.load_checkpoint()
        agent.load_state_dict(ck["agent"])
        state.update({k: ck[k] for k in state if k in ck})
        _load_buffers(run, online, demos)
    metrics.truncate_after("steps", state["steps"])
    rng = np.random.default_rng(run.seed + state["steps"])
    end = args.timesteps or cfg.skill_steps
    budget = args.minutes * 60 if args.minutes is not None else math.inf
    t0 = time.time()
    t_prev = float(metrics.rows[-1].get("time_s") or 0) if metrics.rows else 0.0
    print(f"dexrl: training the hifun/{cfg.task} residual hand skill with SAC → {run.dir}"
          + (f" (resumed at {state['steps']} steps)" if state["steps"] else ""), flush=True)  # fmt: skip
    zero = np.zeros(ad, dtype=np.float32)

    env_eval = HandSkillEnv(cfg.task, run.cfg.task, cfg.skill_env)

    def episode(policy, seed, env=env):
        obs, _ = env.reset(seed=seed)
        ret, info = 0.0, {}
        while True:
            a = policy(obs)
            nobs, r, term, trunc, info = env.step(a)
            yield obs, a, r, nobs, term
            ret += r
            obs = nobs
            if term or trunc:
                break
        episode.last = (ret, bool(info.get("success")), env.steps)

    def evaluate_skill(policy, n):
        wins = []
        for i in range(n):
            for _ in episode(policy, 3_000_000 + i, env_eval):
                pass
            wins.append(episode.last[1])
        return float(np.mean(wins))

    interrupted = False
    with sigterm_as_interrupt():
        try:
            if not state["warm"]:
                for i in range(cfg.skill_demos):
                    for obs, a, r, nobs, term in episode(lambda o: zero, 4_000_000 + i):
                        demos.add(obs, a, [r], nobs, term)
                if cfg.skill_pretrain_steps:
                    agent.cfg = replace(cfg.skill_agent, bc_weight=cfg.pretrain_bc)
                    agent.pretrain(demos, cfg.skill_pretrain_steps, rng)
                replay = evaluate_skill(lambda o: zero, cfg.eval_episodes)
                metrics.log({"steps": 0, "episodes": 0, "eval/success_rate": replay,
                             "time_s": time.time() - t0})  # fmt: skip
                state["warm"] = True
                if not args.quiet:
                    print(f"dexrl: {len(demos)} demonstration transitions; kinesthetic replay "
                          f"succeeds {replay:.2f}", flush=True)  # fmt: skip
            while state["steps"] < end and time.time() - t0 <= budget:
                for obs, a, r, nobs, term in episode(
                    agent.act, run.seed * 7919 + state["episodes"]
                ):
                    online.add(obs, a, [r], nobs, term)
                    upd = agent.update(online, demos, rng)
                    state["steps"] += 1
                    if state["steps"] % cfg.eval_every == 0:
                        ev = evaluate_skill(lambda o: agent.act(o, deterministic=True),
                                            cfg.eval_episodes)  # fmt: skip
                        metrics.log({"steps": state["steps"], "episodes": state["episodes"],
                                     "eval/success_rate": ev, "time_s": t_prev + time.time() - t0})  # fmt: skip
                        if not args.quiet:
                            print(f"dexrl: {state['steps']} steps | skill eval success {ev:.2f}"
                                  f" | {time.time() - t0:.0f} s", flush=True)  # fmt: skip
                    if state["steps"] % cfg.checkpoint_every == 0:
                        save(run, agent, state, online, demos, periodic=True)
                    if state["steps"] >= end:
                        break
                state["episodes"] += 1
                ret, win, n = episode.last
                metrics.log({"steps": state["steps"], "episodes": state["episodes"],
                             "success": float(win), "episode_steps": n, "return": ret,
                             **{f"train/{k}": v for k, v in upd.items()},
                             "time_s": t_prev + time.time() - t0})  # fmt: skip
        except KeyboardInterrupt:
            interrupted = True
        finally:
            save(run, agent, state, online, demos, periodic=False)
            env.close()
            env_eval.close()
    print(f"dexrl: {'interrupted; ' if interrupted else ''}saved {state['steps']} steps to "
          f"{run.checkpoint_path()}", flush=True)  # fmt: skip
    return 130 if interrupted else 0


class Actor:
    """A trained coordination policy: ``act(obs) -> env action`` (deterministic)."""

    def __init__(self, agent: RLPDAgent, flat: bool = False) -> None:
        self.agent, self.flat = agent, flat
        self.checkpoint_info: dict[str, int] = {}

    def act(self, obs: np.ndarray) -> np.ndarray:
        return to_env(self.agent.act(obs, deterministic=True), self.flat)


def load_actor(run, env=None, checkpoint=None) -> Actor:
    """The deterministic coordination policy of a run's checkpoint (its env, with the frozen
    skill the run used: :func:`make_env`)."""
    ck = run.load_checkpoint(checkpoint)
    cfg: Config = run.cfg.learner
    if cfg.stage != "coordination":
        raise ValueError(f"'{run.dir}' is a {cfg.stage} run: its policy is a hand skill, "
                         f"used by a coordination run (learner.skill_run)")  # fmt: skip
    from dexrl.envs.hifun import OBS_DIM

    agent = RLPDAgent(OBS_DIM, act_dim(cfg), cfg.agent_config())
    agent.load_state_dict(ck["agent"])
    actor = Actor(agent, cfg.flat)
    actor.checkpoint_info = {"steps": int(ck.get("steps", 0))}
    return actor


def export_main(run, out_dir, argv: list[str]) -> int:
    """``dexrl export RUN``: the deterministic actor as TorchScript, obs [B, 62] → agent
    action [B, 7] in [−1, 1] (α = (a₇ + 1)/2) (``RUN/export/hifun_actor.pt``, ``--out``)."""
    from pathlib import Path

    p = argparse.ArgumentParser(prog="dexrl export RUN", description=export_main.__doc__)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    actor = load_actor(run).agent.actor

    class _Det(torch.nn.Module):
        def __init__(self, actor):
            super().__init__()
            self.actor = actor

        def forward(self, obs):
            return self.actor.deterministic(obs)

    from dexrl.envs.hifun import OBS_DIM

    traced = torch.jit.trace(_Det(actor).eval(), torch.zeros(1, OBS_DIM))
    out = Path(a.out) if a.out else Path(out_dir) / "export" / "hifun_actor.pt"
    out.parent.mkdir(parents=True, exist_ok=True)
    traced.save(str(out))
    print(f"dexrl export: {out}")
    return 0
