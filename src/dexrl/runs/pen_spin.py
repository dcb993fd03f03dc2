"""``dexrl train|eval|plot|play|export`` for pen spinning: Stable-Baselines3 PPO (SPEC.md §4).

A run folder (runs/common.py conventions) holds ``run.json`` (task ``pen-spin``, the variant,
the resolved PPO and env settings, seed), ``metrics.csv`` (one row per PPO update: reward,
KL, entropy, value loss, ...), TensorBoard event files under ``tb/``, and checkpoints
``ckpt_<steps>.zip`` plus ``final.zip``, all written atomically. With ``normalize`` (the
``cpu`` preset) the VecNormalize statistics are saved next to every checkpoint
(``ckpt_<steps>.vecnorm.pkl``, ``final.vecnorm.pkl``) and applied whenever the policy is
loaded (eval, plot, play, export), so that a policy always sees observations scaled as in
training.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import tempfile
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from dexrl.envs import pen_spin as envs
from dexrl.eval import pen_spin as ev
from dexrl.runs import common

TASK = "pen-spin"
VARIANTS = ("full", "sparse", "notouch")


@dataclass(frozen=True)
class PPOConfig:
    """Stable-Baselines3 PPO settings; defaults are SPEC.md §4's."""

    learning_rate: float = 3e-4
    """Adam step size (SPEC.md §4)."""
    gamma: float = 0.99
    """Discount (SPEC.md §4)."""
    gae_lambda: float = 0.95
    """GAE λ (SPEC.md §4)."""
    clip_range: float = 0.2
    """PPO clip (SPEC.md §4)."""
    ent_coef: float = 0.01
    """Entropy bonus (SPEC.md §4)."""
    vf_coef: float = 0.5
    """Value-loss weight (SPEC.md §4)."""
    batch_size: int = 2048
    """Minibatch size (SPEC.md §4)."""
    n_epochs: int = 10
    """Epochs per update (SPEC.md §4)."""
    n_steps: int = 8192
    """Rollout length per env per update (SPEC.md §4)."""
    n_envs: int = 1
    """Parallel envs (DummyVecEnv; >1 uses SubprocVecEnv). One on a 2-core machine."""
    net_arch: tuple[int, ...] = (256, 256, 256)
    """MlpPolicy hidden layers (SPEC.md §4: 3 layers)."""
    max_grad_norm: float = 0.5
    """Gradient clip (SB3 default)."""
    checkpoint_every: int = 50_000
    """Save a checkpoint every this many timesteps."""
    log_std_init: float = 0.0
    """Initial log std of the Gaussian policy (SB3's default 0: std 1, as wide as the action
    range; SPEC.md §4 does not say)."""
    use_sde: bool = False
    """Generalised state-dependent exploration (SB3 ``use_sde``); off in SPEC.md §4. The
    exploration noise is then a linear function of the policy's features with weights drawn
    every ``sde_sample_freq`` steps, not white noise drawn afresh every step."""
    sde_sample_freq: int = -1
    """With ``use_sde``: redraw the noise weights every this many steps (−1: once a rollout)."""
    normalize: bool = False
    """Wrap the env in VecNormalize (running observation and return normalisation); its
    statistics are saved with every checkpoint. Off in SPEC.md §4."""


PRESETS: dict[str, PPOConfig] = {
    "paper": PPOConfig(),
    # Deviations from SPEC.md §4 for this 2-core CPU (measured with 100k-step PPO runs of
    # the full variant, seed 0, evaluated on 3 seeds × 3 episodes with mean actions):
    # - n_steps 2048 / batch 512: ~580 env steps/s here, so n_steps 8192 would give only 24
    #   PPO updates in the 200k steps (~6 min) a variant gets, 2048 gives 97;
    # - log_std_init −1 (std 0.37 instead of 1): with std 1 the sampled actions are close to
    #   uniform noise over the whole range, the noise itself spins the pen, and PPO learned a
    #   mean action that does nothing on its own (deterministic evaluation ≈ zero action);
    # - normalize: VecNormalize on observations and returns (per-step rewards span 0.1 to
    #   −60: the reverse-motion penalty of noisy actions dominates the value targets);
    # - and the env's clock observation (PRESET_ENV below).
    # Tried and dropped (100k steps, deterministic evaluation): log_std_init −2 (too little
    # exploration: never spins), ent_coef 0 and gSDE with log_std_init −2 (both: the mean
    # action still does nothing, only the noise spins the pen).
    "cpu": PPOConfig(n_steps=2048, batch_size=512, log_std_init=-1.0, normalize=True),
}
"""``paper``: SPEC.md §4 exactly; ``cpu``: the settings this CPU's benchmark uses."""

