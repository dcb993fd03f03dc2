"""Off-policy core for HiFun (hierarchical arm–hand manipulation): SAC / RLPD with a
multi-head ensemble critic and intervention-weighted behaviour cloning (IAW).

Written here: no maintained library offers RLPD (Ball et al. 2023, "Efficient Online
Reinforcement Learning with Offline Data") or a multi-head critic whose heads keep separate TD
targets, so this module implements both in plain PyTorch. It knows no environment: it works on
flat float32 tensors, observations ``[B, O]`` and actions ``[B, A]`` in ``[-1, 1]``.

- **RLPD settings** come from the RLPD paper, which the HiFun paper uses but does not restate:
  every batch is drawn 50/50 from the offline and the online buffer (``offline_ratio=0.5``),
  the critic is an ensemble of 10 (``num_critics``) with LayerNorm after each hidden layer
  (``critic_layer_norm``), the TD target takes the min over a random subset of 2 target critics
  (``critic_subsample``), and the critic makes 20 updates per environment step
  (``utd_ratio``). One head (``heads=("task",)``) and ``offline_ratio=0`` is plain SAC with a
  critic ensemble.
- **Multi-head critic** (HiFun): the reward is split into streams (``heads``, e.g. ``nav`` for
  the arm and ``mod`` for the hand); every head has its own Q output and its own TD target,
  heads are never summed for the target. The actor maximises ``Σ_h Q_h(s, a_h) − α log π``
  where ``a_h`` is the sampled action with gradients stopped on the dims not in
  ``head_action_dims[h]``: the same action values, but the arm's Q only steers the arm's dims
  and the hand's Q only the hand's, so one stream's critic error does not push the other
  stream's action.
- **SAC + BC** (offline pre-training, the DMP warm start): ``bc_weight`` adds an MSE between
  the deterministic action ``π̄(s) = tanh(μ(s))`` and the stored action on the offline rows of
  the batch.
- **IAW** (intervention-weighted BC, HiFun): on rows with ``intervened=True`` the actor also
  regresses toward the human action ``a^I`` with weights ``w = σ(Norm(A^I) / τ_I)``,
  ``A^I = min_i Q̂_i(s, a^I) − min_i Q̂_i(s, π̄(s))`` from the *target* ensemble (min over all
  members, ``Q̂ = Σ_h Q_h``), ``Norm`` a standardisation over the batch's intervened rows. An
  intervention that the critic judges better than the policy's own action counts more. The
  loss is ``intervention_bc_weight · mean(w · ‖π̄(s) − a^I‖²)``: an MSE on the deterministic
  action rather than a log-likelihood of ``a^I`` because ``tanh`` makes the log-likelihood
  of actions near ±1 blow up, and the deterministic action is what is deployed.

Randomness: buffer sampling uses the ``numpy.random.Generator`` passed to :meth:`update`;
action noise and the critic subset use the agent's own ``torch.Generator``, saved in
:meth:`RLPDAgent.state_dict`, so that a resumed run (agent, buffers and the caller's ``rng``
restored) continues bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0
"""Clamp of the actor's log standard deviation (SAC's usual bounds)."""

INTERVENTION_WEIGHTINGS = ("iaw", "uniform", "none")


# ----------------------------------------------------------------------------------- config
@dataclass(frozen=True)
class RLPDConfig:
    """SAC / RLPD settings; the defaults are RLPD's (Ball et al. 2023) and HiFun's heads."""

    hidden_dims: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the actor and of every critic."""
    num_critics: int = 10
    """Critic ensemble size E (RLPD: 10)."""
    critic_subsample: int = 2
    """The TD target takes the min over this many randomly chosen target critics (RLPD: 2)."""
    critic_layer_norm: bool = True
    """LayerNorm after each hidden linear layer of the critics (RLPD: on)."""
    utd_ratio: int = 20
    """Critic updates per :meth:`RLPDAgent.update` call, i.e. per env step (RLPD: 20)."""
    batch_size: int = 256
    offline_ratio: float = 0.5
    """Share of each batch drawn from the offline buffer when it is non-empty (RLPD: 0.5)."""
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    temp_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    """Polyak rate of the target critics, applied after every critic update."""
    init_temperature: float = 1.0
    target_entropy: float | None = None
    """Entropy the temperature is tuned toward; None: −A/2 (RLPD's choice)."""
    backup_entropy: bool = True
    """Subtract ``α log π(a'|s')`` in the TD target (soft Bellman backup)."""
    heads: tuple[str, ...] = ("nav", "mod")
    """Reward streams, one Q head each; ``("task",)`` is plain SAC / RLPD."""
    head_action_dims: dict[str, tuple[int, ...]] | None = None
    """Head → action dims whose gradient flows into that head's Q in the actor loss (e.g.
    ``{"nav": (0, 1, 2, 3, 4, 5), "mod": (6,)}``); None: every dim for every head. Indices are
    checked against the action size when the agent is built."""
    bc_weight: float = 0.0
    """Weight of the BC loss on offline rows ("SAC + BC" pre-training); 0: none."""
    intervention_weighting: str = "iaw"
    """``iaw`` (σ of the standardised advantage), ``uniform`` (w = 1) or ``none`` (no term)."""
    iaw_temperature: float = 1.0
    """τ_I in ``w = σ(Norm(A^I) / τ_I)``."""
    intervention_bc_weight: float = 1.0
    bc_sampled: bool = False
    """The BC and intervention-BC terms on the *sampled* (reparameterised) action instead of
    the deterministic one: E‖tanh(μ + σε) − a‖² = the mean's error plus a variance term, so
    imitation also shrinks the policy's noise where the demonstrations agree (on the mean
    alone, the entropy bonus keeps σ near 1 and a sampled α fires the skill anywhere)."""
    grad_clip: float | None = None
    """Max global gradient norm of the actor and critic updates; None: no clipping."""

    def __post_init__(self) -> None:
        # normalise lists (from JSON / YAML) into tuples so the config stays immutable
        object.__setattr__(self, "hidden_dims", tuple(self.hidden_dims))
        object.__setattr__(self, "heads", tuple(self.heads))
        if not self.hidden_dims or any(
            not isinstance(h, int) or isinstance(h, bool) or h < 1 for h in self.hidden_dims
        ):
            raise ValueError(
                f"hidden_dims must be a non-empty tuple of positive ints, got {self.hidden_dims}"
            )
        for name in ("num_critics", "utd_ratio", "batch_size", "critic_subsample"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        if self.critic_subsample > self.num_critics:
            raise ValueError(
                f"critic_subsample must be in [1, num_critics={self.num_critics}], "
                f"got {self.critic_subsample}"
            )
        if not 0.0 <= self.offline_ratio <= 1.0:
            raise ValueError(f"offline_ratio must be in [0, 1], got {self.offline_ratio}")
        for name in ("actor_lr", "critic_lr", "temp_lr", "init_temperature", "iaw_temperature"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {self.gamma}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"tau must be in (0, 1], got {self.tau}")
        if self.target_entropy is not None and not math.isfinite(self.target_entropy):
            raise ValueError(f"target_entropy must be None or finite, got {self.target_entropy}")
        for name in ("bc_weight", "intervention_bc_weight"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise ValueError(f"grad_clip must be None or > 0, got {self.grad_clip}")
        if self.intervention_weighting not in INTERVENTION_WEIGHTINGS:
            raise ValueError(
                f"intervention_weighting must be one of {INTERVENTION_WEIGHTINGS}, "
                f"got {self.intervention_weighting!r}"
            )
        if not self.heads or any(not isinstance(h, str) or not h for h in self.heads):
            raise ValueError(f"heads must be a non-empty tuple of names, got {self.heads}")
        if len(set(self.heads)) != len(self.heads):
            raise ValueError(f"heads must be unique, got {self.heads}")
        if self.head_action_dims is not None:
            if not isinstance(self.head_action_dims, Mapping):
                raise ValueError(
                    f"head_action_dims must be None or a dict head -> dims, "
                    f"got {self.head_action_dims!r}"
                )
            if set(self.head_action_dims) != set(self.heads):
                raise ValueError(
                    f"head_action_dims must have one entry per head {self.heads}, "
                    f"got keys {tuple(self.head_action_dims)}"
                )
            norm: dict[str, tuple[int, ...]] = {}
            for h in self.heads:
                dims = tuple(self.head_action_dims[h])
                if (
                    not dims
                    or any(not isinstance(d, int) or isinstance(d, bool) or d < 0 for d in dims)
                    or len(set(dims)) != len(dims)
                ):
                    raise ValueError(
                        f"head_action_dims[{h!r}] must be a non-empty tuple of distinct "
                        f"action indices >= 0, got {dims}"
                    )
                norm[h] = dims
            object.__setattr__(self, "head_action_dims", norm)

    @property
    def num_heads(self) -> int:
        return len(self.heads)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# ----------------------------------------------------------------------------------- buffer
class ReplayBuffer:
    """A numpy ring buffer of transitions (obs, action, per-head rewards, next_obs, terminal,
    intervened).

    ``terminal`` is a true termination (no bootstrap), not a time-limit truncation: a
    truncated step is stored with ``terminal=False`` so that the TD target still bootstraps.
    Once full, new transitions overwrite the oldest.
    """

    _FIELDS = ("obs", "action", "rewards", "next_obs", "terminal", "intervened")

    def __init__(self, obs_dim: int, act_dim: int, num_heads: int, capacity: int) -> None:
        for name, v in (("obs_dim", obs_dim), ("act_dim", act_dim), ("num_heads", num_heads),
                        ("capacity", capacity)):  # fmt: skip
            if int(v) < 1:
                raise ValueError(f"{name} must be >= 1, got {v}")
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.num_heads, self.capacity = int(num_heads), int(capacity)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.action = np.zeros((capacity, act_dim), np.float32)
        self.rewards = np.zeros((capacity, num_heads), np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.terminal = np.zeros(capacity, bool)
        self.intervened = np.zeros(capacity, bool)
        self.ptr = 0
        """Index the next transition is written to."""
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, obs, action, rewards, next_obs, terminal, intervened=False) -> None:
        """Store one transition (``obs`` [O]) or a batch (``obs`` [N, O]); numpy, torch or
        lists. ``rewards`` is [H] / [N, H] (a scalar or [N] when there is one head);
        ``terminal`` and ``intervened`` are scalars (broadcast over the batch) or [N]."""
        obs = _np(obs)
        single = obs.ndim == 1
        obs = obs.reshape(-1, self.obs_dim)
        n = obs.shape[0]
        action = _np(action).reshape(n, self.act_dim)
        next_obs = _np(next_obs).reshape(n, self.obs_dim)
        rewards = _np(rewards)
        if rewards.size != n * self.num_heads:
            raise ValueError(
                f"rewards must hold {self.num_heads} value(s) per transition "
                f"({'one' if single else n} transition(s)), got shape {rewards.shape}"
            )
        rewards = rewards.reshape(n, self.num_heads)
        terminal = np.broadcast_to(np.asarray(_np(terminal, None), bool).reshape(-1), (n,))
        intervened = np.broadcast_to(np.asarray(_np(intervened, None), bool).reshape(-1), (n,))
        if n > self.capacity:  # only the last `capacity` rows would survive anyway
            c = n = self.capacity
            obs, action, rewards, next_obs = obs[-c:], action[-c:], rewards[-c:], next_obs[-c:]
            terminal, intervened = terminal[-c:], intervened[-c:]
        idx = (self.ptr + np.arange(n)) % self.capacity
        self.obs[idx], self.action[idx], self.rewards[idx] = obs, action, rewards
        self.next_obs[idx], self.terminal[idx], self.intervened[idx] = (
            next_obs,
            terminal,
            intervened,
        )
        self.ptr = int((self.ptr + n) % self.capacity)
        self.size = min(self.size + n, self.capacity)

    def sample_indices(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        if self.size == 0:
            raise ValueError("cannot sample from an empty ReplayBuffer")
        return rng.integers(0, self.size, size=batch_size)

    def gather(
        self, idx: np.ndarray, device: torch.device | str = "cpu"
    ) -> dict[str, torch.Tensor]:
        """Rows ``idx`` as tensors: obs, action, rewards [N, H], next_obs (float32),
        terminal (float32 0/1, ready as a mask) and intervened (bool)."""
        out = {
            "obs": self.obs[idx], "action": self.action[idx], "rewards": self.rewards[idx],
            "next_obs": self.next_obs[idx], "terminal": self.terminal[idx].astype(np.float32),
            "intervened": self.intervened[idx],
        }  # fmt: skip
        return {k: torch.as_tensor(v, device=device) for k, v in out.items()}

    def sample(
        self, batch_size: int, rng: np.random.Generator, device: torch.device | str = "cpu"
    ) -> dict[str, torch.Tensor]:
        """``batch_size`` transitions drawn uniformly with replacement (see :meth:`gather`)."""
        return self.gather(self.sample_indices(batch_size, rng), device)

    def state_dict(self) -> dict[str, Any]:
        """The filled rows and the write pointer; :meth:`load_state_dict` restores the buffer
        exactly (the rows beyond ``size`` are never read, so they are not stored)."""
        s = self.size
        return {
            "obs_dim": self.obs_dim, "act_dim": self.act_dim, "num_heads": self.num_heads,
            "capacity": self.capacity, "ptr": self.ptr, "size": s,
            **{k: getattr(self, k)[:s].copy() for k in self._FIELDS},
        }  # fmt: skip

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        dims = (self.obs_dim, self.act_dim, self.num_heads, self.capacity)
        theirs = tuple(int(state[k]) for k in ("obs_dim", "act_dim", "num_heads", "capacity"))
        if theirs != dims:
            raise ValueError(
                f"buffer state has (obs_dim, act_dim, num_heads, capacity) = {theirs}, "
                f"this buffer {dims}"
            )
        s = int(state["size"])
        for k in self._FIELDS:
            arr = getattr(self, k)
            arr[:] = 0
            arr[:s] = np.asarray(state[k])
        self.size, self.ptr = s, int(state["ptr"])

    def save(self, path: str) -> None:
        """Write :meth:`state_dict` to ``path`` (``np.savez_compressed``; numpy adds ``.npz``
        when the name lacks it)."""
        np.savez_compressed(path, **{k: np.asarray(v) for k, v in self.state_dict().items()})

    def load(self, path: str) -> None:
        with np.load(path) as data:
            self.load_state_dict({k: data[k] for k in data.files})

    @classmethod
    def from_file(cls, path: str) -> ReplayBuffer:
        """A buffer of the stored dimensions, loaded from ``path``."""
        with np.load(path) as data:
            buf = cls(*(int(data[k]) for k in ("obs_dim", "act_dim", "num_heads", "capacity")))
            buf.load_state_dict({k: data[k] for k in data.files})
        return buf


def _np(x, dtype=np.float32) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=dtype)


def sample_mixed(
    online: ReplayBuffer,
    offline: ReplayBuffer | None,
    batch_size: int,
    offline_ratio: float,
    rng: np.random.Generator,
    device: torch.device | str = "cpu",
) -> dict[str, torch.Tensor]:
    """A batch with ``round(offline_ratio · batch_size)`` rows from ``offline`` (when it is
    given and non-empty) and the rest from ``online``; all rows from ``offline`` when
    ``online`` is empty. Offline rows come first; ``batch["offline"]`` (bool) marks them, for
    the BC term."""
    has_off = offline is not None and len(offline) > 0
    if len(online) == 0 and not has_off:
        raise ValueError("both replay buffers are empty")
    if not has_off:
        n_off = 0
    elif len(online) == 0:
        n_off = batch_size
    else:
        n_off = int(round(offline_ratio * batch_size))
    parts = []
    if n_off:
        parts.append(offline.sample(n_off, rng, device))  # type: ignore[union-attr]
    if batch_size - n_off:
        parts.append(online.sample(batch_size - n_off, rng, device))
    batch = {k: torch.cat([p[k] for p in parts]) for k in parts[0]}
    batch["offline"] = torch.arange(batch_size, device=device) < n_off
    return batch


# --------------------------------------------------------------------------------- networks
def _mlp(sizes: list[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class TanhGaussianActor(nn.Module):
    """obs → a tanh-squashed Gaussian over actions in (−1, 1)."""

    def __init__(self, obs_dim: int, act_dim: int, hidden_dims: tuple[int, ...]) -> None:
        super().__init__()
        self.trunk = _mlp([obs_dim, *hidden_dims])
        self.trunk.append(nn.ReLU())
        self.mean = nn.Linear(hidden_dims[-1], act_dim)
        self.log_std = nn.Linear(hidden_dims[-1], act_dim)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Pre-tanh mean and log-std (clamped to [LOG_STD_MIN, LOG_STD_MAX])."""
        h = self.trunk(obs)
        return self.mean(h), self.log_std(h).clamp(LOG_STD_MIN, LOG_STD_MAX)

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """π̄(s) = tanh(μ(s)), the action that is deployed."""
        return torch.tanh(self(obs)[0])

    def sample(
        self, obs: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action and its log-probability [B] (with the tanh correction
        ``−Σ log(1 − tanh(u)²)``, written stably as ``2(log 2 − u − softplus(−2u))``)."""
        mean, log_std = self(obs)
        eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        u = mean + log_std.exp() * eps
        logp = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        logp = logp - (2 * (math.log(2) - u - F.softplus(-2 * u))).sum(-1)
        return torch.tanh(u), logp


class EnsembleCritic(nn.Module):
    """E critics with H Q heads each, evaluated in one batched pass: (obs, action) →
    Q [E, B, H].

    Weights are ``[E, in, out]`` tensors and each layer is one ``torch.baddbmm``, which is
    cheaper than E separate modules at UTD 20. Every member is initialised like an
    ``nn.Linear`` (uniform ±1/√fan_in), independently, so the ensemble starts diverse.
    LayerNorm (per member, with its own gain and bias) follows each hidden linear layer when
    ``layer_norm``: RLPD's fix for Q over-estimation on out-of-distribution actions.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden_dims: tuple[int, ...],
        num_critics: int,
        num_heads: int,
        layer_norm: bool = True,
    ) -> None:
        super().__init__()
        self.num_critics, self.num_heads, self.layer_norm = num_critics, num_heads, layer_norm
        sizes = [obs_dim + act_dim, *hidden_dims, num_heads]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        self.ln_weights = nn.ParameterList()
        self.ln_biases = nn.ParameterList()
        for i, (fin, fout) in enumerate(zip(sizes[:-1], sizes[1:])):
            bound = 1.0 / math.sqrt(fin)
            self.weights.append(
                nn.Parameter(torch.empty(num_critics, fin, fout).uniform_(-bound, bound))
            )
            self.biases.append(
                nn.Parameter(torch.empty(num_critics, 1, fout).uniform_(-bound, bound))
            )
            if layer_norm and i < len(sizes) - 2:
                self.ln_weights.append(nn.Parameter(torch.ones(num_critics, 1, fout)))
                self.ln_biases.append(nn.Parameter(torch.zeros(num_critics, 1, fout)))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x = torch.cat((obs, action), -1)
        x = x.unsqueeze(0).expand(self.num_critics, *x.shape)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if i < last:
                if self.layer_norm:
                    x = F.layer_norm(x, x.shape[-1:])
                    x = x * self.ln_weights[i] + self.ln_biases[i]
                x = F.relu(x)
        return x


def subsample_min(
    q: torch.Tensor, k: int, generator: torch.Generator | None = None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Min over a random subset of ``k`` distinct members of ``q`` [E, B, H] → ([B, H], the
    member indices [k]). One subset per batch, shared by all heads; the min is per head."""
    idx = torch.randperm(q.shape[0], generator=generator, device=q.device)[:k]
    return q.index_select(0, idx).min(0).values, idx


@torch.no_grad()
def polyak_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target ← (1 − τ)·target + τ·source."""
    for t, s in zip(target.parameters(), source.parameters()):
        t.lerp_(s, tau)


# ------------------------------------------------------------------------------------ agent
class RLPDAgent:
    """SAC / RLPD agent with a multi-head ensemble critic and IAW (see the module doc)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        cfg: RLPDConfig | None = None,
        device: torch.device | str = "cpu",
        seed: int = 0,
    ) -> None:
        cfg = cfg or RLPDConfig()
        self.cfg, self.obs_dim, self.act_dim = cfg, int(obs_dim), int(act_dim)
        self.device = torch.device(device)
        self.heads = cfg.heads
        mask = torch.ones(cfg.num_heads, act_dim, dtype=torch.bool)
        if cfg.head_action_dims is not None:
            mask.zero_()
            for i, h in enumerate(cfg.heads):
                dims = cfg.head_action_dims[h]
                if max(dims) >= act_dim:
                    raise ValueError(
                        f"head_action_dims[{h!r}] = {dims} has an index >= act_dim={act_dim}"
                    )
                mask[i, list(dims)] = True
        self.head_mask = mask.to(self.device)
        """[H, A] bool: dims whose gradient flows into head h's Q in the actor loss."""
        self.target_entropy = (
            -act_dim / 2.0 if cfg.target_entropy is None else float(cfg.target_entropy)
        )

        torch.manual_seed(seed)  # network initialisation
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed + 1)
        self.actor = TanhGaussianActor(obs_dim, act_dim, cfg.hidden_dims).to(self.device)
        critic_args = (obs_dim, act_dim, cfg.hidden_dims, cfg.num_critics, cfg.num_heads)
        self.critic = EnsembleCritic(*critic_args, cfg.critic_layer_norm).to(self.device)
        self.target_critic = EnsembleCritic(*critic_args, cfg.critic_layer_norm).to(self.device)
        self.target_critic.load_state_dict(self.critic.state_dict())
        self.target_critic.requires_grad_(False)
        self.log_temp = torch.tensor(
            math.log(cfg.init_temperature), device=self.device, requires_grad=True
        )
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.critic_lr)
        self.temp_opt = torch.optim.Adam([self.log_temp], lr=cfg.temp_lr)
        self.num_updates = 0
        """Critic updates made so far."""

    @property
    def temperature(self) -> torch.Tensor:
        return self.log_temp.exp().detach()

    # -------------------------------------------------------------------------------- acting
    @torch.no_grad()
    def act(self, obs, deterministic: bool = False):
        """Actions for ``obs`` ([O] or [B, O]); a numpy array (or anything array-like) in gives
        a float32 numpy array out, a torch tensor in gives a tensor on its device out."""
        is_torch = isinstance(obs, torch.Tensor)
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        single = x.ndim == 1
        x = x.reshape(-1, self.obs_dim)
        a = (
            self.actor.deterministic(x)
            if deterministic
            else self.actor.sample(x, self.generator)[0]
        )
        a = a[0] if single else a
        return a.to(obs.device) if is_torch else a.cpu().numpy()

    # ------------------------------------------------------------------------------- pieces
    def _to_device(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {k: v.to(self.device) for k, v in batch.items()}

    @torch.no_grad()
    def td_target(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Per-head TD target [B, H]: ``r_h + γ(1 − d)(min_{i∈S} Q'_{i,h}(s', a') − α log π(a'|s')
        / H)``, a' ~ π(s'), S a random subset of ``critic_subsample`` target critics.

        The entropy backup is split evenly over the H heads so that ``Σ_h Q_h`` (what the actor
        maximises) is the soft Q of the summed reward with temperature α, the same α as in the
        actor loss; with one head it is the usual SAC target."""
        next_a, next_logp = self.actor.sample(batch["next_obs"], self.generator)
        q_next = self.target_critic(batch["next_obs"], next_a)
        q_next, _ = subsample_min(q_next, self.cfg.critic_subsample, self.generator)
        if self.cfg.backup_entropy:
            q_next = q_next - (self.temperature * next_logp / self.cfg.num_heads).unsqueeze(-1)
        not_done = (1.0 - batch["terminal"]).unsqueeze(-1)
        return batch["rewards"] + self.cfg.gamma * not_done * q_next

    def actor_q_terms(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """[B, H]: head h's ensemble-mean Q at ``a_h``, the same action values as ``action``
        but with gradients stopped on the dims not in ``head_action_dims[h]``. Summed over
        heads this is the Q part of the actor objective."""
        detached = action.detach()
        terms = []
        for h in range(self.cfg.num_heads):
            a_h = torch.where(self.head_mask[h], action, detached)
            terms.append(self.critic(obs, a_h)[..., h].mean(0))
        return torch.stack(terms, -1)

    @torch.no_grad()
    def iaw_weights(self, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Weights [N] of intervention actions ``actions`` at ``obs`` (every row an intervened
        one): ``σ(Norm(A^I) / τ_I)`` with ``A^I = min_i Q̂_i(s, a^I) − min_i Q̂_i(s, π̄(s))``
        from the target ensemble, ``Q̂`` the sum over heads, the min over all members, Norm a
        standardisation over the rows (a single row gets A = 0, w = 0.5). ``uniform``: ones.
        ``none``: zeros (no intervention term)."""
        obs = obs.to(self.device)
        actions = actions.to(self.device)
        w = self.cfg.intervention_weighting
        if w != "iaw":
            return torch.full((obs.shape[0],), 1.0 if w == "uniform" else 0.0, device=self.device)
        q_int = self.target_critic(obs, actions).sum(-1).min(0).values
        q_pi = self.target_critic(obs, self.actor.deterministic(obs)).sum(-1).min(0).values
        adv = q_int - q_pi
        adv = (adv - adv.mean()) / (adv.std(unbiased=False) + 1e-6)
        return torch.sigmoid(adv / self.cfg.iaw_temperature)

    def _clip(self, params) -> None:
        if self.cfg.grad_clip is not None:
            nn.utils.clip_grad_norm_(params, self.cfg.grad_clip)

    def _critic_step(self, batch: Mapping[str, torch.Tensor]) -> dict[str, float]:
        target = self.td_target(batch)
        q = self.critic(batch["obs"], batch["action"])  # [E, B, H]
        loss = (q - target.unsqueeze(0)).pow(2).mean()
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self._clip(self.critic.parameters())
        self.critic_opt.step()
        polyak_update(self.target_critic, self.critic, self.cfg.tau)
        self.num_updates += 1
        out = {"critic_loss": loss.item()}
        qm, tm = q.detach().mean((0, 1)), target.mean(0)
        for i, h in enumerate(self.heads):
            out[f"q_{h}"] = qm[i].item()
            out[f"target_q_{h}"] = tm[i].item()
        return out

    def _actor_step(self, batch: Mapping[str, torch.Tensor]) -> dict[str, float]:
        """One actor and one temperature update on ``batch`` (its ``offline`` rows get the BC
        term, its ``intervened`` rows the intervention term)."""
        cfg, obs = self.cfg, batch["obs"]
        temp = self.temperature
        action, logp = self.actor.sample(obs, self.generator)
        self.critic.requires_grad_(False)  # the actor loss must not fill the critic's grads
        try:
            q_terms = self.actor_q_terms(obs, action)
        finally:
            self.critic.requires_grad_(True)
        loss = (temp * logp - q_terms.sum(-1)).mean()
        out: dict[str, float] = {"actor_q_loss": loss.item()}

        need_det = cfg.bc_weight > 0 or cfg.intervention_weighting != "none"
        det = None
        if need_det:
            det = action if cfg.bc_sampled else self.actor.deterministic(obs)
        offline = batch.get("offline")
        if cfg.bc_weight > 0 and offline is not None and bool(offline.any()):
            bc = (det[offline] - batch["action"][offline]).pow(2).sum(-1).mean()
            loss = loss + cfg.bc_weight * bc
            out["bc_loss"] = bc.item()
        else:
            out["bc_loss"] = 0.0
        inter = batch["intervened"].bool()
        out["intervened_frac"] = inter.float().mean().item()
        if cfg.intervention_weighting != "none" and bool(inter.any()):
            w = self.iaw_weights(obs[inter], batch["action"][inter])
            err = (det[inter] - batch["action"][inter]).pow(2).sum(-1)
            ibc = (w * err).mean()
            loss = loss + cfg.intervention_bc_weight * ibc
            out["intervention_bc_loss"] = ibc.item()
            out["iaw_weight_mean"] = w.mean().item()

        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self._clip(self.actor.parameters())
        self.actor_opt.step()

        temp_loss = -(self.log_temp * (logp.detach() + self.target_entropy)).mean()
        self.temp_opt.zero_grad(set_to_none=True)
        temp_loss.backward()
        self.temp_opt.step()
        out.update(
            actor_loss=loss.item(),
            temp_loss=temp_loss.item(),
            temperature=self.temperature.item(),
            entropy=-logp.detach().mean().item(),
        )
        return out

    # ------------------------------------------------------------------------------ updates
    def update(
        self, online: ReplayBuffer, offline: ReplayBuffer | None, rng: np.random.Generator
    ) -> dict[str, float]:
        """``utd_ratio`` critic updates, each on a fresh mixed batch (:func:`sample_mixed`),
        then one actor and one temperature update on the last batch. Returns the mean critic
        loss over the critic updates and the last batch's other figures."""
        cfg = self.cfg
        losses = []
        for _ in range(cfg.utd_ratio):
            batch = sample_mixed(
                online, offline, cfg.batch_size, cfg.offline_ratio, rng, self.device
            )
            stats = self._critic_step(batch)
            losses.append(stats["critic_loss"])
        stats["critic_loss"] = float(np.mean(losses))
        stats["offline_frac"] = batch["offline"].float().mean().item()
        stats.update(self._actor_step(batch))
        return stats

    def pretrain(
        self, offline: ReplayBuffer, steps: int, rng: np.random.Generator
    ) -> dict[str, float]:
        """Offline pre-training ("SAC + BC", the DMP warm start): ``steps`` rounds of one
        critic, one actor and one temperature update on batches from ``offline`` only, every
        row getting the BC term (``bc_weight``; with 0 it is plain offline SAC). Returns the
        last round's figures."""
        if len(offline) == 0:
            raise ValueError("pretrain needs a non-empty offline buffer")
        stats: dict[str, float] = {}
        for _ in range(steps):
            batch = offline.sample(self.cfg.batch_size, rng, self.device)
            batch["offline"] = torch.ones(self.cfg.batch_size, dtype=torch.bool, device=self.device)
            stats = self._critic_step(batch)
            stats.update(self._actor_step(batch))
        return stats

    # ---------------------------------------------------------------------------- checkpoint
    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs to continue exactly: networks, target critics,
        log-temperature, the three optimisers, the agent's torch generator and the update
        count (plus the config and dimensions, checked on load)."""
        return {
            "config": self.cfg.to_dict(),
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "target_critic": self.target_critic.state_dict(),
            "log_temp": self.log_temp.detach().clone(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "temp_opt": self.temp_opt.state_dict(),
            "generator": self.generator.get_state(),
            "num_updates": self.num_updates,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict`. The agent keeps its own config (learning rates etc. may
        differ from the stored one), but dimensions and head names must match: heads with the
        same count but other names would otherwise load silently into the wrong streams."""
        heads = tuple(state["config"]["heads"])
        if heads != self.heads:
            raise ValueError(f"checkpoint has heads {heads}; this agent {self.heads}")
        if (state["obs_dim"], state["act_dim"]) != (self.obs_dim, self.act_dim):
            raise ValueError(
                f"checkpoint has obs_dim, act_dim = {state['obs_dim']}, {state['act_dim']}; "
                f"this agent {self.obs_dim}, {self.act_dim}"
            )
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.target_critic.load_state_dict(state["target_critic"])
        with torch.no_grad():
            self.log_temp.copy_(state["log_temp"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.temp_opt.load_state_dict(state["temp_opt"])
        self.generator.set_state(state["generator"].cpu())
        self.num_updates = int(state["num_updates"])
