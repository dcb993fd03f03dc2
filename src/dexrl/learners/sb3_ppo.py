"""Stable-Baselines3 PPO and its training loop, for pen spinning (docs/tasks/pen-spin.md).

:func:`train` is SB3's ``learn`` on the task's batched env (:class:`SB3VecEnv`: ``n_envs``
worlds in one process, the observation group ``policy``; under ``VecMonitor`` and, with
``normalize``, ``VecNormalize``) with a callback writing ``metrics.csv`` (a row per update),
TensorBoard scalars (``tb/``) and checkpoints: ``checkpoints/latest.pt`` and
``model_<steps>.pt`` (atomic, :meth:`dexrl.runs.lifecycle.Run.save_checkpoint`) hold the SB3
zip as bytes and the VecNormalize statistics as tensors, so that a policy is always loaded
with the observation scaling it was trained with and a resumed run continues them.
"""

from __future__ import annotations

import argparse
import io
import math
import os
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dexrl.envs.sb3_adapter import SB3VecEnv

VARIANTS: dict[str, tuple[str, ...]] = {
    "full": ("task.touch=true", "task.sparse=false"),
    "sparse": ("task.touch=true", "task.sparse=true"),
    "notouch": ("task.touch=false", "task.sparse=false"),
}
"""``--variant`` → the task settings it stands for (recorded in run.json as task fields)."""