PRESET_ENV: dict[str, dict[str, str]] = {
    "paper": {},
    # the clock (PenSpinEnvConfig.clock_hz): without it the deterministic policy reached
    # 1.35 rad / 17 % success (100k steps), with it 1.96 rad / 56 % (same budget and seed)
    "cpu": {"clock_hz": "1.0"},
}
"""Env settings a preset adds (``--set`` overrides them)."""


def _coerce(old: Any, value: str) -> Any:
    if isinstance(old, bool):
        return value.lower() in ("1", "true", "yes")
    if isinstance(old, tuple):
        return tuple(int(v) for v in value.split(",") if v)
    return type(old)(value)


def parse_sets(items: list[str], base: PPOConfig | None = None) -> tuple[PPOConfig, dict[str, str]]:
    """``key=value`` items → (PPO config, env overrides); unknown keys refused, valid listed.

    PPO keys are the PPOConfig fields; env keys are ``hand``, ``actuators`` (comma list),
    ``init_noise``, ``scene.*``, ``task.*`` and ``task.weights.<term>``.
    """
    ppo = base or PPOConfig()
    env_over: dict[str, str] = {}
    ppo_keys = {f.name for f in fields(PPOConfig)}
    env_keys = set(envs.config_fields(envs.PenSpinEnvConfig())) - {"touch", "task.sparse"}
    weight_keys = {f"task.weights.{k}" for k in envs.task.REWARD_TERMS}
    for item in items:
        if "=" not in item:
            raise SystemExit(f"dexrl train pen-spin: --set expects key=value, got '{item}'")
        key, value = item.split("=", 1)
        if key in ppo_keys:
            ppo = replace(ppo, **{key: _coerce(getattr(ppo, key), value)})
        elif key in env_keys or key in weight_keys:
            env_over[key] = value
        else:
            valid = sorted(ppo_keys) + sorted(env_keys) + sorted(weight_keys)
            raise SystemExit(
                f"dexrl train pen-spin: unknown setting '{key}'; valid: {', '.join(valid)}"
            )
    return ppo, env_over


def variant_kwargs(variant: str) -> dict[str, bool]:
    """The env switches of a variant: full, sparse (success reward only), notouch."""
    if variant not in VARIANTS:
        raise SystemExit(f"unknown variant '{variant}'; valid: {', '.join(VARIANTS)}")
    return {"touch": variant != "notouch", "sparse": variant == "sparse"}


def make_env(variant: str, env_over: dict[str, Any], render_mode: str | None = None):
    from stable_baselines3.common.monitor import Monitor

    env = envs.PenSpinEnv(render_mode=render_mode, **variant_kwargs(variant), **env_over)
    return Monitor(env, info_keywords=("rotation", "is_success"))


# ---------------------------------------------------------------------------------------------
# train
# ---------------------------------------------------------------------------------------------


def atomic_save(model, path: Path) -> None:
    """``model.save`` through a temporary file and ``os.replace`` (a kill never leaves half).

    When the model's env is a VecNormalize, its statistics go to ``<stem>.vecnorm.pkl``
    (written first, so a checkpoint never exists without its statistics).
    """
    from stable_baselines3.common.vec_env import VecNormalize

    venv = model.get_env()
    if isinstance(venv, VecNormalize):
        _atomic(venv.save, vecnorm_path(path), ".pkl")
    _atomic(model.save, path, ".zip")


