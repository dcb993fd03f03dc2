"""``dexrl eval | plot | play`` for rotate-z runs and shipped policies (docs/tasks/rotate-z.md
"Evaluation").

``dexrl eval RUN`` runs the protocol: seeds 42, 663, 9049 × ``--episodes`` (default 20)
full episodes each, on the run's hand and task config; it reports the mean total rotation per
episode (rad), the mean ω_z (rad/s), drops per 100 episodes and the episode length, for the
trained policy or (``--policy random|zero``) a baseline. Results go to ``RUN/eval/POLICY.{csv,
md,json}``. ``dexrl plot RUN...`` draws the training curves; ``dexrl play RUN`` writes a video.
"""

from __future__ import annotations

import csv
import io
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from dexrl.eval import play, protocol
from dexrl.pretrained import eval_task_config, open_target
from dexrl.runtime import CheckpointError, atomic_write_text

SEEDS = protocol.SEEDS
EPISODES = 20
COLUMNS = ("seed", "episodes", "rotation", "rotation_std", "angvel_z", "rate", "episode_steps",
           "drops", "drops_per_100", "time_limits")  # fmt: skip
CURVES = (
    ("reward", "mean reward per step"),
    ("final/rotation", "rotation per episode at its end (rad)"),
    ("metrics/angvel_z", "mean ω_z (rad/s)"),
    ("ended_by_drop", "share of ended episodes that dropped"),
)
"""Training curves of rotate-z (``metrics.csv`` keys → axis label)."""


# ---------------------------------------------------------------------------------- protocol
def run_episodes(env, actor, episodes: int) -> dict[str, np.ndarray]:
    """Roll ``actor`` in ``env`` (an rsl_rl VecEnv) until each env ended its quota of episodes
    (its first ones, so that short episodes are not over-sampled) → per-episode arrays:
    ``rotation`` (rad, signed), ``angvel_z_sum`` (Σ of the ω_z sampled at each control step,
    rad/s), ``episode_steps``, ``duration`` (s) and ``end_reason``
    (:class:`dexrl.tasks.base.EndReason`)."""
    n = env.num_envs
    quota = protocol.episode_quota(n, episodes)
    count = torch.zeros(n, dtype=torch.long)
    wz_sum = torch.zeros(n, dtype=torch.float64)
    out: dict[str, list] = {k: [] for k in ("rotation", "angvel_z_sum", "episode_steps",
                                             "duration", "end_reason")}  # fmt: skip
    actor.reset(None)
    obs = env.get_observations()
    while (count < quota).any():
        active = count < quota
        with torch.inference_mode():
            obs, _, done, ex = env.step(actor(obs))
        wz_sum += ex["metrics"]["angvel_z"].double()
        ended = (done & active).nonzero().flatten()
        if ended.numel():
            steps = ex["final_episode_length"][ended].double()
            out["rotation"].append(ex["final_metrics"]["rotation"][ended].double())
            out["angvel_z_sum"].append(wz_sum[ended].clone())
            out["episode_steps"].append(steps)
            out["duration"].append(steps * env.control_dt)
            out["end_reason"].append(ex["end_reason"][ended].long())
            count[ended] += 1
        wz_sum[done] = 0
        with torch.inference_mode():
            actor.reset(done)
    return {k: torch.cat(v).numpy() for k, v in out.items()}


def summarise(ep: dict[str, np.ndarray]) -> dict:
    """Per-episode arrays → the protocol's figures: per-episode means (rotation, steps), and
    the two rates weighted by time (every control step counts once, so that short dropped
    episodes do not dominate): ``angvel_z`` = Σ ω_z / Σ steps and ``rate`` = Σ rotation /
    Σ duration."""
    r = ep["end_reason"]
    e = max(1, len(r))
    return {
        "episodes": int(len(r)),
        "rotation": float(np.mean(ep["rotation"])),
        "rotation_std": float(np.std(ep["rotation"])),
        "angvel_z": float(ep["angvel_z_sum"].sum() / max(1.0, ep["episode_steps"].sum())),
        "rate": float(ep["rotation"].sum() / max(1e-9, ep["duration"].sum())),
        "episode_steps": float(np.mean(ep["episode_steps"])),
        "drops": int((r == 1).sum()),
        "drops_per_100": 100.0 * int((r == 1).sum()) / e,
        "time_limits": int((r == 4).sum()),
    }