@dataclass(frozen=True)
class Config:
    """Stable-Baselines3 PPO settings; the defaults are the paper's (docs/tasks/pen-spin.md)."""

    learning_rate: float = 3e-4
    """Adam step size."""
    gamma: float = 0.99
    """Discount."""
    gae_lambda: float = 0.95
    """GAE λ."""
    clip_range: float = 0.2
    """PPO clip."""
    ent_coef: float = 0.01
    """Entropy bonus."""
    vf_coef: float = 0.5
    """Value-loss weight."""
    batch_size: int = 2048
    """Minibatch size."""
    n_epochs: int = 10
    """Epochs per update."""
    n_steps: int = 8192
    """Rollout length per env per update."""
    n_envs: int = 1
    """Worlds stepped side by side in one batched env (one process)."""
    net_arch: tuple[int, ...] = (256, 256, 256)
    """MlpPolicy hidden layers (3 layers)."""
    max_grad_norm: float = 0.5
    """Gradient clip (SB3 default)."""
    checkpoint_every: int = 50_000
    """Save a checkpoint every this many timesteps."""
    total_timesteps: int = 200_000
    """Env steps of a run (``--timesteps`` overrides it)."""
    log_std_init: float = 0.0
    """Initial log std of the Gaussian policy (SB3's default 0: std 1, the action range)."""
    learn_std: bool = True
    """Learn the log std (SB3's behaviour). False keeps it at ``log_std_init`` for the whole
    run: SB3 has no such option, so the parameter is frozen after the model is built or
    loaded (its gradient is never computed, and Adam skips it). In the pen-spinning bench the
    learned std drifted: up to 0.20–0.23 with the entropy bonus, in the two full-variant
    seeds that failed, and down to 0.05 without it (trial PS11); kept at 0.1, every seed of the
    bench's full row twirled by 1 M steps (trial PS12, the `cpu` preset since;
    docs/tasks/pen-spin.md)."""
    use_sde: bool = False
    """Generalised state-dependent exploration (SB3 ``use_sde``); off in the paper."""
    sde_sample_freq: int = -1
    """With ``use_sde``: redraw the noise weights every this many steps (−1: once a rollout)."""
    normalize: bool = False
    """VecNormalize (running observation and return normalisation); its statistics are saved
    with every checkpoint. Off in the paper."""

    def __post_init__(self) -> None:
        for name in ("batch_size", "n_epochs", "n_steps", "n_envs", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.learning_rate < 1 or not 0 < self.gamma <= 1:
            raise ValueError("learning_rate must be in (0, 1) and gamma in (0, 1]")


PRESETS: dict[str, Config] = {
    "paper": Config(),
    # for a 2-core CPU, the recipe of trial PS7 (docs/tasks/pen-spin.md "Measured"): 8 worlds
    # × 256 steps per update (2048), minibatch 512; exploration std 0.1 (log_std_init −2.3:
    # the std-0.2 jitter of PS6 turned the held pen backwards by ~2.6 rad an episode, and a
    # gait survives no noise at all); normalize (rewards span 0.1 to −200). Dropped: gSDE
    # (PS5 dropped the pen sooner). The std is kept at 0.1 (learn_std=False, trial PS12): learned,
    # it rose to 0.20–0.23 under the entropy bonus in the bench's seeds that failed, and fell
    # to 0.05 without the bonus (PS11), where the pen is only held
    "cpu": Config(
        n_envs=8,
        n_steps=256,
        batch_size=512,
        log_std_init=-2.3,
        learn_std=False,
        normalize=True,
        total_timesteps=1_500_000,
    ),  # fmt: skip
}


def variant_of(task_cfg) -> str:
    """The variant a task config is: ``notouch``, ``sparse`` or ``full``."""
    if not getattr(task_cfg, "touch", True):
        return "notouch"
    return "sparse" if getattr(task_cfg, "sparse", False) else "full"


class _Variant(argparse.Action):
    def __call__(self, parser, namespace, value, option_string=None):
        namespace.sets = [*(getattr(namespace, "sets", None) or []), *VARIANTS[value]]
        namespace.variant = value


def add_train_args(p: argparse.ArgumentParser) -> None:
    """``dexrl train`` options of this learner: ``--variant``."""
    p.add_argument("--variant", choices=list(VARIANTS), default=None, action=_Variant,
                   help="full | sparse (success reward only) | notouch (no touch observation): "
                        "sets task.touch / task.sparse")  # fmt: skip


def make_venv(run, n_envs: int, seed: int, *, threads: int = 1, task_cfg=None):
    """The VecMonitor-wrapped :class:`SB3VecEnv` of a run's task, hand, config, backend and
    device."""
    from stable_baselines3.common.vec_env import VecMonitor

    from dexrl import registry

    cfg = run.cfg.task if task_cfg is None else task_cfg
    env = registry.make_env(run.task, n_envs, run.hand, cfg, seed=seed, nthread=threads,
                            backend=run.meta.get("backend", "cpu"),
                            device=run.meta.get("device", "cpu"))  # fmt: skip
    return VecMonitor(SB3VecEnv(env))


# ---------------------------------------------------------------------------------- ckpts
_VN_FLOATS = ("clip_obs", "clip_reward", "gamma", "epsilon")


def vecnormalize_state(vn) -> dict:
    """VecNormalize statistics as tensors and numbers (a weights-only checkpoint entry)."""
    out = {k: float(getattr(vn, k)) for k in _VN_FLOATS}
    out.update(norm_obs=bool(vn.norm_obs), norm_reward=bool(vn.norm_reward))
    for name in ("obs_rms", "ret_rms"):
        rms = getattr(vn, name)
        out[name] = {
            k: torch.as_tensor(np.asarray(getattr(rms, k), np.float64)) for k in ("mean", "var")
        }
        out[name]["count"] = float(rms.count)
    return out


def restore_vecnormalize(venv, state: dict):
    """A VecNormalize over ``venv`` with the statistics of :func:`vecnormalize_state`."""
    from stable_baselines3.common.vec_env import VecNormalize

    vn = VecNormalize(venv, norm_obs=state["norm_obs"], norm_reward=state["norm_reward"],
                      **{k: state[k] for k in _VN_FLOATS})  # fmt: skip
    for name in ("obs_rms", "ret_rms"):
        rms, s = getattr(vn, name), state[name]
        rms.mean, rms.var, rms.count = s["mean"].numpy().copy(), s["var"].numpy().copy(), s["count"]
    return vn


def save(run, model, periodic: bool = True) -> None:
    """``latest.pt`` (and ``model_<steps>.pt``): the SB3 zip bytes and VecNormalize state."""
    from stable_baselines3.common.vec_env import VecNormalize

    buf = io.BytesIO()
    model.save(buf)
    venv = model.get_env()
    state = {"timesteps": int(model.num_timesteps), "sb3_zip": buf.getvalue(),
             "vecnormalize": vecnormalize_state(venv) if isinstance(venv, VecNormalize) else None}  # fmt: skip
    run.save_checkpoint(state)
    if periodic:
        run.save_checkpoint(state, f"model_{model.num_timesteps}")


def load_model(run, checkpoint=None, device: str = "cpu", **kwargs):
    """(SB3 PPO model, VecNormalize state or None) of a run's checkpoint (default latest)."""
    from stable_baselines3 import PPO

    from dexrl.runtime import CheckpointError

    ck = run.load_checkpoint(checkpoint)
    if run.cfg.learner.normalize and not ck.get("vecnormalize"):
        raise CheckpointError(f"'{run.dir}' was trained with normalize but its checkpoint has "
                              f"no VecNormalize statistics")  # fmt: skip
    try:
        model = PPO.load(io.BytesIO(ck["sb3_zip"]), device=device, **kwargs)
    except (KeyError, ValueError) as e:
        raise CheckpointError(f"checkpoint of '{run.dir}' does not hold an SB3 model ({e})") from e
    return model, ck.get("vecnormalize")


# ---------------------------------------------------------------------------------- train
def _callback(run, cfg: Config, metrics, budget_s: float, quiet: bool):
    from stable_baselines3.common.callbacks import BaseCallback

    class Callback(BaseCallback):
        """Checkpoints, metrics.csv rows, task logs and the wall-clock budget."""

        def _on_training_start(self) -> None:
            self.t0, self.last_ckpt = time.time(), self.num_timesteps
            self.t_prev = float(metrics.rows[-1].get("time_s") or 0) if metrics.rows else 0.0
            self.pending: dict[str, float] = {}
            self.rot: list[float] = []  # final rotation (rad) of the episodes of a rollout
            self.won: list[float] = []  # their success (the task's is_success)

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                if "episode" in info and "rotation" in info:
                    self.rot.append(info["rotation"])
                if "episode" in info and "is_success" in info:
                    self.won.append(float(info["is_success"]))
            if self.num_timesteps - self.last_ckpt >= cfg.checkpoint_every:
                save(run, self.model)
                self.last_ckpt = self.num_timesteps
            return time.time() - self.t0 <= budget_s

        def _on_rollout_end(self) -> None:
            # SB3 dumps (and clears) its rollout/* values before train(): keep a copy
            buf = list(self.model.ep_info_buffer or [])
            p = {f"rollout/{k}": v for k, v in self.training_env.unwrapped.pop_log().items()}
            if buf:
                p["rollout/ep_rew_mean"] = float(np.mean([e["r"] for e in buf]))
                p["rollout/ep_len_mean"] = float(np.mean([e["l"] for e in buf]))
            if self.rot:
                p["rollout/ep_rotation"] = float(np.mean(self.rot))
            if self.won:
                p["rollout/success_rate"] = float(np.mean(self.won))
            for k, v in p.items():
                if not k.startswith("rollout/ep_"):
                    self.logger.record(k, v)
            self.pending, self.rot, self.won = p, [], []

        def _on_rollout_start(self) -> None:
            self.log_row()  # the logger holds the previous update's train/* values now

        def log_row(self) -> None:
            vals = {k: float(v) for k, v in self.logger.name_to_value.items() if _is_number(v)}
            vals.update(self.pending)
            if vals:
                vals["time_s"] = self.t_prev + time.time() - self.t0
                metrics.log({"timesteps": self.num_timesteps, **vals})
                if not quiet:
                    print(f"dexrl: {self.num_timesteps:,} steps | ep rotation "
                          f"{vals.get('rollout/ep_rotation', float('nan')):.2f} rad", flush=True)  # fmt: skip
            self.pending = {}

    return Callback()


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.number)) and not isinstance(v, bool)