def _atomic(save, path: Path, suffix: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=suffix)
    os.close(fd)
    try:
        save(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def vecnorm_path(ckpt: Path) -> Path:
    """The VecNormalize statistics saved with a checkpoint ``x.zip``: ``x.vecnorm.pkl``."""
    return ckpt.with_name(f"{ckpt.stem}.vecnorm.pkl")


def latest_checkpoint(run_dir: Path) -> Path | None:
    def steps(p: Path) -> int:
        m = re.match(r"ckpt_(\d+)\.zip$", p.name)
        return int(m.group(1)) if m else -1

    ckpts = sorted((p for p in run_dir.glob("ckpt_*.zip") if steps(p) >= 0), key=steps)
    return ckpts[-1] if ckpts else None


def _callback(run_dir: Path, ppo: PPOConfig, metrics: common.MetricsCSV):
    from stable_baselines3.common.callbacks import BaseCallback

    class PenSpinCallback(BaseCallback):
        """Atomic checkpoints (SB3's CheckpointCallback writes in place) and metrics.csv rows."""

        def __init__(self) -> None:
            super().__init__()
            self._last_ckpt = 0
            self._ep_rot: list[float] = []
            self._ep_succ: list[float] = []

        def _on_training_start(self) -> None:
            self._last_ckpt = self.num_timesteps

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                if "episode" in info:
                    self._ep_rot.append(float(info["rotation"]))
                    self._ep_succ.append(float(info["rotation"] > 2.9))
            if self.num_timesteps - self._last_ckpt >= ppo.checkpoint_every:
                atomic_save(self.model, run_dir / f"ckpt_{self.num_timesteps}.zip")
                self._last_ckpt = self.num_timesteps
            return True

        def _on_rollout_end(self) -> None:
            # SB3 dumps (and clears) its rollout/* values before train(); keep our own copy
            buf = list(self.model.ep_info_buffer or [])
            self._pending = {}
            if buf:
                self._pending["rollout/ep_rew_mean"] = float(np.mean([e["r"] for e in buf]))
                self._pending["rollout/ep_len_mean"] = float(np.mean([e["l"] for e in buf]))
            if self._ep_rot:
                self._pending["rollout/ep_rotation"] = float(np.mean(self._ep_rot))
                self._pending["rollout/success_rate"] = float(np.mean(self._ep_succ))
                for k in ("rollout/ep_rotation", "rollout/success_rate"):
                    self.logger.record(k, self._pending[k])

        def _on_rollout_start(self) -> None:
            # the logger holds the previous update's train/* values now (train() ran between)
            vals = {k: float(v) for k, v in self.logger.name_to_value.items() if _is_number(v)}
            vals.update(getattr(self, "_pending", {}))
            if vals:
                metrics.log({"timesteps": self.num_timesteps, **vals})
            self._pending = {}
            self._ep_rot, self._ep_succ = [], []

    return PenSpinCallback()


def train_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl train pen-spin", description=__doc__)
    p.add_argument("--variant", choices=VARIANTS, default="full")
    p.add_argument("--timesteps", type=int, default=200_000, help="total timesteps (SPEC ≥ 200k)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--preset", choices=sorted(PRESETS), default="paper",
        help="PPO settings: paper (SPEC.md §4) or cpu (this machine; see PRESETS)",
    )  # fmt: skip
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--resume", default=None, metavar="RUN", help="continue a run folder")
    p.add_argument("--run-dir", default="runs", metavar="ROOT")
    p.add_argument("--name", default=None)
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    # one env, a small MLP: extra torch threads only contend with the physics (2-core machine)
    torch.set_num_threads(ppo_threads())
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

    if a.resume:
        run_dir = Path(a.resume)
        meta = common.read_run_meta(run_dir)
        if meta.get("task") != TASK:
            raise SystemExit(f"'{run_dir}' is a '{meta.get('task')}' run, not {TASK}")
        variant = meta["variant"]
        cfg = meta["config"]
        ppo = PPOConfig(**{k: tuple(v) if k == "net_arch" else v for k, v in cfg["ppo"].items()})
        # the preset is recorded in the resolved settings; --preset is ignored on resume
        env_over = cfg["env"]
        seed = meta["seed"]
        if a.set:
            ppo2, env2 = parse_sets(a.set)
            ppo = replace(ppo, **{k: v for k, v in asdict(ppo2).items() if k in _set_keys(a.set)})
            env_over.update(env2)
    else:
        variant, seed = a.variant, a.seed
        ppo, env_over = parse_sets(a.set, PRESETS[a.preset])
        env_over = {**PRESET_ENV[a.preset], **env_over}
        envs.PenSpinEnv(**variant_kwargs(variant), **env_over).close()  # fail fast on bad names
        run_dir = common.new_run_dir(a.run_dir, TASK, a.name)
        cfg = {"ppo": asdict(ppo), "env": env_over}
        common.write_run_meta(run_dir, TASK, cfg, seed, variant=variant)

    vec_cls = SubprocVecEnv if ppo.n_envs > 1 else DummyVecEnv
    venv = make_vec_env(
        lambda: make_env(variant, env_over), n_envs=ppo.n_envs, seed=seed, vec_env_cls=vec_cls
    )
    metrics = common.MetricsCSV(run_dir / common.METRICS)
    ckpt = latest_checkpoint(run_dir) if a.resume else None
    if ppo.normalize:
        if ckpt is not None and vecnorm_path(ckpt).is_file():
            venv = VecNormalize.load(str(vecnorm_path(ckpt)), venv)
        else:
            venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=ppo.gamma)
    if ckpt is not None:
        model = PPO.load(ckpt, env=venv, tensorboard_log=str(run_dir / "tb"))
        metrics.truncate_after("timesteps", model.num_timesteps)
        if not a.quiet:
            print(f"resuming {ckpt} at {model.num_timesteps} timesteps")
    else:
        if a.resume:
            raise SystemExit(f"'{run_dir}' has no ckpt_*.zip checkpoint to resume from")
        model = PPO(
            "MlpPolicy",
            venv,
            learning_rate=ppo.learning_rate,
            n_steps=ppo.n_steps,
            batch_size=min(ppo.batch_size, ppo.n_steps * ppo.n_envs),
            n_epochs=ppo.n_epochs,
            gamma=ppo.gamma,
            gae_lambda=ppo.gae_lambda,
            clip_range=ppo.clip_range,
            ent_coef=ppo.ent_coef,
            vf_coef=ppo.vf_coef,
            max_grad_norm=ppo.max_grad_norm,
            use_sde=ppo.use_sde,
            sde_sample_freq=ppo.sde_sample_freq,
            policy_kwargs={"net_arch": list(ppo.net_arch), "log_std_init": ppo.log_std_init},
            tensorboard_log=str(run_dir / "tb"),
            seed=seed,
            verbose=0 if a.quiet else 1,
        )
    remaining = a.timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(
            total_timesteps=remaining,
            callback=_callback(run_dir, ppo, metrics),
            reset_num_timesteps=False,
            tb_log_name="ppo",
        )
    # a final row with the last update's losses
    vals = {k: float(v) for k, v in model.logger.name_to_value.items() if _is_number(v)}
    if vals:
        metrics.log({"timesteps": model.num_timesteps, **vals})
    atomic_save(model, run_dir / f"ckpt_{model.num_timesteps}.zip")
    atomic_save(model, run_dir / "final.zip")
    venv.close()
    if not a.quiet:
        print(f"run folder: {run_dir}")
    return 0


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.number)) and not isinstance(v, bool)


