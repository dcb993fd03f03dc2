"""Pixel-wise grasp Q-learning with a fully convolutional network (docs/tasks/grasp.md
"Learner"), for ``dexrl/Grasp-v0``.

Written here: no maintained library has it. It follows the seed (and VPG, which it builds on):

- **Network** (:class:`GraspFCN`): the height map (colour and height) is padded to its
  diagonal and rotated 16 times (22.5° steps, ``grid_sample``) so that rotation k's grasp
  direction lies along the image's x axis; colour and height go through separate trunks, are
  concatenated and pass two convolutions to one Q channel, which is upsampled to the input
  size and rotated back: 16 pixel-wise Q-maps, one per wrist angle. Trunks: ``small`` (three
  convolutions at stride 8 per modality, trains on a CPU; the shipped policy uses it) or
  ``densenet121`` (the seed's; torchvision, an optional extra, ImageNet weights read from a
  local file when given).
- **Learning**: Q-learning on the executed (rotation, pixel) only, Huber loss; target
  ``y = r + γ·Q_θ⁻(s′, argmax_a Q_θ(s′, a))`` (double-DQN form, target parameters θ⁻ copied
  every ``target_update`` attempts), γ = 0.5, no bootstrap past a terminal step; SGD with
  momentum 0.9, lr 1e-4, weight decay 2·10⁻⁵ (the seed's; ``optimizer`` / ``learning_rate``
  configurable); each attempt trains on itself plus ``replay_batch`` transitions drawn from a
  prioritised replay (priority |TD error|^α); ε-greedy with ε = 0.5 (the seed; optionally
  annealed), the random action a random wrist angle at a random pixel of an object (height
  above ``object_height``).
- ``metrics.csv`` gets a row per 10 attempts, and TensorBoard (``tb/``) the same figures.
- An **epoch** is ``epoch_attempts`` grasp attempts (100 by default): Table 2 reports the
  mean Huber loss and success rate per epoch.
"""

from __future__ import annotations

import argparse
import math
import os
import time
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

NUM_ROTATIONS = 16
COLOR_MEAN = torch.tensor([0.485, 0.456, 0.406])
COLOR_STD = torch.tensor([0.229, 0.224, 0.225])
HEIGHT_SCALE = 0.1
"""Heights (m) are divided by this before the network (objects are up to ~0.1 m tall)."""