def make_model(cfg: Config, venv, seed: int, tb: str, verbose: int, device: str = "cpu"):
    from stable_baselines3 import PPO

    return PPO("MlpPolicy", venv, learning_rate=cfg.learning_rate, n_steps=cfg.n_steps,
               batch_size=min(cfg.batch_size, cfg.n_steps * cfg.n_envs), n_epochs=cfg.n_epochs,
               gamma=cfg.gamma, gae_lambda=cfg.gae_lambda, clip_range=cfg.clip_range,
               ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm,
               use_sde=cfg.use_sde, sde_sample_freq=cfg.sde_sample_freq,
               policy_kwargs={"net_arch": list(cfg.net_arch), "log_std_init": cfg.log_std_init},
               tensorboard_log=tb, seed=seed, verbose=verbose, device=device)  # fmt: skip


def freeze_std(model) -> None:
    """Keep the policy's exploration std where it is (``learn_std=false``)."""
    log_std = getattr(model.policy, "log_std", None)
    if not isinstance(log_std, torch.nn.Parameter):
        raise TypeError(f"learn_std=false needs a Gaussian policy with a log_std parameter; "
                        f"{type(model.policy).__name__} has none")  # fmt: skip
    log_std.requires_grad_(False)


def train(run, args) -> int:
    """SB3's ``learn`` for ``run`` (a :class:`dexrl.runs.lifecycle.Run`); see the module doc."""
    from stable_baselines3.common.vec_env import VecNormalize

    from dexrl.runtime import sigterm_as_interrupt

    cfg: Config = run.cfg.learner
    # one torch thread by default: a small MLP, and extra threads contend with the physics
    torch.set_num_threads(int(os.environ.get("DEXRL_TORCH_THREADS", "1")))
    threads = args.threads or (1 if cfg.n_envs == 1 else os.cpu_count() or 1)
    venv = make_venv(run, cfg.n_envs, run.seed, threads=threads)
    resumed = run.checkpoint_path().is_file()
    tb, verbose = str(run.dir / "tb"), 0 if args.quiet else 1
    if resumed:
        model, vn = load_model(run, device=run.meta.get("device", "cpu"), tensorboard_log=tb,
                               verbose=verbose)  # fmt: skip
        venv = restore_vecnormalize(venv, vn) if vn else venv
        model.set_env(venv)
        model.set_random_seed(run.seed + model.num_timesteps)  # new episodes, not a replay
    else:
        if cfg.normalize:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=cfg.gamma)
        model = make_model(cfg, venv, run.seed, tb, verbose, run.meta.get("device", "cpu"))
    if not cfg.learn_std:
        freeze_std(model)
    metrics = run.metrics()
    metrics.truncate_after("timesteps", model.num_timesteps)
    end = args.timesteps or cfg.total_timesteps
    if args.iterations is not None:
        end = min(end, model.num_timesteps + args.iterations * cfg.n_steps * cfg.n_envs)
    budget = args.minutes * 60 if args.minutes is not None else math.inf
    cb = _callback(run, cfg, metrics, budget, args.quiet)
    print(f"dexrl: training {run.task} ({variant_of(run.cfg.task)}) on '{run.hand}' with SB3 "
          f"PPO ({cfg.n_envs} env(s)) → {run.dir}"
          + (f" (resumed at {model.num_timesteps:,} steps)" if resumed else ""), flush=True)  # fmt: skip
    interrupted = False
    with sigterm_as_interrupt():
        try:
            if end > model.num_timesteps:
                model.learn(total_timesteps=end - model.num_timesteps, callback=cb,
                            reset_num_timesteps=False, tb_log_name="ppo")  # fmt: skip
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if hasattr(cb, "t0") and model.num_timesteps > 0:
                cb.log_row()  # the last update's losses
            save(run, model)
            venv.close()
    print(f"dexrl: {'interrupted; ' if interrupted else ''}saved {model.num_timesteps:,} steps "
          f"to {run.checkpoint_path()}", flush=True)  # fmt: skip
    return 130 if interrupted else 0


