"""rsl_rl PPO (LSTM actor, asymmetric critic) and its training loop, for every task on the
batched env (docs/tasks/reorient.md "Learner").

dexrl does not reimplement PPO: :func:`train_cfg` turns a :class:`Config` into rsl_rl's
``train_cfg`` dict, and :func:`make_ppo` builds rsl_rl's ``PPO`` (models, storage, optimiser)
from it. The actor is ``RNNModel`` (LSTM → MLP) on the observation group ``policy``; the
critic sees the privileged group ``critic`` (an MLP, or an LSTM → MLP with ``critic_rnn``).
:func:`train` is the loop, top to bottom: act → step → store → returns → update → log →
checkpoint; data-parallel under ``torchrun`` through rsl_rl's multi-GPU path.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass

import torch
from rsl_rl.algorithms import PPO


@dataclass(frozen=True)
class Config:
    """Learner and rollout parameters; the defaults are the paper's."""

    num_envs: int = 4096
    """Parallel worlds."""
    num_steps_per_env: int = 24
    """Rollout length per env per iteration (also the truncated-BPTT length of the LSTM)."""
    max_iterations: int = 5000
    """Total iterations of a run (a resumed run continues up to this count)."""
    rnn_type: str = "lstm"
    """Recurrent layer of the actor: "lstm" or "gru" ("none": a plain MLP actor)."""
    rnn_hidden_dim: int = 1024
    """Hidden units of the actor's recurrent layer."""
    rnn_num_layers: int = 1
    """Stacked recurrent layers."""
    actor_hidden_dims: tuple[int, ...] = (512,)
    """MLP after the recurrent layer."""
    critic_hidden_dims: tuple[int, ...] = (1024, 512)
    """Critic MLP (after the critic's recurrent layer when ``critic_rnn``)."""
    critic_rnn: bool = False
    """Give the critic its own LSTM (the critic group is full state, so an MLP suffices)."""
    activation: str = "relu"
    """Activation of the MLPs (the paper: ReLU)."""
    obs_normalization: bool = True
    """Running mean/std normalisation of each model's inputs (stored in checkpoints)."""
    init_std: float = 1.0
    """Initial standard deviation of the Gaussian policy (actions live in [−1, 1])."""
    learn_std: bool = True
    """Learn the std (rsl_rl's default); False keeps it at ``init_std`` for the whole run (the
    pen-spinning recipe: a learned std drifted and the pen was dropped or never turned)."""
    learning_rate: float = 3e-4
    """Adam learning rate (the start value when ``schedule`` is "adaptive")."""
    schedule: str = "fixed"
    """"fixed" or "adaptive" (rsl_rl: the lr follows ``desired_kl``)."""
    desired_kl: float = 0.01
    """Target KL per update for the adaptive schedule."""
    clip_param: float = 0.2
    """PPO ratio clip (also the value clip)."""
    entropy_coef: float = 0.01
    """Entropy bonus."""
    value_loss_coef: float = 1.0
    """Weight of the value loss."""
    clipped_value_loss: bool = True
    """Clip value updates to ±clip_param (absolute units, so it needs returns of order 1)."""
    reward_scale: float = 0.01
    """Rewards are multiplied by this before PPO sees them (rl_games' Shadow-hand setting,
    0.01): with a +250 success bonus, unscaled returns are in the hundreds and rsl_rl's clipped
    value loss (±clip_param per update) could barely move the critic. Logged rewards are
    unscaled."""
    gamma: float = 0.99
    """Discount."""
    lam: float = 0.95
    """GAE λ."""
    num_learning_epochs: int = 5
    """Passes over a rollout per iteration."""
    num_mini_batches: int = 4
    """Mini-batches per epoch (split over envs for recurrent models)."""
    max_grad_norm: float = 1.0
    """Gradient-norm clip."""
    save_interval: int = 50
    """Iterations between periodic checkpoints (``latest.pt`` is written every iteration)."""

    def __post_init__(self) -> None:
        if self.rnn_type not in ("lstm", "gru", "none"):
            raise ValueError(f"rnn_type must be 'lstm', 'gru' or 'none', got {self.rnn_type!r}")
        if self.schedule not in ("fixed", "adaptive"):
            raise ValueError(f"schedule must be 'fixed' or 'adaptive', got {self.schedule!r}")
        for name in ("num_envs", "num_steps_per_env", "max_iterations", "rnn_hidden_dim"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.num_mini_batches < 1 or self.num_mini_batches > self.num_envs:
            raise ValueError(
                f"num_mini_batches must be in [1, num_envs={self.num_envs}] (recurrent mini-batches "
                f"split the envs), got {self.num_mini_batches}"
            )
        if not 0 < self.learning_rate < 1 or self.init_std <= 0:
            raise ValueError("learning_rate must be in (0, 1) and init_std > 0")


PRESETS: dict[str, Config] = {
    # the paper (docs/tasks/reorient.md): LSTM 1024 → FC 512, 4096 envs, 24 steps per env per iteration; a GPU's job
    "paper": Config(),
    # sized by measurement on a 2-core CPU: 256 envs × 64 steps (the update stays small against
    # simulation), a small LSTM, the paper's fixed lr 3e-4 (a KL-adaptive lr fell to its floor
    # of 1e-5 and nothing was learned), no entropy bonus (one made the std grow), reward scale
    # 0.01. With the target curriculum of the cpu task preset, 15 minutes
    # (3.5 M steps) did not yet beat a random policy (bench/learn_reorient.py): a start, not a
    # recipe that learns on a laptop
    "cpu": Config(
        num_envs=256,
        num_steps_per_env=64,
        max_iterations=100000,
        rnn_hidden_dim=128,
        actor_hidden_dims=(256, 128),
        critic_hidden_dims=(256, 128),
        init_std=0.5,
        learning_rate=3e-4,
        schedule="fixed",
        num_learning_epochs=5,
        num_mini_batches=4,
        # an entropy bonus made the std grow and no skill appear in short CPU runs; rl_games'
        # Shadow-hand config uses none either
        entropy_coef=0.0,
        save_interval=25,
    ),
}


def train_cfg(cfg: Config, multi_gpu: dict | None = None) -> dict:
    """Config → rsl_rl ``train_cfg`` (actor on ``policy``, critic on ``critic``)."""
    actor = {
        "class_name": "RNNModel",
        "hidden_dims": list(cfg.actor_hidden_dims),
        "activation": cfg.activation,
        "obs_normalization": cfg.obs_normalization,
        "rnn_type": cfg.rnn_type,
        "rnn_hidden_dim": cfg.rnn_hidden_dim,
        "rnn_num_layers": cfg.rnn_num_layers,
        "distribution_cfg": {
            "class_name": "GaussianDistribution",
            "init_std": cfg.init_std,
            "std_type": "log",
            "learn_std": cfg.learn_std,
        },
    }
    critic = {
        "class_name": "RNNModel" if cfg.critic_rnn else "MLPModel",
        "hidden_dims": list(cfg.critic_hidden_dims),
        "activation": cfg.activation,
        "obs_normalization": cfg.obs_normalization,
    }
    if cfg.rnn_type == "none":
        actor["class_name"] = "MLPModel"
        for k in ("rnn_type", "rnn_hidden_dim", "rnn_num_layers"):
            actor.pop(k)
    if cfg.critic_rnn and cfg.rnn_type != "none":
        critic.update(rnn_type=cfg.rnn_type, rnn_hidden_dim=cfg.rnn_hidden_dim, rnn_num_layers=1)
    return {
        "num_steps_per_env": cfg.num_steps_per_env,
        "save_interval": cfg.save_interval,
        "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
        "actor": actor,
        "critic": critic,
        "algorithm": {
            "class_name": "PPO",
            "num_learning_epochs": cfg.num_learning_epochs,
            "num_mini_batches": cfg.num_mini_batches,
            "clip_param": cfg.clip_param,
            "gamma": cfg.gamma,
            "lam": cfg.lam,
            "value_loss_coef": cfg.value_loss_coef,
            "entropy_coef": cfg.entropy_coef,
            "learning_rate": cfg.learning_rate,
            "max_grad_norm": cfg.max_grad_norm,
            "use_clipped_value_loss": cfg.clipped_value_loss,
            "schedule": cfg.schedule,
            "desired_kl": cfg.desired_kl,
        },
        "multi_gpu": multi_gpu,
        "check_for_nan": True,
    }


def make_ppo(env, cfg: Config, device: str = "cpu", multi_gpu: dict | None = None) -> PPO:
    """rsl_rl's PPO for ``env`` (an rsl_rl VecEnv with groups ``policy``/``critic``)."""
    obs = env.get_observations()
    with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints both models
        return PPO.construct_algorithm(obs, env, train_cfg(cfg, multi_gpu), str(device))


PPOConfig = Config  # the name earlier scripts import


# ---------------------------------------------------------------------------------- envs
def make_env(run, num_envs: int, seed: int, *, threads: int = 0, backend="cpu", device="cpu",
             task_cfg=None):  # fmt: skip
    """The rsl_rl VecEnv of a run's task, hand and config (``task_cfg`` overrides it)."""
    from dexrl import registry
    from dexrl.envs.adapters import RslVecEnv

    cfg = run.cfg.task if task_cfg is None else task_cfg
    env = registry.make_env(run.task, num_envs, run.hand, cfg, seed=seed, nthread=threads,
                            backend=backend, device=device)  # fmt: skip
    return RslVecEnv(env)


# ---------------------------------------------------------------------------------- train
LOAD_ALL = {"actor": True, "critic": True, "optimizer": True}


def algorithm(env, cfg: Config, device="cpu", multi_gpu=None):
    """PPO for ``env`` as the shared loop drives it (:mod:`dexrl.learners.rsl_loop`)."""
    from dexrl.learners.rsl_loop import Algorithm

    alg = make_ppo(env, cfg, device, multi_gpu)
    return Algorithm(
        alg, LOAD_ALL, synced=alg.actor, banner="training PPO", reward_scale=cfg.reward_scale,
        figures=lambda: {"action_std": float(alg.get_policy().output_std.detach().mean())},
    )  # fmt: skip


SHAPED = (
    "rnn_type",
    "rnn_hidden_dim",
    "rnn_num_layers",
    "critic_rnn",
    "activation",
    "obs_normalization",
)
"""Settings that change a model's layers in ways :func:`fork_checkpoint` cannot carry."""


def fork_checkpoint(ck: dict, before: Config, after: Config, seed: int = 0) -> dict:
    """A fork's checkpoint under the learner config ``after`` (the source's: ``before``).

    Unchanged unless a hidden width changed: then the actor's or critic's MLP is widened
    without changing what it computes (:mod:`dexrl.learners.widen`), and Adam's moments with
    it, so the fork goes on from the trained policy with more units. Narrower or fewer layers,
    or another recurrent layer or activation, are refused: the trained weights would not fit."""
    from dexrl.learners import widen

    changed = [k for k in SHAPED if getattr(before, k) != getattr(after, k)]
    wider = {m: tuple(getattr(after, f"{m}_hidden_dims")) for m in ("actor", "critic")
             if tuple(getattr(before, f"{m}_hidden_dims"))
             != tuple(getattr(after, f"{m}_hidden_dims"))}  # fmt: skip
    if changed:
        raise ValueError(f"--set {', '.join(changed)} changes the networks' layers: the "
                         f"checkpoint's weights would not fit; start a new run instead")  # fmt: skip
    if not wider:
        return ck
    gen = torch.Generator().manual_seed(int(seed) + int(ck.get("iteration", 0)))
    out = dict(ck)
    for m, dims in wider.items():
        try:
            out[f"{m}_state_dict"] = widen.widen(ck[f"{m}_state_dict"], dims, gen)
        except ValueError as e:
            raise ValueError(f"--set {m}_hidden_dims: {e}") from None

    def params(c):  # the optimiser's order: the actor's parameters, then the critic's
        return [sd[k] for sd in (c["actor_state_dict"], c["critic_state_dict"])
                for k in sd if "obs_normalizer." not in k]  # fmt: skip

    out["optimizer_state_dict"] = widen.carry_optimizer(ck["optimizer_state_dict"], params(ck),
                                                        params(out))  # fmt: skip
    return out


def load_actor(run, env, checkpoint: str | None = None):
    """The trained actor (rsl_rl model) of ``run`` for ``env``, in eval mode."""
    from dataclasses import replace

    from dexrl.learners import rsl_loop

    ck = run.load_checkpoint(checkpoint)
    algo = algorithm(env, replace(run.cfg.learner, num_envs=env.num_envs, num_mini_batches=1))
    rsl_loop.restore(algo, env, ck, rng=False, task_state=False)
    algo.alg.eval_mode()
    actor = algo.alg.get_policy()
    actor.checkpoint_info = {"iteration": ck["iteration"], "env_steps": ck["env_steps"]}
    return actor


def train(run, args) -> int:
    """PPO on ``run`` (a :class:`dexrl.runs.lifecycle.Run`): the shared rsl_rl loop."""
    from dexrl.learners import rsl_loop

    cfg: Config = run.cfg.learner

    def build(env, device, multi_gpu):
        algo = algorithm(env, cfg, device, multi_gpu)
        algo.banner = f"training {run.task} on '{run.hand}' with PPO"
        return algo

    return rsl_loop.train(run, args, cfg, make_env, build)


def export_main(run, out_dir, argv: list[str]) -> int:
    """``dexrl export``: TorchScript + ONNX of the actor (:mod:`dexrl.learners.rsl_export`)."""
    from dexrl.learners.rsl_export import export_main as _export

    return _export(run, out_dir, argv)