def ppo_threads() -> int:
    return int(os.environ.get("DEXRL_TORCH_THREADS", "1"))


def _set_keys(items: list[str]) -> set[str]:
    return {i.split("=", 1)[0] for i in items}


# ---------------------------------------------------------------------------------------------
# eval
# ---------------------------------------------------------------------------------------------


def _run_env_factory(run_dir: Path):
    meta = common.read_run_meta(run_dir)
    variant, env_over = meta["variant"], meta["config"]["env"]
    return variant, env_over, lambda: envs.PenSpinEnv(**variant_kwargs(variant), **env_over)


def _model_path(run_dir: Path) -> Path:
    path = run_dir / "final.zip"
    if not path.is_file():
        path = latest_checkpoint(run_dir)
    if path is None:
        raise SystemExit(f"'{run_dir}' has no final.zip or checkpoint")
    return path


def load_model(run_dir: Path):
    """The run's final (else latest) PPO model. See :func:`load_obs_norm` for its scaling."""
    from stable_baselines3 import PPO

    return PPO.load(_model_path(run_dir), device="cpu")


def load_obs_norm(run_dir: Path):
    """The observation scaling the run's policy was trained with: obs [O] → obs [O].

    The identity unless the run used ``normalize``; then VecNormalize's frozen statistics,
    ``clip((obs − mean) / sqrt(var + eps), ±clip_obs)``, saved with the checkpoint.
    """
    import pickle

    path = vecnorm_path(_model_path(run_dir))
    if not path.is_file():
        if common.read_run_meta(run_dir)["config"]["ppo"].get("normalize"):
            raise SystemExit(f"'{run_dir}' was trained with normalize but '{path}' is missing")
        return lambda obs: obs
    with open(path, "rb") as f:
        vn = pickle.load(f)
    rms, eps, clip = vn.obs_rms, vn.epsilon, vn.clip_obs
    mean, std = rms.mean.astype(np.float32), np.sqrt(rms.var + eps).astype(np.float32)
    return lambda obs: np.clip((obs - mean) / std, -clip, clip).astype(np.float32)