# ---------------------------------------------------------------------------------- eval
class Actor:
    """A trained policy as the evaluation uses it: ``actor(obs [N, O], step) → [N, A]``, with
    the run's frozen observation scaling (VecNormalize) applied first. ``act``, ``reset``,
    ``obs_groups``, ``obs_dims`` and ``num_actions`` are what :mod:`dexrl.pretrained` needs."""

    def __init__(self, model, vecnorm: dict | None, deterministic: bool = True) -> None:
        self.model, self.deterministic = model, deterministic
        n = model.observation_space.shape[0]
        self.mean, self.std, self.clip = np.zeros(n), np.ones(n), np.inf
        if vecnorm is not None and vecnorm["norm_obs"]:
            rms = vecnorm["obs_rms"]
            self.mean = rms["mean"].numpy()
            self.std = np.sqrt(rms["var"].numpy() + vecnorm["epsilon"])
            self.clip = vecnorm["clip_obs"]
        self.obs_groups, self.obs_dims = ["policy"], {"policy": n}
        self.num_actions = int(model.action_space.shape[0])
        self.checkpoint_info = {"timesteps": int(model.num_timesteps)}

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.mean) / self.std, -self.clip, self.clip).astype(np.float32)

    def __call__(self, obs: np.ndarray, step: int = 0) -> np.ndarray:
        return self.model.predict(self.normalize(obs), deterministic=self.deterministic)[0]

    def act(self, arrays: dict) -> np.ndarray:
        """One env's observation groups (1-D arrays) → its action [A]."""
        return self(np.asarray(arrays["policy"], dtype=np.float32)[None])[0]

    def reset(self) -> None:
        """An MLP policy keeps no state."""


