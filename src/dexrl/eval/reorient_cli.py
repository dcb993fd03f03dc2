"""``dexrl eval`` and ``dexrl plot`` for reorientation runs (and shipped policies).

``dexrl eval RUN`` runs the protocol (docs/tasks/reorient.md "Evaluation"): seeds 42, 663,
9049 × 100 episodes, uniform SO(3) targets whatever the training used; ``--policy
random|zero`` gives the baselines on the same hand and config; ``--compare RUN2`` prints the
paper's Table 2 side by side; ``--target-max-angle`` evaluates the reduced near-target task,
labelled as not the protocol. Results go to ``RUN/eval/`` (CSV, Markdown, JSON, positions).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from dexrl.pretrained import eval_task_config, open_target
from dexrl.runtime import CheckpointError


def eval_parser(prog: str = "dexrl eval RUN") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=100, help="episodes per seed")
    p.add_argument("--seeds", default="42,663,9049", help="comma-separated seeds")
    p.add_argument("--num-envs", type=int, default=50, help="episodes run in parallel")
    p.add_argument("--policy", default="trained", choices=["trained", "random", "zero"])
    p.add_argument("--checkpoint", default=None, help="checkpoint file (default: latest)")
    p.add_argument("--compare", default=None, metavar="RUN2", help="second run, side by side")
    p.add_argument("--threads", type=int, default=None)
    p.add_argument("--target-max-angle", type=float, default=math.pi,
                   help="targets at most this far (rad) from the cube; π is the protocol")  # fmt: skip
    return p


def eval_main(target: str, argv: list[str]) -> int:
    args = eval_parser().parse_args(argv)
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        print(f"dexrl eval: --seeds must be integers, got {args.seeds!r}", file=sys.stderr)
        return 2
    if not 0 < args.target_max_angle <= math.pi:
        print(f"dexrl eval: --target-max-angle must be in (0, π], got {args.target_max_angle}",
              file=sys.stderr)  # fmt: skip
        return 2
    if args.episodes < 1 or args.num_envs < 1:
        print("dexrl eval: --episodes and --num-envs must be >= 1", file=sys.stderr)
        return 2
    try:
        res = {}
        for t in [target] + ([args.compare] if args.compare else []):
            res[t] = evaluate_run(t, args.policy, seeds, args.episodes, args.num_envs,
                                  args.threads, args.checkpoint if t == target else None,
                                  args.target_max_angle)  # fmt: skip
    except CheckpointError as e:
        print(f"dexrl eval: {e}", file=sys.stderr)
        return 2
    if args.compare:
        from dexrl.eval.reorient import compare_table
        from dexrl.runs.common import atomic_write_text

        labels = {}
        for t in res:
            run, _ = open_target(t)
            has = run.cfg.task.weights["dist"] > 0
            lab = "with target position" if has else "without target position"
            labels[f"{lab} ({Path(t).name})"] = res[t]
        table = compare_table(labels)
        root = open_target(target)[1]
        out = root / "eval" / f"compare_{Path(args.compare).name}.md"
        atomic_write_text(out, table)
        print(table)
        print(f"dexrl: comparison written to {out}")
        from dexrl.eval import plots

        # the paper's KDE figure: both runs' cube positions on one set of axes
        targets = {tuple(np.round(np.asarray(r["target_position"]), 6)) for r in res.values()}
        if len(targets) == 1:
            kde = plots.position_kde_compare(
                {lab: r["positions"] for lab, r in labels.items()},
                next(iter(res.values()))["target_position"],
                root / "plots" / f"kde_compare_{Path(args.compare).name}.png",
                title="cube position in the palm frame, the protocol's episodes",
            )
            print(f"dexrl: KDE of both runs written to {kde}")
        else:
            print("dexrl eval: the two runs' target positions differ; no shared KDE figure")
    return 0


def evaluate_run(target, policy="trained", seeds=(42, 663, 9049), episodes=100, num_envs=50,
                 threads=None, checkpoint=None, target_max_angle=math.pi) -> dict:  # fmt: skip
    """Evaluate a run or shipped policy (or a baseline on its hand/config); results written
    under its ``eval/``. ``target_max_angle`` < π: the reduced near-target task, results named
    ``<policy>_near<angle>``. A ``checkpoint`` other than the latest names them
    ``trained@<its file name>`` (``trained@model_300``), so the latest's stay."""
    if not 0 < target_max_angle <= math.pi:
        raise ValueError(f"target_max_angle must be in (0, π], got {target_max_angle}")
    from dexrl.eval import reorient as ev
    from dexrl.learners import rsl_ppo

    threads = threads or os.cpu_count() or 1
    torch.set_num_threads(threads)
    run, out_dir = open_target(target)
    # the protocol (π): targets uniform on SO(3), whatever curriculum and resets training used
    task_cfg = replace(eval_task_config(run.cfg.task), target_max_angle=target_max_angle)
    n = max(1, min(num_envs, episodes))
    ck_path = checkpoint

    def make_env(seed):
        return rsl_ppo.make_env(run, n, seed, threads=threads, task_cfg=task_cfg)

    info = {}

    def make_actor(env, seed):
        if policy == "random":
            return ev.RandomActor(env.num_actions, seed)
        if policy == "zero":
            return ev.ZeroActor(env.num_actions)
        model = run.learner_module().load_actor(run, env, ck_path)
        info.update(model.checkpoint_info)
        return ev.PolicyActor(model)

    print(f"dexrl: evaluating {policy} policy of {target} ({episodes} episodes × seeds {seeds})")
    result = ev.evaluate(make_env, make_actor, seeds=seeds, episodes=episodes)
    result.update(info)
    near = target_max_angle < math.pi
    label = f"{policy}@{Path(checkpoint).stem}" if checkpoint and policy == "trained" else policy
    name = f"{label}_near{target_max_angle:.2f}" if near else label
    title = f"{run.hand}, {policy} policy, weights.dist={task_cfg.weights['dist']}" + (
        f", near targets (≤ {target_max_angle:.2f} rad; not the paper's protocol)" if near else ""
    )
    paths = ev.write_result(out_dir / "eval", name, result, title)
    print(ev.markdown_table(result, title))
    print(f"dexrl: results in {paths['md']} and {paths['csv']}")
    return result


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


def play_main(target: str, argv: list[str]) -> int:
    """``dexrl play``: a video (or the viewer) of one world, ending with the consecutive
    successes of its last episode."""
    from dexrl.eval import play

    return play.play_main(target, argv, metric="consecutive_successes", label="consecutive "
                          "successes of the last episode", default_steps=300)  # fmt: skip
