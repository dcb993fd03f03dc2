"""``dexrl train|eval|plot|play|export`` for in-hand reorientation (SPEC.md §1).

Training drives rsl_rl's PPO (``alg.act`` → ``env.step`` → ``alg.process_env_step`` →
``alg.compute_returns`` → ``alg.update``); dexrl adds the run folder, the compact progress line,
checkpoints with RNG and normaliser state, resume, and Ctrl-C handling.

Run folder ``ROOT/reorient/NAME``: ``run.json``, ``metrics.csv``, ``tb/`` (TensorBoard),
``checkpoints/latest.pt`` (+ ``model_<iteration>.pt``), ``eval/``, ``plots/``, ``videos/``,
``export/``.
"""

from __future__ import annotations

import argparse
import ast
import json
import math
import os
import signal
import sys
import time
import typing
from collections import deque
from dataclasses import asdict, fields, is_dataclass, replace
from pathlib import Path

import numpy as np
import torch

from dexrl.learners.ppo import PPOConfig, config_from_dict, make_ppo, preset
from dexrl.runs.common import (
    MetricsCSV,
    atomic_torch_save,
    new_run_dir,
    read_run_meta,
    write_run_meta,
)
from dexrl.tasks.reorient import ReorientConfig

TASK = "reorient"
CKPT_FORMAT = "dexrl-checkpoint-v1"
END_NAMES = ("drop", "timeout", "finished", "time_limit")


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used (missing, corrupt, other task or hand)."""


# ---------------------------------------------------------------------------------- --set
def _hints(cls) -> dict:
    import dexrl.models.scenes as scenes_mod
    import dexrl.tasks.reorient as task_mod

    ns = {**vars(task_mod), **vars(scenes_mod), "PPOConfig": PPOConfig}
    return typing.get_type_hints(cls, globalns=ns)


def settable_keys() -> dict[str, tuple[str, object]]:
    """Every ``--set`` key → (owner, type hint): PPOConfig, ReorientConfig, ``scene.*``."""
    from dexrl.models.scenes import ReorientSceneConfig

    keys: dict[str, tuple[str, object]] = {}
    for owner, cls, prefix in (
        ("ppo", PPOConfig, ""),
        ("env", ReorientConfig, ""),
        ("scene", ReorientSceneConfig, "scene."),
    ):
        hints = _hints(cls)
        for f in fields(cls):
            if f.name == "scene":
                continue
            keys[prefix + f.name] = (owner, hints[f.name])
    return keys


def _parse(text: str, hint) -> object:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        if type(None) in args and text.strip().lower() in ("none", "null", ""):
            return None
        inner = [a for a in args if a is not type(None)]
        return _parse(text, inner[0])
    if hint is bool:
        t = text.strip().lower()
        if t in ("1", "true", "yes", "on"):
            return True
        if t in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"expected true/false, got {text!r}")
    if hint is int:
        return int(text)
    if hint is float:
        return float(text)
    if hint is str:
        return text
    if origin is tuple:
        v = ast.literal_eval(text.strip())
        v = v if isinstance(v, (tuple, list)) else (v,)
        elem = args[0] if args else float
        return tuple(elem(x) for x in v)
    raise ValueError(f"cannot parse {text!r} as {hint}")


def apply_sets(ppo: PPOConfig, env: ReorientConfig, sets: list[str]):
    """``key=value`` strings → new (PPOConfig, ReorientConfig); errors list the valid keys."""
    keys = settable_keys()
    upd: dict[str, dict] = {"ppo": {}, "env": {}, "scene": {}}
    valid = "valid keys: " + ", ".join(keys)
    for s in sets:
        if "=" not in s:
            raise ValueError(f"--set expects key=value, got {s!r}; {valid}")
        k, v = s.split("=", 1)
        k = k.strip()
        if k not in keys:
            raise ValueError(f"unknown --set key {k!r}; {valid}")
        owner, hint = keys[k]
        try:
            upd[owner][k.removeprefix("scene.")] = _parse(v, hint)
        except (ValueError, SyntaxError, TypeError) as e:
            raise ValueError(f"bad value for {k}: {v!r} ({e}); expected {hint}") from e
    try:
        ppo = replace(ppo, **upd["ppo"])
        scene = replace(env.scene, **upd["scene"])
        env = replace(env, **upd["env"], scene=scene)
    except (ValueError, TypeError) as e:
        raise ValueError(f"bad --set value: {e}") from e
    return ppo, env


# Task settings per preset. The CPU preset trains with a target curriculum (targets near the
# cube's orientation first, widened to the whole of SO(3) as they are reached): on a laptop
# CPU's budget (~10⁶ steps, against the paper's ~3·10⁸) uniform targets give PPO no success
# to learn from. Evaluation always uses the paper's uniform targets (see evaluate_run).
ENV_PRESETS = {
    "paper": ReorientConfig(),
    "cpu": ReorientConfig(target_max_angle=0.8, curriculum_step=0.1, curriculum_threshold=0.4),
}


def env_preset(name: str) -> ReorientConfig:
    if name not in ENV_PRESETS:
        raise KeyError(f"unknown preset '{name}'; valid presets: {', '.join(ENV_PRESETS)}")
    return ENV_PRESETS[name]


def env_config_from_dict(d: dict) -> ReorientConfig:
    from dexrl.models.scenes import ReorientSceneConfig

    d = dict(d)
    scene = ReorientSceneConfig(**d.pop("scene", {}))
    if d.get("target_position") is not None:
        d["target_position"] = tuple(d["target_position"])
    return ReorientConfig(**d, scene=scene)


def _jsonable(cfg) -> dict:
    return json.loads(json.dumps(asdict(cfg) if is_dataclass(cfg) else cfg))


# ---------------------------------------------------------------------------------- ckpts
def save_checkpoint(path: Path, alg, env, meta: dict, iteration: int, env_steps: int) -> None:
    """Model, optimiser and normaliser state (in the state dicts), counters and RNG states."""
    ck = {
        "format": CKPT_FORMAT,
        "task": TASK,
        "hand": meta["hand"],
        "iteration": int(iteration),
        "env_steps": int(env_steps),
        "learning_rate": float(alg.learning_rate),
        "config_json": json.dumps(meta["config"]),
        **alg.save(),
        "rng": {"torch": torch.get_rng_state(), "env": env.generator.get_state()},
        "target_max_angle": float(env.task.target_max_angle),
    }
    atomic_torch_save(ck, path)


def load_checkpoint(path: str | os.PathLike, hand: str | None = None) -> dict:
    """A checkpoint read with ``weights_only=True``; clear errors for bad or foreign files."""
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"no checkpoint at '{p}'")
    try:
        ck = torch.load(p, weights_only=True, map_location="cpu")
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a bad file
        raise CheckpointError(
            f"checkpoint '{p}' is corrupt or not a dexrl checkpoint ({type(e).__name__}: "
            f"{str(e).splitlines()[0][:200] if str(e) else ''})"
        ) from e
    if not isinstance(ck, dict) or ck.get("format") != CKPT_FORMAT:
        raise CheckpointError(f"'{p}' is not a dexrl checkpoint (format {CKPT_FORMAT} expected)")
    if ck.get("task") != TASK:
        raise CheckpointError(f"checkpoint '{p}' is of task '{ck.get('task')}', not '{TASK}'")
    if hand is not None and ck.get("hand") != hand:
        raise CheckpointError(f"checkpoint '{p}' is for hand '{ck.get('hand')}', not '{hand}'")
    return ck


def _restore(alg, env, ck: dict, rng: bool = True) -> None:
    try:
        alg.load(ck, {"actor": True, "critic": True, "optimizer": True}, strict=True)
    except (RuntimeError, KeyError, ValueError) as e:
        raise CheckpointError(f"checkpoint does not match this model ({e})") from e
    alg.learning_rate = ck["learning_rate"]
    for g in alg.optimizer.param_groups:
        g["lr"] = alg.learning_rate
    if rng:
        torch.set_rng_state(ck["rng"]["torch"])
        env.generator.set_state(ck["rng"]["env"])


def _make_env(hand: str, env_cfg: ReorientConfig, num_envs: int, seed: int, threads: int):
    from dexrl.envs.reorient import ReorientVecEnv

    return ReorientVecEnv(num_envs, hand, env_cfg, seed=seed, nthread=threads)


# ---------------------------------------------------------------------------------- train
def _train_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="dexrl train reorient", description=__doc__.splitlines()[0])
    p.add_argument("--hand", default="shadow-like", help="hand name (see `dexrl models list`)")
    p.add_argument("--preset", default="cpu", help="learner preset: cpu | paper")
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a PPOConfig / ReorientConfig field (scene.* for the scene)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--iterations",
        type=int,
        default=None,
        help="iterations to run now (default: up to max_iterations)",
    )
    p.add_argument("--minutes", type=float, default=None, help="wall-clock budget")
    p.add_argument("--run-dir", default="runs", help="root folder of runs")
    p.add_argument("--name", default=None, help="run name (default: a time stamp)")
    p.add_argument("--resume", default=None, metavar="RUN", help="continue this run folder")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    return p


def _fmt_time(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(s)
    return f"{s // 3600}h{s // 60 % 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def train_main(argv: list[str]) -> int:
    args = _train_parser().parse_args(argv)
    try:
        return _train(args)
    except (CheckpointError, ValueError, KeyError, FileExistsError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"dexrl train reorient: {msg}", file=sys.stderr)
        return 2


def _train(args) -> int:
    from torch.utils.tensorboard import SummaryWriter

    threads = args.threads or os.cpu_count() or 1
    torch.set_num_threads(threads)
    ck = None
    if args.resume:
        if args.sets:
            raise ValueError("--set cannot change a resumed run; start a new run instead")
        run_dir = Path(args.resume)
        meta, ppo_cfg, env_cfg, ck = load_run(run_dir)
        hand, seed = meta["hand"], int(meta["seed"])
    else:
        from dexrl.models import hands

        hands.get(args.hand)  # unknown hands refused before any work
        ppo_cfg, env_cfg = apply_sets(preset(args.preset), env_preset(args.preset), args.sets)
        hand, seed = args.hand, args.seed
        run_dir = new_run_dir(args.run_dir, TASK, args.name)
        meta = write_run_meta(
            run_dir,
            TASK,
            {"ppo": _jsonable(ppo_cfg), "env": _jsonable(env_cfg), "preset": args.preset},
            seed,
            hand=hand,
        )
    torch.manual_seed(seed)
    env = _make_env(hand, env_cfg, ppo_cfg.num_envs, seed, threads)
    # spread the worlds over the per-target clock, so that they do not all time out together
    env.task.steps_on_target[:] = torch.randint(
        0, env_cfg.steps_per_target, (env.num_envs,), generator=env.generator
    )
    alg = make_ppo(env, ppo_cfg)
    it, env_steps = 0, 0
    if ck is not None:
        _restore(alg, env, ck)
        # the curriculum goes on where it was (training only: evaluation keeps its targets)
        env.task.target_max_angle = float(ck.get("target_max_angle", env.task.target_max_angle))
        it, env_steps = ck["iteration"], ck["env_steps"]
        env.reset()  # new episodes; the env's generator state was restored just above
    (run_dir / "checkpoints").mkdir(exist_ok=True)
    metrics = MetricsCSV(run_dir / "metrics.csv")
    metrics.truncate_after("iteration", it)
    writer = SummaryWriter(str(run_dir / "tb"), purge_step=it + 1 if it else None)
    end_it = ppo_cfg.max_iterations
    if args.iterations is not None:
        end_it = min(end_it, it + args.iterations)
    budget = args.minutes * 60 if args.minutes is not None else math.inf
    ckpt = run_dir / "checkpoints" / "latest.pt"
    print(
        f"dexrl: training {TASK} on '{hand}' ({ppo_cfg.num_envs} envs, {env.num_actions} actions)"
        f" → {run_dir}" + (f" (resumed at iteration {it})" if ck else ""),
        flush=True,
    )

    def _sigterm(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, _sigterm)
    ep_ret = torch.zeros(env.num_envs)
    window: dict[str, deque] = {k: deque(maxlen=200) for k in ("ret", "cs", "steps", "reason")}
    t0, last = time.time(), 0.0
    # wall-clock time continues across resumes (the metric curve continues)
    t_prev = float(metrics.rows[-1].get("time_s") or 0.0) if metrics.rows else 0.0
    interrupted = False
    obs = env.get_observations()
    alg.train_mode()
    try:
        while it < end_it and time.time() - t0 + last <= budget:
            ts = time.time()
            logs: dict[str, list] = {}
            rew_sum = 0.0
            reached = failed = 0
            with torch.inference_mode():
                for _ in range(ppo_cfg.num_steps_per_env):
                    actions = alg.act(obs)
                    obs, rew, done, ex = env.step(actions)
                    # PPO sees scaled rewards (PPOConfig.reward_scale); logs stay unscaled
                    alg.process_env_step(obs, rew * ppo_cfg.reward_scale, done, ex)
                    rew_sum += float(rew.mean())
                    reached += int((ex["reward_terms"]["success"] > 0).sum())
                    failed += int(((ex["end_reason"] == 1) | (ex["end_reason"] == 2)).sum())
                    ep_ret += rew
                    ids = done.nonzero().flatten()
                    if ids.numel():
                        window["ret"].extend(ep_ret[ids].tolist())
                        window["cs"].extend(ex["final_consecutive_successes"][ids].tolist())
                        window["steps"].extend(ex["final_episode_steps"][ids].tolist())
                        window["reason"].extend(ex["end_reason"][ids].tolist())
                        ep_ret[ids] = 0
                    for k, v in ex["log"].items():
                        if v.numel() == 1:
                            logs.setdefault(k, []).append(float(v))
                alg.compute_returns(obs)
            losses = alg.update()
            it += 1
            env_steps += ppo_cfg.num_steps_per_env * env.num_envs
            last = time.time() - ts
            sps = ppo_cfg.num_steps_per_env * env.num_envs / last
            row = _row(it, env_steps, sps, rew_sum / ppo_cfg.num_steps_per_env, window, losses)
            row["learning_rate"] = alg.learning_rate
            row["action_std"] = float(alg.get_policy().output_std.detach().mean())
            row["time_s"] = t_prev + time.time() - t0
            row["targets_reached"] = reached / max(1, reached + failed)
            row["target_max_angle"] = env.task.update_curriculum(row["targets_reached"])
            for k, v in logs.items():
                row[k.strip("/")] = float(np.mean(v))
            metrics.log(row)
            for k, v in row.items():
                if k != "iteration" and isinstance(v, float) and math.isfinite(v):
                    writer.add_scalar(k, v, it)
            save_checkpoint(ckpt, alg, env, meta, it, env_steps)
            if it % ppo_cfg.save_interval == 0:
                save_checkpoint(ckpt.with_name(f"model_{it}.pt"), alg, env, meta, it, env_steps)
            if not args.quiet:
                left = min((end_it - it) * last, budget - (time.time() - t0))
                print(_progress(row, end_it, left), flush=True)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        signal.signal(signal.SIGTERM, old)
        if it > 0:
            save_checkpoint(ckpt, alg, env, meta, it, env_steps)
        writer.close()
        env.close()
    print(
        f"dexrl: {'interrupted; ' if interrupted else ''}saved iteration {it} "
        f"({env_steps:,} env steps) to {ckpt}",
        flush=True,
    )
    return 130 if interrupted else 0


def _row(it, env_steps, sps, reward, window, losses) -> dict:
    nan = float("nan")
    reasons = np.asarray(window["reason"], dtype=np.int64)
    row = {
        "iteration": it,
        "env_steps": env_steps,
        "steps_per_s": sps,
        "reward": reward,
        "episode_reward": float(np.mean(window["ret"])) if window["ret"] else nan,
        "consecutive_successes": float(np.mean(window["cs"])) if window["cs"] else nan,
        "episode_steps": float(np.mean(window["steps"])) if window["steps"] else nan,
    }
    for code, name in enumerate(END_NAMES, start=1):
        row[f"ended_by_{name}"] = float((reasons == code).mean()) if reasons.size else nan
    for k, v in losses.items():
        row[f"loss_{k}"] = float(v)
    return row


def _progress(row: dict, end_it: int, left_s: float) -> str:
    return (
        f"it {row['iteration']:>5}/{end_it} | steps {row['env_steps']:>11,} | "
        f"{row['steps_per_s']:>6,.0f} sps | rew/step {row['reward']:7.3f} | "
        f"succ {row['consecutive_successes']:5.2f} | ep len {row['episode_steps']:6.1f} | "
        f"drop {row['ended_by_drop']:4.2f} | std {row['action_std']:.2f} | "
        f"ETA {_fmt_time(left_s)}"
    )


# ---------------------------------------------------------------------------------- loading
def load_run(run_dir: str | os.PathLike, checkpoint: str | None = None):
    """(meta, ppo_cfg, env_cfg, checkpoint dict) of a reorientation run folder."""
    run_dir = Path(run_dir)
    meta = read_run_meta(run_dir)
    if meta.get("task") != TASK:
        raise CheckpointError(f"'{run_dir}' is a run of task '{meta.get('task')}'")
    ppo_cfg = config_from_dict(meta["config"]["ppo"])
    env_cfg = env_config_from_dict(meta["config"]["env"])
    path = Path(checkpoint) if checkpoint else run_dir / "checkpoints" / "latest.pt"
    ck = load_checkpoint(path, hand=meta["hand"])
    return meta, ppo_cfg, env_cfg, ck


def policy_for(env, ppo_cfg: PPOConfig, ck: dict):
    """The trained actor (rsl_rl RNNModel) for ``env``, in eval mode."""
    alg = make_ppo(env, replace(ppo_cfg, num_envs=env.num_envs, num_mini_batches=1))
    _restore(alg, env, ck, rng=False)
    alg.eval_mode()
    return alg.get_policy()


# ---------------------------------------------------------------------------------- eval
def eval_main(run_dir: str, argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl eval RUN", description="SPEC.md §1 protocol")
    p.add_argument("--episodes", type=int, default=100, help="episodes per seed")
    p.add_argument("--seeds", default="42,663,9049", help="comma-separated seeds")
    p.add_argument("--num-envs", type=int, default=50, help="episodes run in parallel")
    p.add_argument("--policy", default="trained", choices=["trained", "random", "zero"])
    p.add_argument("--checkpoint", default=None, help="checkpoint file (default: latest)")
    p.add_argument("--compare", default=None, metavar="RUN2", help="second run, side by side")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument(
        "--target-max-angle",
        type=float,
        default=math.pi,
        help="targets at most this far (rad) from the cube; π (default) is the paper's protocol",
    )
    args = p.parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        print(f"dexrl eval: --seeds must be integers, got {args.seeds!r}", file=sys.stderr)
        return 2
    if not 0 < args.target_max_angle <= math.pi:
        print(
            f"dexrl eval: --target-max-angle must be in (0, π], got {args.target_max_angle}",
            file=sys.stderr,
        )
        return 2
    try:
        res = {}
        for rd in [run_dir] + ([args.compare] if args.compare else []):
            res[rd] = evaluate_run(
                rd,
                args.policy,
                seeds,
                args.episodes,
                args.num_envs,
                args.threads,
                args.checkpoint if rd == run_dir else None,
                args.target_max_angle,
            )
    except CheckpointError as e:
        print(f"dexrl eval: {e}", file=sys.stderr)
        return 2
    if args.compare:
        from dexrl.eval.reorient import compare_table
        from dexrl.runs.common import atomic_write_text

        labels = {}
        for rd in res:
            env = read_run_meta(rd)["config"]["env"]
            lab = "with target position" if env["w_dist"] > 0 else "without target position"
            lab = f"{lab} ({Path(rd).name})"
            labels[lab] = res[rd]
        table = compare_table(labels)
        out = Path(run_dir) / "eval" / f"compare_{Path(args.compare).name}.md"
        atomic_write_text(out, table)
        print(table)
        print(f"dexrl: comparison written to {out}")
    return 0


def evaluate_run(
    run_dir,
    policy="trained",
    seeds=(42, 663, 9049),
    episodes=100,
    num_envs=50,
    threads=None,
    checkpoint=None,
    target_max_angle=math.pi,
) -> dict:
    """Evaluate a run (or a baseline on its hand/config); results written under ``eval/``.

    ``target_max_angle`` < π evaluates on near targets (the reduced task of the training
    curriculum) instead of the paper's uniform SO(3) targets; results are then named
    ``<policy>_near<angle>``.
    """
    if not 0 < target_max_angle <= math.pi:
        raise ValueError(f"target_max_angle must be in (0, π], got {target_max_angle}")
    from dexrl.eval import reorient as ev

    threads = threads or os.cpu_count() or 1
    torch.set_num_threads(threads)
    meta = read_run_meta(run_dir)
    # the paper's protocol (π): targets uniform on SO(3), whatever curriculum training used
    env_cfg = replace(
        env_config_from_dict(meta["config"]["env"]),
        target_max_angle=target_max_angle,
        curriculum_step=0.0,
    )
    ppo_cfg = config_from_dict(meta["config"]["ppo"])
    ck = load_run(run_dir, checkpoint)[3] if policy == "trained" else None
    n = max(1, min(num_envs, episodes))

    def make_env(seed):
        return _make_env(meta["hand"], env_cfg, n, seed, threads)

    def make_actor(env, seed):
        if policy == "random":
            return ev.RandomActor(env.num_actions, seed)
        if policy == "zero":
            return ev.ZeroActor(env.num_actions)
        return ev.PolicyActor(policy_for(env, ppo_cfg, ck))

    print(f"dexrl: evaluating {policy} policy of {run_dir} ({episodes} episodes × seeds {seeds})")
    result = ev.evaluate(make_env, make_actor, seeds=seeds, episodes=episodes)
    if ck is not None:
        result["iteration"], result["env_steps"] = ck["iteration"], ck["env_steps"]
    near = target_max_angle < math.pi
    name = f"{policy}_near{target_max_angle:.2f}" if near else policy
    title = f"{meta['hand']}, {policy} policy, w_dist={env_cfg.w_dist}" + (
        f", near targets (≤ {target_max_angle:.2f} rad; not the paper's protocol)" if near else ""
    )
    paths = ev.write_result(Path(run_dir) / "eval", name, result, title)
    print(ev.markdown_table(result, title))
    print(f"dexrl: results in {paths['md']} and {paths['csv']}")
    return result


# ---------------------------------------------------------------------------------- plot
def plot_main(run_dirs: list[str], argv: list[str]) -> int:
    from dexrl.eval import plots

    p = argparse.ArgumentParser(prog="dexrl plot RUN...", description="curves and KDE plots")
    p.add_argument("--out", default=None, help="folder for PNGs (default: FIRST_RUN/plots)")
    p.add_argument("--policy", default="trained", help="which evaluation's positions to plot")
    args = p.parse_args(argv)
    out = Path(args.out) if args.out else Path(run_dirs[0]) / "plots"
    written = plots.training_curves(run_dirs, out)
    for rd in run_dirs:
        pos = Path(rd) / "eval" / f"positions_{args.policy}.npz"
        if pos.is_file():
            written += plots.position_kde(pos, Path(rd) / "plots", title=Path(rd).name)
        else:
            print(f"dexrl plot: no {pos} (run `dexrl eval {rd}` first) — KDE skipped")
    for w in written:
        print(f"dexrl: wrote {w}")
    return 0


# ---------------------------------------------------------------------------------- play
def play_main(run_dir: str, argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl play RUN", description="roll out; video or viewer")
    p.add_argument("--steps", type=int, default=300, help="control steps")
    p.add_argument("--seed", type=int, default=42)
    p.add_argument("--out", default=None, help="video file (.mp4 or .gif)")
    p.add_argument("--viewer", action="store_true", help="open mujoco.viewer (needs a display)")
    p.add_argument("--width", type=int, default=480)
    p.add_argument("--height", type=int, default=360)
    p.add_argument("--camera", default="side")
    p.add_argument("--policy", default="trained", choices=["trained", "random", "zero"])
    args = p.parse_args(argv)
    if not args.viewer and not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")
    from dexrl.eval import reorient as ev

    try:
        meta = read_run_meta(run_dir)
        env_cfg = env_config_from_dict(meta["config"]["env"])
        env = _make_env(meta["hand"], env_cfg, 1, args.seed, 1)
        if args.policy == "trained":
            _, ppo_cfg, _, ck = load_run(run_dir)
            actor = ev.PolicyActor(policy_for(env, ppo_cfg, ck))
        elif args.policy == "random":
            actor = ev.RandomActor(env.num_actions, args.seed)
        else:
            actor = ev.ZeroActor(env.num_actions)
    except CheckpointError as e:
        print(f"dexrl play: {e}", file=sys.stderr)
        return 2
    actor.reset(None)
    obs = env.get_observations()
    if args.viewer:
        import mujoco.viewer

        with mujoco.viewer.launch_passive(env.model, env.sim.get_data(0)) as v:
            while v.is_running():
                t = time.time()
                with torch.inference_mode():
                    obs, _, done, _ = env.step(actor(obs))
                    actor.reset(done)
                v.sync()
                time.sleep(max(0.0, env.control_dt - (time.time() - t)))
        return 0
    import importlib.util

    import imageio.v2 as imageio

    # mp4 needs the imageio-ffmpeg plugin; a GIF needs nothing
    ext = ".mp4" if importlib.util.find_spec("imageio_ffmpeg") else ".gif"
    out = Path(args.out) if args.out else Path(run_dir) / "videos" / f"play_{args.seed}{ext}"
    out.parent.mkdir(parents=True, exist_ok=True)
    frames, succ = [], 0
    for _ in range(args.steps):
        frames.append(env.render(0, width=args.width, height=args.height, camera=args.camera))
        with torch.inference_mode():
            obs, _, done, ex = env.step(actor(obs))
            actor.reset(done)
        succ = int(ex["metrics"]["consecutive_successes"][0])
    fps = round(1.0 / env.control_dt)
    try:
        imageio.mimsave(out, frames, fps=fps)
    except Exception as e:  # noqa: BLE001 - no ffmpeg backend: fall back to a GIF
        out = out.with_suffix(".gif")
        print(f"dexrl play: mp4 unavailable ({type(e).__name__}); writing {out}")
        imageio.mimsave(out, frames, duration=1000 / fps)
    env.close()
    print(f"dexrl: wrote {out} ({len(frames)} frames; consecutive successes at end {succ})")
    return 0


# ---------------------------------------------------------------------------------- export
def export_main(run_dir: str, argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl export RUN", description="ONNX + TorchScript policy")
    p.add_argument("--out", default=None, help="folder (default: RUN/export)")
    p.add_argument("--no-check", action="store_true", help="skip the equivalence check")
    args = p.parse_args(argv)
    try:
        meta, ppo_cfg, env_cfg, ck = load_run(run_dir)
    except CheckpointError as e:
        print(f"dexrl export: {e}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path(run_dir) / "export"
    out.mkdir(parents=True, exist_ok=True)
    env = _make_env(meta["hand"], env_cfg, 1, 42, 1)
    model = policy_for(env, ppo_cfg, ck)
    jit_path, onnx_path = out / "policy.pt", out / "policy.onnx"
    jit = torch.jit.script(model.as_jit().cpu().eval())
    jit.save(str(jit_path))
    onnx_model = model.as_onnx(verbose=False).cpu().eval()
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            onnx_model,
            onnx_model.get_dummy_inputs(),
            str(onnx_path),
            export_params=True,
            opset_version=18,
            input_names=onnx_model.input_names,
            output_names=onnx_model.output_names,
            dynamo=False,
        )
    print(f"dexrl: wrote {jit_path} and {onnx_path}")
    if not args.no_check:
        err = check_export(env, model, jit_path, onnx_path)
        print(f"dexrl: exported policies match PyTorch (max |Δaction| {err:.2e})")
    env.close()
    return 0


def check_export(env, model, jit_path: Path, onnx_path: Path, steps: int = 20) -> float:
    """Roll ``env`` with ``model``; TorchScript and ONNX must give the same actions.

    ONNX is run with onnxruntime when installed; otherwise the graph is checked by
    ``onnx.checker``. Returns the largest absolute action difference.
    """
    import onnx

    onnx.checker.check_model(onnx.load(str(onnx_path)))
    try:
        import onnxruntime as ort

        sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    except ImportError:
        sess = None
    jit = torch.jit.load(str(jit_path))
    jit.reset()
    model.reset(None)
    hsz, layers = model.rnn.rnn.hidden_size, model.rnn.rnn.num_layers
    h = np.zeros((layers, 1, hsz), np.float32)
    c = np.zeros((layers, 1, hsz), np.float32)
    obs = env.get_observations()
    worst = 0.0
    for _ in range(steps):
        with torch.inference_mode():
            ref = model(obs, stochastic_output=False)
            x = obs["policy"]
            a_jit = jit(x)
        worst = max(worst, float((a_jit - ref).abs().max()))
        if sess is not None:
            feeds = {"obs": x.numpy(), "h_in": h}
            if "c_in" in [i.name for i in sess.get_inputs()]:
                feeds["c_in"] = c
            outs = sess.run(None, feeds)
            h = outs[1]
            if len(outs) > 2:
                c = outs[2]
            worst = max(worst, float(np.abs(outs[0] - ref.numpy()).max()))
        obs, _, done, _ = env.step(ref)
        if bool(done.any()):
            break
    if worst > 1e-4:
        raise RuntimeError(f"exported policy differs from PyTorch (max |Δaction| {worst:.3g})")
    return worst
