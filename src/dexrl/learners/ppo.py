"""PPO with an LSTM actor and an asymmetric critic, on rsl_rl (SPEC.md §1 "Learner").

dexrl does not reimplement PPO: :func:`train_cfg` turns a :class:`PPOConfig` into rsl_rl's
``train_cfg`` dict, and :func:`make_ppo` builds rsl_rl's ``PPO`` (models, storage, optimiser)
from it. The actor is ``RNNModel`` (LSTM → MLP) on the observation group ``policy``; the
critic sees the privileged group ``critic`` (an MLP, or an LSTM → MLP with ``critic_rnn``).
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import asdict, dataclass, fields, replace

import torch
from rsl_rl.algorithms import PPO


@dataclass(frozen=True)
class PPOConfig:
    """Learner and rollout parameters; the defaults are the paper's (SPEC.md §1)."""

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
    """Activation of the MLPs (SPEC.md §1: ReLU)."""
    obs_normalization: bool = True
    """Running mean/std normalisation of each model's inputs (stored in checkpoints)."""
    init_std: float = 1.0
    """Initial standard deviation of the Gaussian policy (actions live in [−1, 1])."""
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


PRESETS: dict[str, PPOConfig] = {
    # SPEC.md §1: LSTM 1024 → FC 512, 4096 envs, 24 steps per env per iteration; a GPU's job
    "paper": PPOConfig(),
    # sized by measurement on a 2-core CPU: 256 envs × 64 steps (the update stays small against
    # simulation), a small LSTM, the paper's fixed lr 3e-4 (a KL-adaptive lr fell to its floor
    # of 1e-5 and nothing was learned), no entropy bonus (one made the std grow), reward scale
    # 0.01. With the target curriculum of the cpu task preset (runs/reorient.py), 15 minutes
    # (3.5 M steps) did not yet beat a random policy (bench/learn_reorient.py): a start, not a
    # recipe that learns on a laptop
    "cpu": PPOConfig(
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


def preset(name: str) -> PPOConfig:
    """A named preset; unknown names raise, listing the valid ones."""
    if name not in PRESETS:
        raise KeyError(f"unknown preset '{name}'; valid presets: {', '.join(PRESETS)}")
    return PRESETS[name]


def config_from_dict(d: dict) -> PPOConfig:
    """Inverse of ``asdict`` (lists back to tuples; unknown keys ignored)."""
    names = {f.name for f in fields(PPOConfig)}
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items() if k in names}
    return replace(PPOConfig(), **kw)


def train_cfg(cfg: PPOConfig) -> dict:
    """PPOConfig → rsl_rl ``train_cfg`` (actor on ``policy``, critic on ``critic``)."""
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
        "multi_gpu": None,
        "check_for_nan": True,
    }


def make_ppo(env, cfg: PPOConfig, device: str = "cpu") -> PPO:
    """rsl_rl's PPO for ``env`` (an rsl_rl VecEnv with groups ``policy``/``critic``)."""
    obs = env.get_observations()
    with contextlib.redirect_stdout(io.StringIO()):  # rsl_rl prints both models
        return PPO.construct_algorithm(obs, env, train_cfg(cfg), device)


def act_deterministic(policy: torch.nn.Module, obs) -> torch.Tensor:
    """obs TensorDict [N, …] → mean actions [N, A] (the recurrent state advances)."""
    return policy(obs, stochastic_output=False)


def as_dict(cfg: PPOConfig) -> dict:
    return asdict(cfg)
