"""``dexrl train|eval|plot|play|export`` for pen spinning: Stable-Baselines3 PPO (SPEC.md §4).

A run folder (runs/common.py conventions) holds ``run.json`` (task ``pen-spin``, the variant,
the resolved PPO and env settings, seed), ``metrics.csv`` (one row per PPO update: reward,
KL, entropy, value loss, ...), TensorBoard event files under ``tb/``, and checkpoints
``ckpt_<steps>.zip`` plus ``final.zip``, all written atomically.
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


def _coerce(old: Any, value: str) -> Any:
    if isinstance(old, bool):
        return value.lower() in ("1", "true", "yes")
    if isinstance(old, tuple):
        return tuple(int(v) for v in value.split(",") if v)
    return type(old)(value)


def parse_sets(items: list[str]) -> tuple[PPOConfig, dict[str, str]]:
    """``key=value`` items → (PPO config, env overrides); unknown keys refused, valid listed.

    PPO keys are the PPOConfig fields; env keys are ``hand``, ``actuators`` (comma list),
    ``init_noise``, ``scene.*``, ``task.*`` and ``task.weights.<term>``.
    """
    ppo = PPOConfig()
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
    """``model.save`` through a temporary file and ``os.replace`` (a kill never leaves half)."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".zip")
    os.close(fd)
    try:
        model.save(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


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
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    if a.resume:
        run_dir = Path(a.resume)
        meta = common.read_run_meta(run_dir)
        if meta.get("task") != TASK:
            raise SystemExit(f"'{run_dir}' is a '{meta.get('task')}' run, not {TASK}")
        variant = meta["variant"]
        cfg = meta["config"]
        ppo = PPOConfig(**{k: tuple(v) if k == "net_arch" else v for k, v in cfg["ppo"].items()})
        env_over = cfg["env"]
        seed = meta["seed"]
        if a.set:
            ppo2, env2 = parse_sets(a.set)
            ppo = replace(ppo, **{k: v for k, v in asdict(ppo2).items() if k in _set_keys(a.set)})
            env_over.update(env2)
    else:
        variant, seed = a.variant, a.seed
        ppo, env_over = parse_sets(a.set)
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
            policy_kwargs={"net_arch": list(ppo.net_arch)},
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


def load_model(run_dir: Path):
    from stable_baselines3 import PPO

    path = run_dir / "final.zip"
    if not path.is_file():
        path = latest_checkpoint(run_dir)
    if path is None:
        raise SystemExit(f"'{run_dir}' has no final.zip or checkpoint")
    return PPO.load(path, device="cpu")


def evaluate_rows(
    runs: dict[str, Path],
    cfg: ev.EvalConfig,
    env_over: dict[str, Any] | None = None,
    deterministic: bool = True,
) -> dict[str, dict[str, tuple[float, float]]]:
    """Scripted and random rows (always) plus one row per named PPO run."""
    env_over = dict(env_over or {})
    base = lambda: envs.PenSpinEnv(**env_over)  # noqa: E731
    results = {
        "scripted gait": ev.evaluate(
            base,
            lambda env, s: ev.scripted_gait(env.actuators, env.cfg.task.max_episode_steps),
            cfg,
        ),
        "random": ev.evaluate(base, lambda env, s: ev.random_policy(len(env.actuators), s), cfg),
    }
    for name, run_dir in runs.items():
        _, _, factory = _run_env_factory(run_dir)
        model = load_model(run_dir)
        results[name] = ev.evaluate(
            factory, lambda env, s, m=model: ev.sb3_policy(m, deterministic), cfg
        )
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
        model = load_model(r)
        ep = ev.run_episode(env, ev.sb3_policy(model), a.seed, a.max_steps, record=True)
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
    model = load_model(run)
    frames = []
    policy = ev.sb3_policy(model)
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
    """The PPO actor (deterministic mean action) as TorchScript: obs [B, O] → action [B, A]."""
    p = argparse.ArgumentParser(prog="dexrl export RUN")
    p.add_argument("--out", default=None, help="default RUN/policy.pt")
    a = p.parse_args(argv)
    import torch

    run = Path(run_dir)
    model = load_model(run)
    policy = model.policy.to("cpu").eval()

    class Actor(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.extractor = policy.mlp_extractor.policy_net
            self.action_net = policy.action_net

        def forward(self, obs: torch.Tensor) -> torch.Tensor:
            return torch.clamp(self.action_net(self.extractor(obs)), -1.0, 1.0)

    n_obs = policy.observation_space.shape[0]
    scripted = torch.jit.trace(Actor().eval(), torch.zeros(1, n_obs))
    out = Path(a.out or run / "policy.pt")
    buf = __import__("io").BytesIO()
    torch.jit.save(scripted, buf)
    common.atomic_write_bytes(out, buf.getvalue())
    print(f"wrote {out}")
    return 0