def evaluate(make_env: Callable[[int], object], make_actor: Callable[[object, int], object], *,
             seeds=SEEDS, episodes: int = EPISODES, progress: bool = True) -> dict:  # fmt: skip
    """For each seed, ``episodes`` episodes in ``make_env(seed)`` with ``make_actor(env, seed)``
    → ``{"seeds": [row…], "all": row}`` (``all`` pools the episodes of every seed)."""
    rows, merged = protocol.over_seeds(
        make_env, make_actor, run_episodes, summarise, seeds=seeds, episodes=episodes,
        describe=(lambda r: f"{r['episodes']} episodes, rotation {r['rotation']:.2f} rad, "
                  f"ω_z {r['angvel_z']:.3f} rad/s, steps {r['episode_steps']:.1f}, "
                  f"drops {r['drops']}") if progress else None,
    )  # fmt: skip
    return {"seeds": rows, "all": {"seed": "all", **summarise(merged)}}


def markdown_table(result: dict, title: str = "") -> str:
    lines = [f"### {title}", ""] if title else []
    lines += ["| seed | episodes | rotation / episode (rad, ± std) | mean ω_z (rad/s) | "
              "rotation / s (rad/s) | steps / episode | drops / 100 |",
              "|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in [*result["seeds"], result["all"]]:
        lines.append(
            f"| {r['seed']} | {r['episodes']} | {r['rotation']:.2f} ± {r['rotation_std']:.2f} | "
            f"{r['angvel_z']:.3f} | {r['rate']:.3f} | {r['episode_steps']:.1f} | "
            f"{r['drops_per_100']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def write_result(out_dir: Path, name: str, result: dict, title: str = "") -> dict[str, Path]:
    """CSV, Markdown and JSON of one evaluation under ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(COLUMNS))
    w.writeheader()
    for r in [*result["seeds"], result["all"]]:
        w.writerow({k: r[k] for k in COLUMNS})
    paths = {k: out_dir / f"{name}.{k}" for k in ("csv", "md", "json")}
    atomic_write_text(paths["csv"], buf.getvalue())
    atomic_write_text(paths["md"], markdown_table(result, title))
    atomic_write_text(paths["json"], json.dumps(result, indent=2))
    return paths


# ---------------------------------------------------------------------------------- verbs


def evaluate_run(target: str, policy: str = "trained", seeds=SEEDS, episodes: int = EPISODES,
                 num_envs: int = 20, threads: int | None = None,
                 checkpoint: str | None = None) -> dict:  # fmt: skip
    """The protocol on a run or shipped policy (or a baseline on its hand and config); results
    written to its ``eval/POLICY.*``."""
    from dexrl.learners import rsl_ppo

    threads = threads or os.cpu_count() or 1
    torch.set_num_threads(threads)
    run, out_dir = open_target(target)
    task_cfg = eval_task_config(run.cfg.task)
    n = max(1, min(num_envs, episodes))
    print(f"dexrl: evaluating {policy} policy of {target} ({episodes} episodes × seeds "
          f"{list(seeds)})")  # fmt: skip
    result = evaluate(
        lambda s: rsl_ppo.make_env(run, n, s, threads=threads, task_cfg=task_cfg),
        lambda env, s: play.make_actor(run, policy, env, s, checkpoint),
        seeds=seeds,
        episodes=episodes,
    )
    mode = getattr(task_cfg, "action_mode", "?")
    hz = task_cfg.scene.control_hz
    title = f"rotate-z, {run.hand}, {policy} policy ({mode} actions, {hz:g} Hz)"
    result.update(policy=policy, hand=run.hand, target=str(target))
    paths = write_result(out_dir / "eval", policy, result, title)
    print(markdown_table(result, title))
    print(f"dexrl: results in {paths['md']}, {paths['csv']} and {paths['json']}")
    return result


def eval_main(target: str, argv: list[str]) -> int:
    args = protocol.eval_parser(__doc__.splitlines()[0], EPISODES).parse_args(argv)
    seeds = protocol.checked_seeds(args)
    if seeds is None:
        return 2
    try:
        evaluate_run(target, args.policy, seeds, args.episodes, args.num_envs, args.threads,
                     args.checkpoint)  # fmt: skip
    except CheckpointError as e:
        print(f"dexrl eval: {e}", file=sys.stderr)
        return 2
    return 0


def plot_main(run_dirs: list[str], argv: list[str]) -> int:
    protocol.plot_curves(run_dirs, argv, CURVES, "training curves")
    return 0


def play_main(target: str, argv: list[str]) -> int:
    """``dexrl play``: a video of one world, ending with the rotation of its last episode."""
    from dexrl.eval import play

    return play.play_main(target, argv, metric="rotation", label="rotation of the last "
                          "episode (rad)", default_steps=200)  # fmt: skip