@dataclass(frozen=True)
class Config:
    """FCN Q-learning settings; the defaults are the seed's."""

    trunk: str = "densenet121"
    """``small`` (CPU) or ``densenet121`` (the seed's; needs torchvision)."""
    pretrained_weights: str = ""
    """A local file with torchvision DenseNet-121 ImageNet weights (``densenet121``); empty:
    random initialisation (they cannot be downloaded here)."""
    channels: int = 32
    """Width of the small trunk (its second stage; the first has half)."""
    gamma: float = 0.5
    optimizer: str = "sgd"
    """``sgd`` (with ``momentum``, the seed's) or ``adam``."""
    learning_rate: float = 1e-4
    momentum: float = 0.9
    weight_decay: float = 2e-5
    huber_delta: float = 1.0
    epsilon: float = 0.5
    """Exploration rate (the seed: 0.5)."""
    epsilon_final: float = 0.5
    """ε after ``epsilon_anneal`` attempts (= ``epsilon``: no annealing, as the seed)."""
    epsilon_anneal: int = 0
    """Attempts over which ε goes linearly from ``epsilon`` to ``epsilon_final``."""
    object_height: float = 0.01
    """Cells higher than this (m) count as an object's for exploration."""
    target_update: int = 50
    """Attempts between copies of the online parameters into the target θ⁻."""
    replay_size: int = 4000
    """Transitions kept for prioritised replay."""
    replay_batch: int = 1
    """Replayed transitions trained on per attempt (besides the attempt itself)."""
    priority_alpha: float = 0.6
    scenario: str = "clutter"
    """Training scenario (the seed trains on its 10 objects dropped together)."""
    total_attempts: int = 3000
    """Grasp attempts of a run (``--timesteps`` overrides it)."""
    epoch_attempts: int = 100
    checkpoint_every: int = 100
    """Attempts between checkpoints (``latest.pt``; also ``model_<attempts>.pt``)."""

    def __post_init__(self) -> None:
        if self.trunk not in ("small", "densenet121"):
            raise ValueError(f"trunk must be 'small' or 'densenet121', got {self.trunk!r}")
        if self.optimizer not in ("sgd", "adam"):
            raise ValueError(f"optimizer must be 'sgd' or 'adam', got {self.optimizer!r}")
        for name in ("channels", "target_update", "replay_size", "total_attempts",
                     "epoch_attempts", "checkpoint_every"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.replay_batch < 0 or self.epsilon_anneal < 0:
            raise ValueError("replay_batch and epsilon_anneal must be >= 0")
        for name in ("epsilon", "epsilon_final"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0 <= self.gamma < 1 or not 0 < self.learning_rate < 1:
            raise ValueError("gamma must be in [0, 1) and learning_rate in (0, 1)")
        from dexrl.models.grasp_scene import SCENARIOS

        if self.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario '{self.scenario}'; valid: {', '.join(SCENARIOS)}")


PRESETS: dict[str, Config] = {
    "paper": Config(),
    # a CPU from scratch (docs/tasks/grasp.md "Learner"): the small trunk, and Adam at 1e-3
    # (SGD at 1e-4 suits a pre-trained DenseNet, not random weights)
    "cpu": Config(trunk="small", optimizer="adam", learning_rate=1e-3),
}


class _Gripper(argparse.Action):
    def __call__(self, parser, namespace, value, option_string=None):
        namespace.hand = value


class _Scenario(argparse.Action):
    def __call__(self, parser, namespace, value, option_string=None):
        namespace.sets = [*(getattr(namespace, "sets", None) or []), f"learner.scenario={value}"]


def add_train_args(p: argparse.ArgumentParser) -> None:
    """``dexrl train grasp`` options of this learner: ``--gripper`` (the same as ``--hand``)
    and ``--scenario`` (the training scenario, ``learner.scenario``)."""
    from dexrl.models.grasp_scene import GRIPPERS, SCENARIOS

    p.add_argument("--gripper", choices=list(GRIPPERS), action=_Gripper, default=None,
                   help="three-finger | two-finger (sets --hand)")  # fmt: skip
    p.add_argument("--scenario", choices=list(SCENARIOS), action=_Scenario, default=None,
                   help="training scenario (default clutter; sets learner.scenario)")  # fmt: skip


# ---------------------------------------------------------------------------------- network
def _small_trunk(cin: int, ch: int) -> nn.Module:
    """Stride 4 (on the network's input, averaged 2 × 2 first: 4 mm cells): two strided
    convolutions and one more. Sized for a CPU: the 16 rotations of one height map take
    ~0.1 s on one core."""
    return nn.Sequential(
        nn.Conv2d(cin, ch // 2, 5, stride=2, padding=2), nn.ReLU(inplace=True),
        nn.Conv2d(ch // 2, ch, 3, stride=2, padding=1), nn.ReLU(inplace=True),
        nn.Conv2d(ch, ch, 3, padding=1), nn.ReLU(inplace=True),
    )  # fmt: skip


def _densenet_trunk(weights: str) -> tuple[nn.Module, int]:
    try:
        import torchvision
    except ImportError as e:
        raise ImportError(
            "trunk 'densenet121' needs torchvision: pip install 'dexrl[vision]' (or use "
            "--set trunk=small)"
        ) from e
    net = torchvision.models.densenet121(weights=None)
    if weights:
        if not os.path.isfile(weights):
            raise FileNotFoundError(f"pretrained_weights '{weights}' is not a file")
        net.load_state_dict(torch.load(weights, map_location="cpu", weights_only=True))
    return net.features, 1024


class GraspFCN(nn.Module):
    """Height map → 16 pixel-wise Q-maps (see the module doc)."""

    def __init__(self, trunk: str = "small", channels: int = 32, weights: str = "") -> None:
        super().__init__()
        if trunk == "small":
            self.color, self.depth = _small_trunk(3, channels), _small_trunk(3, channels)
            # the height map is averaged 2 × 2 before it is rotated (4 mm cells)
            width, self.stride, self.pool = channels, 4, 2
        else:
            self.color, width = _densenet_trunk(weights)
            self.depth, _ = _densenet_trunk(weights)
            self.stride, self.pool = 32, 1
        self.head = nn.Sequential(
            nn.BatchNorm2d(2 * width), nn.ReLU(inplace=True),
            nn.Conv2d(2 * width, 64, 1), nn.BatchNorm2d(64), nn.ReLU(inplace=True),
            nn.Conv2d(64, 1, 1),
        )  # fmt: skip

    @staticmethod
    def _rotation(angles: torch.Tensor, inverse: bool) -> torch.Tensor:
        """[R, 2, 3] affine grids turning image rows/cols by ``angles`` (world yaw; image y
        points down, so a world yaw θ is −θ in the image)."""
        c, s = torch.cos(angles), torch.sin(angles)
        if inverse:
            s = -s
        # output (x, y) samples input at A·(x, y): A·(1, 0) = (cos θ, −sin θ)
        a = torch.stack((torch.stack((c, s), -1), torch.stack((-s, c), -1)), -2)
        return torch.cat((a, torch.zeros(len(angles), 2, 1, dtype=a.dtype)), -1)

    def forward(self, color: torch.Tensor, height: torch.Tensor,
                rotations: torch.Tensor | None = None) -> torch.Tensor:  # fmt: skip
        """color [B, S, S, 3] uint8, height [B, S, S] (m) → Q [B, R, S, S] for the rotation
        indices ``rotations`` [R] (default all 16); :meth:`q_at` takes one per sample."""
        b, s = height.shape[0], height.shape[-1]
        rot = torch.arange(NUM_ROTATIONS) if rotations is None else rotations
        r = len(rot)
        q = self.q_at(color.repeat_interleave(r, 0), height.repeat_interleave(r, 0), rot.repeat(b))
        return q.reshape(b, r, s, s)

    def q_at(self, color, height, rotation: torch.Tensor) -> torch.Tensor:
        """Q-maps [B, S, S] of one rotation per sample (``rotation`` [B] long)."""
        s = height.shape[-1]
        x = self._input(color, height)
        ang = (2 * math.pi / NUM_ROTATIONS) * rotation.to(x.dtype)
        return self._crop(self._rotated(x, ang), s)[:, 0]

    def _input(self, color: torch.Tensor, height: torch.Tensor) -> torch.Tensor:
        """[B, 6, P, P]: normalised colour and height, averaged ``pool`` × ``pool``, padded to
        the diagonal (a multiple of the stride) so that no rotation cuts a corner off."""
        c = (color.float() / 255.0 - COLOR_MEAN) / COLOR_STD
        h = (height.float() / HEIGHT_SCALE)[..., None].expand(*height.shape, 3)
        x = torch.cat((c, h), -1).permute(0, 3, 1, 2)  # [B, 6, S, S]
        if self.pool > 1:
            x = F.avg_pool2d(x, self.pool)
        s = x.shape[-1]
        pad = int(math.ceil(s * (math.sqrt(2) - 1) / 2 / self.stride)) * self.stride
        return F.pad(x, (pad, pad, pad, pad))

    def _crop(self, q: torch.Tensor, s: int) -> torch.Tensor:
        """The centre ``s`` × ``s`` of Q-maps at the input's (pooled, padded) resolution,
        upsampled back to the height map's cells."""
        p = (q.shape[-1] - s // self.pool) // 2
        q = q[..., p : p + s // self.pool, p : p + s // self.pool]
        if self.pool > 1:
            q = F.interpolate(q, size=(s, s), mode="bilinear", align_corners=False)
        return q

    def _rotated(self, x: torch.Tensor, ang: torch.Tensor) -> torch.Tensor:
        grid = F.affine_grid(self._rotation(ang, False), list(x.shape), align_corners=False)
        xr = F.grid_sample(x, grid, mode="nearest", align_corners=False)
        feat = torch.cat((self.color(xr[:, :3]), self.depth(xr[:, 3:])), 1)
        q = self.head(feat)
        q = F.interpolate(q, scale_factor=self.stride, mode="bilinear", align_corners=False)
        back = F.affine_grid(self._rotation(ang, True), list(q.shape), align_corners=False)
        return F.grid_sample(q, back, mode="bilinear", align_corners=False)


def make_net(cfg: Config) -> GraspFCN:
    return GraspFCN(cfg.trunk, cfg.channels, cfg.pretrained_weights)


# ---------------------------------------------------------------------------------- acting
def greedy(q: torch.Tensor) -> tuple[int, int, int]:
    """(rotation, row, col) of the largest Q of maps [R, S, S]."""
    r, s, _ = q.shape
    i = int(torch.argmax(q.reshape(-1)))
    return i // (s * s), (i // s) % s, i % s


def random_object_action(height: np.ndarray, rng: np.random.Generator,
                         threshold: float) -> tuple[int, int, int]:  # fmt: skip
    """A random wrist angle at a random object cell (any cell if none is an object's): the
    random-grasp baseline and the ε of ε-greedy."""
    cells = np.argwhere(height > threshold)
    if len(cells) == 0:
        row, col = rng.integers(height.shape[0]), rng.integers(height.shape[1])
    else:
        row, col = cells[rng.integers(len(cells))]
    return int(rng.integers(NUM_ROTATIONS)), int(row), int(col)


class Actor:
    """A trained network as a policy: ``act(obs) -> (rotation, row, col)`` (greedy)."""

    def __init__(self, net: GraspFCN) -> None:
        self.net = net.eval()
        self.checkpoint_info: dict[str, int] = {}

    @torch.no_grad()
    def q_maps(self, obs: dict[str, np.ndarray]) -> torch.Tensor:
        color = torch.as_tensor(obs["color"])[None]
        height = torch.as_tensor(obs["depth"])[None]
        return self.net(color, height)[0]

    def act(self, obs: dict[str, np.ndarray]) -> tuple[int, int, int]:
        return greedy(self.q_maps(obs))


# ---------------------------------------------------------------------------------- replay
class Replay:
    """Prioritised replay of grasp transitions (height maps stored as uint8 colour and
    float16 height; priority |TD error|^α, new transitions at the current maximum)."""

    def __init__(self, capacity: int, size: int, alpha: float) -> None:
        self.cap, self.alpha, self.n, self.i = capacity, alpha, 0, 0
        self.color = np.zeros((capacity, 2, size, size, 3), np.uint8)
        self.height = np.zeros((capacity, 2, size, size), np.float16)
        self.action = np.zeros((capacity, 3), np.int64)
        self.reward = np.zeros(capacity, np.float32)
        self.terminal = np.zeros(capacity, bool)
        self.priority = np.zeros(capacity, np.float64)

    def add(self, obs, action, reward, next_obs, terminal) -> None:
        i = self.i
        self.color[i] = (obs["color"], next_obs["color"])
        self.height[i] = (obs["depth"], next_obs["depth"])
        self.action[i], self.reward[i], self.terminal[i] = action, reward, terminal
        self.priority[i] = self.priority[: self.n].max() if self.n else 1.0
        self.i, self.n = (i + 1) % self.cap, min(self.n + 1, self.cap)

    def sample(self, k: int, rng: np.random.Generator) -> np.ndarray:
        p = self.priority[: self.n] ** self.alpha
        return rng.choice(self.n, size=k, p=p / p.sum())

    def update(self, idx: np.ndarray, td: np.ndarray) -> None:
        self.priority[idx] = np.abs(td) + 1e-3


# ---------------------------------------------------------------------------------- learning
class Learner:
    """The online and target networks, the optimiser and one training step."""

    def __init__(self, cfg: Config) -> None:
        self.cfg = cfg
        self.net = make_net(cfg)
        self.target = make_net(cfg)
        self.target.load_state_dict(self.net.state_dict())
        self.target.eval()
        params = self.net.parameters()
        if cfg.optimizer == "sgd":
            self.opt = torch.optim.SGD(params, lr=cfg.learning_rate, momentum=cfg.momentum,
                                       weight_decay=cfg.weight_decay)  # fmt: skip
        else:
            self.opt = torch.optim.Adam(params, lr=cfg.learning_rate, weight_decay=cfg.weight_decay)

    @torch.no_grad()
    def targets(self, color2, height2, reward, terminal, q_next_online=None) -> torch.Tensor:
        """y = r + γ·Q_θ⁻(s′, argmax_a Q_θ(s′, a)) [B] (no bootstrap at terminal steps)."""
        reward = torch.as_tensor(reward, dtype=torch.float32)
        live = ~torch.as_tensor(terminal)
        y = reward.clone()
        if self.cfg.gamma == 0 or not bool(live.any()):
            return y
        qn = q_next_online if q_next_online is not None else self.net(color2, height2)
        best = [greedy(q) for q in qn]
        rot = torch.tensor([b[0] for b in best])
        qt = self.target.q_at(color2, height2, rot)
        v = torch.stack([qt[i, b[1], b[2]] for i, b in enumerate(best)])
        return torch.where(live, reward + self.cfg.gamma * v, reward)

    def train_step(
        self, color, height, actions: np.ndarray, y: torch.Tensor
    ) -> tuple[float, np.ndarray]:
        """One gradient step of the Huber loss at the executed (rotation, pixel) of each
        sample → (loss, TD errors [B])."""
        self.net.train()
        a = torch.as_tensor(actions)
        q = self.net.q_at(color, height, a[:, 0])
        qa = q[torch.arange(len(a)), a[:, 1], a[:, 2]]
        loss = F.huber_loss(qa, y, delta=self.cfg.huber_delta)
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        self.net.eval()
        return loss.item(), (qa.detach() - y).numpy()

    def sync_target(self) -> None:
        self.target.load_state_dict(self.net.state_dict())


def epsilon_at(cfg: Config, attempt: int) -> float:
    if cfg.epsilon_anneal <= 0:
        return cfg.epsilon
    f = min(1.0, attempt / cfg.epsilon_anneal)
    return cfg.epsilon + f * (cfg.epsilon_final - cfg.epsilon)


def _batch(obs_list) -> tuple[torch.Tensor, torch.Tensor]:
    color = torch.as_tensor(np.stack([o["color"] for o in obs_list]))
    height = torch.as_tensor(np.stack([np.asarray(o["depth"], np.float32) for o in obs_list]))
    return color, height


def make_env(run, scenario: str | None = None):
    """The run's grasping env (its gripper, task config and training scenario)."""
    from dexrl.envs.grasp import GraspEnv

    return GraspEnv(run.hand, scenario or run.cfg.learner.scenario, run.cfg.task)


def save(run, learner: Learner, attempts: int, periodic: bool) -> None:
    state = {"attempts": int(attempts), "net": learner.net.state_dict(),
             "target": learner.target.state_dict(), "optimizer": learner.opt.state_dict()}  # fmt: skip
    run.save_checkpoint(state)
    if periodic:
        run.save_checkpoint(state, f"model_{attempts}")


def train(run, args) -> int:
    """The training loop (see the module doc): act ε-greedily, grasp, learn from the attempt
    and from replay, log a row every 10 attempts, checkpoint, honour ``--minutes``."""
    from dexrl.runtime import sigterm_as_interrupt

    cfg: Config = run.cfg.learner
    torch.set_num_threads(int(args.threads or 1))
    torch.manual_seed(run.seed)
    rng = np.random.default_rng(run.seed)
    learner = Learner(cfg)
    attempts = 0
    if run.checkpoint_path().is_file():
        ck = run.load_checkpoint()
        learner.net.load_state_dict(ck["net"])
        learner.target.load_state_dict(ck["target"])
        learner.opt.load_state_dict(ck["optimizer"])
        attempts = int(ck["attempts"])
        rng = np.random.default_rng(run.seed + attempts)
    metrics = run.metrics()
    metrics.truncate_after("attempts", attempts)
    end = args.timesteps or cfg.total_attempts
    if args.iterations is not None:
        end = min(end, attempts + args.iterations)
    budget = args.minutes * 60 if args.minutes is not None else math.inf
    env = make_env(run)
    replay = Replay(cfg.replay_size, env.grid.size, cfg.priority_alpha)
    obs, _ = env.reset(seed=run.seed + attempts)
    actor = Actor(learner.net)
    print(f"dexrl: training grasp ({run.hand}, scenario {cfg.scenario}, trunk {cfg.trunk}) "
          f"with FCN Q-learning → {run.dir}" + (f" (resumed at {attempts} attempts)" if attempts else ""),
          flush=True)  # fmt: skip
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(str(run.dir / "tb"), purge_step=attempts + 1 if attempts else None)
    t0, t_prev = time.time(), float(metrics.rows[-1].get("time_s") or 0) if metrics.rows else 0.0
    window: list[tuple[float, float, float]] = []  # (success, loss, explored)
    q_now = actor.q_maps(obs)
    interrupted = False
    with sigterm_as_interrupt():
        try:
            while attempts < end and time.time() - t0 <= budget:
                explore = rng.random() < epsilon_at(cfg, attempts)
                action = (random_object_action(obs["depth"], rng, cfg.object_height)
                          if explore else greedy(q_now))  # fmt: skip
                nobs, reward, terminated, truncated, info = env.step(action)
                attempts += 1
                # Q(s′) of the online network: the target's argmax, and the next greedy action
                # (no bootstrap past a terminal step, and a new scene follows it)
                q_next = None if terminated else actor.q_maps(nobs)
                replay.add(obs, action, reward, nobs, terminated)
                # the attempt itself, then replayed ones
                c1, h1 = _batch([obs])
                c2, h2 = _batch([nobs])
                y = learner.targets(c2, h2, [reward], [terminated],
                                    None if q_next is None else q_next[None])  # fmt: skip
                idx = [(replay.i - 1) % replay.cap]
                acts, ys = [action], [y]
                if cfg.replay_batch and replay.n > 1:
                    ridx = replay.sample(cfg.replay_batch, rng)
                    rc1 = torch.as_tensor(replay.color[ridx, 0])
                    rh1 = torch.as_tensor(replay.height[ridx, 0].astype(np.float32))
                    rc2 = torch.as_tensor(replay.color[ridx, 1])
                    rh2 = torch.as_tensor(replay.height[ridx, 1].astype(np.float32))
                    ys.append(learner.targets(rc2, rh2, replay.reward[ridx], replay.terminal[ridx]))
                    c1, h1 = torch.cat((c1, rc1)), torch.cat((h1, rh1))
                    acts += [tuple(a) for a in replay.action[ridx]]
                    idx += ridx.tolist()
                loss, td = learner.train_step(c1, h1, np.array(acts), torch.cat(ys))
                replay.update(np.array(idx), td)
                window.append((float(reward), loss, float(explore)))
                if attempts % cfg.target_update == 0:
                    learner.sync_target()
                if terminated or truncated:
                    nobs, _ = env.reset(seed=run.seed + attempts)
                    q_next = actor.q_maps(nobs)
                obs, q_now = nobs, q_next
                if attempts % 10 == 0:
                    w = np.array(window)
                    greedy_rows = w[w[:, 2] == 0]
                    row = {"attempts": attempts, "epoch": attempts / cfg.epoch_attempts,
                           "success_rate": float(w[:, 0].mean()), "loss": float(w[:, 1].mean()),
                           "epsilon": epsilon_at(cfg, attempts),
                           "time_s": t_prev + time.time() - t0}  # fmt: skip
                    if len(greedy_rows):
                        row["greedy_success_rate"] = float(greedy_rows[:, 0].mean())
                    metrics.log(row)
                    for k, v in row.items():  # the same figures in TensorBoard
                        if k != "attempts":
                            writer.add_scalar(f"grasp/{k}", v, attempts)
                    window = []
                    if not args.quiet:
                        print(f"dexrl: {attempts} attempts | success {row['success_rate']:.2f} "
                              f"| loss {row['loss']:.4f} | {row['time_s']:.0f} s", flush=True)  # fmt: skip
                if attempts % cfg.checkpoint_every == 0:
                    save(run, learner, attempts, periodic=True)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            save(run, learner, attempts, periodic=False)
            writer.close()
            env.close()
    print(f"dexrl: {'interrupted; ' if interrupted else ''}saved {attempts} attempts to "
          f"{run.checkpoint_path()}", flush=True)  # fmt: skip
    return 130 if interrupted else 0


def load_actor(run, env=None, checkpoint=None) -> Actor:
    """The greedy policy of a run's checkpoint (default ``latest``); its
    ``checkpoint_info`` says how many attempts it was trained on."""
    ck = run.load_checkpoint(checkpoint)
    net = make_net(run.cfg.learner)
    net.load_state_dict(ck["net"])
    actor = Actor(net)
    actor.checkpoint_info = {"attempts": int(ck.get("attempts", 0))}
    return actor


def export_main(run, out_dir, argv: list[str]) -> int:
    """``dexrl export RUN``: the network as TorchScript, (colour [B, S, S, 3] uint8, height
    [B, S, S] float32 m) → Q-maps [B, 16, S, S] (``RUN/export/grasp_fcn.pt``, ``--out``)."""
    import argparse
    from pathlib import Path

    p = argparse.ArgumentParser(prog="dexrl export RUN", description=export_main.__doc__)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    net = load_actor(run).net
    s = 224
    example = (torch.zeros(1, s, s, 3, dtype=torch.uint8), torch.zeros(1, s, s))
    with torch.no_grad():
        traced = torch.jit.trace(net, example, check_trace=False)
    out = Path(a.out) if a.out else Path(out_dir) / "export" / "grasp_fcn.pt"
    out.parent.mkdir(parents=True, exist_ok=True)
    traced.save(str(out))
    print(f"dexrl export: {out}")
    return 0