def load_policy(run_dir: Path, deterministic: bool = True) -> ev.Policy:
    """The run's policy as the evaluation protocol uses it (observation scaling included)."""
    return ev.sb3_policy(load_model(run_dir), deterministic, load_obs_norm(run_dir))


def evaluate_rows(
    runs: dict[str, Path],
    cfg: ev.EvalConfig,
    env_over: dict[str, Any] | None = None,
    deterministic: bool = True,
) -> dict[str, dict[str, tuple[float, float]]]:
    """Scripted (phase-timed and wave), random rows (always) plus one row per named PPO run."""
    env_over = dict(env_over or {})
    base = lambda: envs.PenSpinEnv(**env_over)  # noqa: E731
    results = {
        "scripted gait": ev.evaluate(
            base,
            lambda env, s: ev.scripted_gait(env.actuators, env.cfg.task.max_episode_steps),
            cfg,
        ),
        "scripted wave gait": ev.evaluate(
            base, lambda env, s: ev.wave_gait(env.actuators, dt=env.dt), cfg
        ),
        "random": ev.evaluate(base, lambda env, s: ev.random_policy(len(env.actuators), s), cfg),
    }
    for name, run_dir in runs.items():
        _, _, factory = _run_env_factory(run_dir)
        policy = load_policy(run_dir, deterministic)
        results[name] = ev.evaluate(factory, lambda env, s, pol=policy: pol, cfg)
    return results


def row_name(run_dir: Path) -> str:
    meta = common.read_run_meta(run_dir)
    v = meta.get("variant", "full")
    return {"full": "PPO (full)", "sparse": "PPO (sparse reward)", "notouch": "PPO (no touch)"}[v]


def eval_main(run_dir: str, argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl eval RUN", description="Evaluate pen-spinning rows.")
    p.add_argument("--rows", nargs="*", default=[], metavar="RUN", help="more runs as rows")
    p.add_argument("--episodes", type=int, default=5, help="episodes per seed")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--out", default=None, help="folder for eval.csv / eval.md (default RUN)")
    p.add_argument("--stochastic", action="store_true", help="sample PPO actions (not the mean)")
    a = p.parse_args(argv)
    run = Path(run_dir)
    _, env_over, _ = _run_env_factory(run)
    runs: dict[str, Path] = {}
    for r in [run, *map(Path, a.rows)]:
        name = row_name(r)
        while name in runs:
            name += "'"
        runs[name] = r
    cfg = ev.EvalConfig(seeds=tuple(a.seeds), episodes=a.episodes, max_steps=a.max_steps)
    # the baselines use the hand and scene of the evaluated run
    base_over = {k: v for k, v in env_over.items()}
    results = evaluate_rows(runs, cfg, base_over, deterministic=not a.stochastic)
    csv_path, md_path = ev.write_tables(results, a.out or run)
    print(ev.to_markdown(results))
    print(f"wrote {csv_path} and {md_path}")
    return 0


# ---------------------------------------------------------------------------------------------
# plot
# ---------------------------------------------------------------------------------------------

CURVES = {
    "reward": "rollout/ep_rew_mean",
    "KL": "train/approx_kl",
    "entropy": "train/entropy_loss",
    "value loss": "train/value_loss",
    "rotation": "rollout/ep_rotation",
}


def plot_main(run_dirs: list[str], argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl plot RUN...", description="Pen-spinning plots.")
    p.add_argument("--out", default=None, help="folder for the PNGs (default: the first run)")
    p.add_argument("--seed", type=int, default=0, help="episode seed for the touch plots")
    p.add_argument("--max-steps", type=int, default=None)
    a = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(a.out or run_dirs[0])
    out.mkdir(parents=True, exist_ok=True)
    written = []
    # training curves, from metrics.csv (the same numbers as the TensorBoard events)
    fig, axes = plt.subplots(1, len(CURVES), figsize=(4 * len(CURVES), 3.2))
    for r in run_dirs:
        rows = common.read_metrics(r)
        for ax, (label, key) in zip(axes, CURVES.items(), strict=True):
            pts = [(row["timesteps"], row[key]) for row in rows if key in row]
            if pts:
                ax.plot(*zip(*pts, strict=True), label=Path(r).name)
            ax.set_title(label)
            ax.set_xlabel("timesteps")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "training_curves.png", dpi=90)
    plt.close(fig)
    written.append(out / "training_curves.png")
    # touch activation over one episode, and the contact heat map, for each run's policy
    for r in map(Path, run_dirs):
        _, _, factory = _run_env_factory(r)
        env = factory()
        ep = ev.run_episode(env, load_policy(r), a.seed, a.max_steps, record=True)
        env.close()
        fig, ax = plt.subplots(figsize=(8, 3.2))
        t = np.arange(len(ep["touch"])) * env.dt
        for i, f in enumerate(envs.task.FINGERS):
            ax.plot(t, ep["touch"][:, i], label=f)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("fingertip touch (N)")
        ax.set_title(f"{r.name}: per-fingertip touch")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / f"touch_{r.name}.png", dpi=90)
        plt.close(fig)
        heat = ep["contacts"].mean(axis=0)  # [5 fingers, 3 sites]: share of steps in contact
        fig, ax = plt.subplots(figsize=(4.5, 4))
        im = ax.imshow(heat, cmap="viridis", vmin=0)
        ax.set_xticks(range(3), envs.task.PEN_SITES)
        ax.set_yticks(range(5), envs.task.FINGERS)
        ax.set_title(f"{r.name}: contact share")
        fig.colorbar(im, ax=ax)
        fig.tight_layout()
        fig.savefig(out / f"contact_heatmap_{r.name}.png", dpi=90)
        plt.close(fig)
        written += [out / f"touch_{r.name}.png", out / f"contact_heatmap_{r.name}.png"]
    for w in written:
        print(f"wrote {w}")
    return 0