def load_actor(run, env=None, checkpoint=None, deterministic: bool = True) -> Actor:
    """The trained policy of ``run`` (a :class:`dexrl.runs.lifecycle.Run`, also a shipped one);
    ``env`` is unused (SB3 keeps the spaces in its zip)."""
    model, vn = load_model(run, checkpoint)
    return Actor(model, vn, deterministic)


def export_main(run, out_dir, argv: list[str]) -> int:
    """``dexrl export RUN``: the actor (mean action) as TorchScript, obs [B, O] → action [B, A];
    the frozen observation scaling of a ``normalize`` run is baked in (raw observations in)."""
    from dexrl.runtime import CheckpointError, atomic_write_bytes

    p = argparse.ArgumentParser(prog="dexrl export RUN", description=export_main.__doc__)
    p.add_argument("--out", default=None, help="file (default: RUN/export/policy.pt)")
    a = p.parse_args(argv)
    try:
        actor = load_actor(run)
    except CheckpointError as e:
        print(f"dexrl export: {e}", file=sys.stderr)
        return 2
    policy = actor.model.policy.to("cpu").eval()
    clip = float(actor.clip)

    class Exported(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.extractor = policy.mlp_extractor.policy_net
            self.action_net = policy.action_net
            self.register_buffer("o_mean", torch.as_tensor(actor.mean, dtype=torch.float32))
            self.register_buffer("o_std", torch.as_tensor(actor.std, dtype=torch.float32))

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            x = torch.clamp((obs - self.o_mean) / self.o_std, -clip, clip)
            return torch.clamp(self.action_net(self.extractor(x)), -1.0, 1.0)

    n_obs = policy.observation_space.shape[0]
    buf = io.BytesIO()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit, still the format here
        scripted = torch.jit.trace(Exported().eval(), torch.zeros(1, n_obs))
        probe = np.random.default_rng(0).normal(size=(8, n_obs)).astype(np.float32)
        err = float(np.abs(scripted(torch.as_tensor(probe)).numpy() - actor(probe)).max())
        torch.jit.save(scripted, buf)
    out = Path(a.out) if a.out else Path(out_dir) / "export" / "policy.pt"
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(out, buf.getvalue())
    print(f"dexrl: wrote {out} (max |Δaction| against SB3's predict {err:.1e})")
    return 0