# ---------------------------------------------------------------------------------------------
# play / export
# ---------------------------------------------------------------------------------------------


def play_main(run_dir: str, argv: list[str]) -> int:
    """Roll out the policy offscreen and write an MP4 (``--out``) or print its metrics."""
    p = argparse.ArgumentParser(prog="dexrl play RUN")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--video", default=None, help="write an .mp4 here (needs imageio)")
    p.add_argument("--max-steps", type=int, default=None)
    a = p.parse_args(argv)
    run = Path(run_dir)
    variant, env_over, _ = _run_env_factory(run)
    env = envs.PenSpinEnv(
        render_mode="rgb_array" if a.video else None, **variant_kwargs(variant), **env_over
    )
    frames = []
    policy = load_policy(run)
    if a.video:
        base = policy

        def policy(obs, step):
            frames.append(env.render())
            return base(obs, step)

    ep = ev.run_episode(env, policy, a.seed, a.max_steps)
    env.close()
    print(json.dumps({k: ep[k] for k in ev.METRICS}))
    if a.video:
        import imageio

        imageio.mimsave(a.video, frames, fps=int(round(1 / env.dt)))
        print(f"wrote {a.video}")
    return 0


def export_main(run_dir: str, argv: list[str]) -> int:
    """The PPO actor (deterministic mean action) as TorchScript: obs [B, O] → action [B, A].

    A run trained with ``normalize`` gets its frozen observation scaling baked in: the exported
    actor takes raw observations.
    """
    p = argparse.ArgumentParser(prog="dexrl export RUN")
    p.add_argument("--out", default=None, help="default RUN/policy.pt")
    a = p.parse_args(argv)
    import torch

    run = Path(run_dir)
    model = load_model(run)
    policy = model.policy.to("cpu").eval()
    n_obs = policy.observation_space.shape[0]
    load_obs_norm(run)  # refuses a normalize run whose statistics are missing
    o_mean, o_std, clip = torch.zeros(n_obs), torch.ones(n_obs), float("inf")
    vn_path = vecnorm_path(_model_path(run))
    if vn_path.is_file():
        import pickle

        with open(vn_path, "rb") as f:
            vn = pickle.load(f)
        o_mean = torch.as_tensor(vn.obs_rms.mean, dtype=torch.float32)
        o_std = torch.as_tensor(np.sqrt(vn.obs_rms.var + vn.epsilon), dtype=torch.float32)
        clip = float(vn.clip_obs)

    class Actor(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.extractor = policy.mlp_extractor.policy_net
            self.action_net = policy.action_net
            self.register_buffer("o_mean", o_mean)
            self.register_buffer("o_std", o_std)

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            x = torch.clamp((obs - self.o_mean) / self.o_std, -clip, clip)
            return torch.clamp(self.action_net(self.extractor(x)), -1.0, 1.0)

    scripted = torch.jit.trace(Actor().eval(), torch.zeros(1, n_obs))
    out = Path(a.out or run / "policy.pt")
    buf = __import__("io").BytesIO()
    torch.jit.save(scripted, buf)
    common.atomic_write_bytes(out, buf.getvalue())
    print(f"wrote {out}")
    return 0
