"""``dexrl eval | plot | play`` for visual-reorient runs and shipped policies
(docs/tasks/visual-dexterity.md "Evaluation").

``dexrl eval RUN`` runs the protocol: seeds 42, 663, 9049 × ``--episodes`` (default 20)
episodes each, on the run's hand, setting and task config, with the objects of
``--objects`` (default: the run's split; ``held-out`` for the generalisation figure). Per
episode it records whether the first target was reached (the paper's success: an orientation
error below 0.4 rad; with a ``done`` action, the error when the policy says done), the time
to that success, the targets reached in all, the end (drop, timeout, declared done, time
limit), the final error and the object. It reports the success rate, the median time to
success (s), targets per episode, drops per 100 episodes, and the same per object, for the
trained policy or (``--policy random|zero``) a baseline. Results go to
``RUN/eval/POLICY[-OBJECTS].{md,json}``.
"""

from __future__ import annotations

import json
import math
import os
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from dexrl.eval import play, protocol
from dexrl.eval import reorient as reorient_eval
from dexrl.pretrained import eval_task_config, open_target
from dexrl.runtime import CheckpointError, atomic_write_text
from dexrl.tasks.rotations import quat_angle

SEEDS = protocol.SEEDS
EPISODES = 20
CURVES = (
    ("reward", "mean reward per step"),
    ("metrics/angle_to_target", "angle to target (rad)"),
    ("final/consecutive_successes", "targets reached per episode"),
    ("metrics/tips_touching", "fingertips touching the object"),
    ("ended_by_drop", "share of ended episodes that dropped"),
)
"""Training curves (``metrics.csv`` keys → axis label)."""


def run_episodes(env, actor, episodes: int) -> dict[str, np.ndarray]:
    """Roll ``actor`` in ``env`` (an rsl_rl VecEnv of the task) until each env ended its quota
    of episodes → per-episode arrays: ``success`` (the first target reached, or declared done
    within tolerance), ``time_to_success`` (s, NaN without one), ``targets`` (reached in all),
    ``final_angle`` (rad), ``end_reason``, ``episode_steps``, ``object_id``, and
    ``closest_angle`` (rad: the smallest angle to the first target before it was reached) and
    ``reached_any`` (1 where that came within the success tolerance), so that a student which
    gets there but does not say done shows apart from one that never gets there, and
    ``dwell`` (control steps within the tolerance of the first target: a policy that passes
    through it leaves a student's done head a step or two), and ``first_target_angle`` (rad:
    from the object's orientation at the reset to the first target), for the report by band
    (:func:`dexrl.eval.reorient.by_first_angle`)."""
    n = env.num_envs
    task = env.task
    quota = protocol.episode_quota(n, episodes)
    count = torch.zeros(n, dtype=torch.long)
    first = torch.full((n,), -1, dtype=torch.long)
    keys = ("success", "time_to_success", "targets", "final_angle", "end_reason",
            "episode_steps", "object_id", "closest_angle", "reached_any", "dwell",
            "first_target_angle")  # fmt: skip
    tol = float(task.cfg.success_tolerance)
    o = task.obj_qadr

    def first_angle():  # from each world's object to its target, read just after a reset
        return quat_angle(env.sim.qpos[:, o + 3 : o + 7].float(), task.target_quat.float())

    start = first_angle()
    closest = torch.full((n,), math.inf)
    dwell = torch.zeros(n)
    out: dict[str, list] = {k: [] for k in keys}
    actor.reset(None)
    obs = env.get_observations()
    steps = torch.zeros(n, dtype=torch.long)
    while (count < quota).any():
        active = count < quota
        obj = task.shape.clone()
        with torch.inference_mode():
            obs, _, done, ex = env.step(actor(obs))
        steps += 1
        m = ex["metrics"]  # this step's, before any reset (final_metrics copies them)
        on_first = first < 0
        hit = (m["targets_reached"] > 0) & on_first
        closest = torch.where(on_first, torch.minimum(closest, m["angle_to_target"]), closest)
        dwell += (on_first & (m["angle_to_target"] < tol)).float()
        first[hit] = steps[hit]
        ended = (done & active).nonzero().flatten()
        if ended.numel():
            t = first[ended].double()
            out["success"].append((t >= 0).double())
            out["time_to_success"].append(torch.where(t >= 0, t * env.control_dt, np.nan))
            out["targets"].append(m["consecutive_successes"][ended].double())
            out["final_angle"].append(m["angle_to_target"][ended].double())
            out["end_reason"].append(ex["end_reason"][ended].long())
            out["episode_steps"].append(ex["final_episode_length"][ended].double())
            out["object_id"].append(obj[ended].long())
            out["closest_angle"].append(closest[ended].double())
            out["reached_any"].append(((closest[ended] < tol) | (t >= 0)).double())
            out["dwell"].append(dwell[ended].double())
            out["first_target_angle"].append(start[ended].double())
            start[ended] = first_angle()[ended]  # the next episodes', drawn at their resets
            count[ended] += 1
        first[done] = -1
        closest[done] = math.inf
        dwell[done] = 0
        steps[done] = 0
        with torch.inference_mode():
            actor.reset(done)
    return {k: torch.cat(v).numpy() for k, v in out.items()}


def summarise(ep: dict[str, np.ndarray]) -> dict:
    r = ep["end_reason"]
    e = max(1, len(r))
    t = ep["time_to_success"]
    t = t[np.isfinite(t)]
    return {
        "episodes": int(len(r)),
        "success": float(np.mean(ep["success"])) if len(r) else 0.0,
        "median_time_to_success": float(np.median(t)) if len(t) else float("nan"),
        "targets": float(np.mean(ep["targets"])) if len(r) else 0.0,
        "final_angle": float(np.mean(ep["final_angle"])) if len(r) else float("nan"),
        "drops_per_100": 100.0 * int((r == 1).sum()) / e,
        "timeouts_per_100": 100.0 * int((r == 2).sum()) / e,
        "episode_steps": float(np.mean(ep["episode_steps"])) if len(r) else 0.0,
        # within the success tolerance at some moment of the first target
        "reached_any": float(np.mean(ep["reached_any"])) if len(r) else 0.0,
        "closest_angle": float(np.mean(ep["closest_angle"])) if len(r) else float("nan"),
        # of those, the mean number of control steps spent within it
        "dwell": float(np.mean(ep["dwell"][ep["reached_any"] > 0]))
        if (ep["reached_any"] > 0).any()
        else float("nan"),
        # the share of first targets reached, per band of their angle from the start
        "first_target_by_angle": reorient_eval.by_first_angle(
            {
                "first_target_angle": ep.get("first_target_angle"),
                "consecutive_successes": ep["success"],
            }
        ),
    }


def evaluate(make_env: Callable[[int], object], make_actor: Callable[[object, int], object], *,
             seeds=SEEDS, episodes: int = EPISODES, names=(), progress: bool = True) -> dict:  # fmt: skip
    """Per seed, ``episodes`` episodes → ``{"seeds": [row…], "all": row, "objects": {name:
    row}}`` (``all`` and ``objects`` pool every seed)."""
    rows, merged = protocol.over_seeds(
        make_env, make_actor, run_episodes, summarise, seeds=seeds, episodes=episodes,
        describe=(lambda r: f"{r['episodes']} episodes, success {r['success']:.2f}, targets "
                  f"{r['targets']:.2f}, drops/100 {r['drops_per_100']:.1f}") if progress else None,
    )  # fmt: skip
    per_object = {}
    for oid in np.unique(merged["object_id"]):
        sel = merged["object_id"] == oid
        name = names[int(oid)] if int(oid) < len(names) else str(int(oid))
        per_object[name] = summarise({k: v[sel] for k, v in merged.items()})
    episodes = {k: [float(x) for x in merged[k]] for k in ("final_angle", "success")}
    episodes["object"] = [names[int(o)] if int(o) < len(names) else str(int(o))
                          for o in merged["object_id"]]  # fmt: skip
    return {"seeds": rows, "all": {"seed": "all", **summarise(merged)}, "objects": per_object,
            "episodes": episodes}  # fmt: skip


def markdown_table(result: dict, title: str = "") -> str:
    lines = [f"### {title}", ""] if title else []
    lines += ["| seed | episodes | success (< 0.4 rad) | median time to success (s) | "
              "targets / episode | final error (rad) | drops / 100 | timeouts / 100 |",
              "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in [*result["seeds"], result["all"]]:
        lines.append(
            f"| {r['seed']} | {r['episodes']} | {r['success']:.2f} | "
            f"{r['median_time_to_success']:.2f} | {r['targets']:.2f} | {r['final_angle']:.2f} | "
            f"{r['drops_per_100']:.1f} | {r['timeouts_per_100']:.1f} |"
        )
    a = result["all"]
    if "reached_any" in a:
        lines += ["", f"Within the success tolerance of the first target at some moment, said "
                  f"done or not (all seeds): {a['reached_any']:.2f} of the episodes; closest "
                  f"approach {a['closest_angle']:.2f} rad on average; those episodes spent "
                  f"{a.get('dwell', math.nan):.1f} control steps within it."]  # fmt: skip
    if a.get("first_target_by_angle"):
        lines += ["", "Success by the first target's angle from the start (all seeds): "
                  + reorient_eval.band_cells(a["first_target_by_angle"]) + "."]  # fmt: skip
    if result.get("objects"):
        lines += ["", "Per object (all seeds):", "",
                  "| object | episodes | success | within the tolerance at some moment | "
                  "closest approach (rad) | drops / 100 |", "|---|---|---|---|---|---|"]  # fmt: skip
        for name, r in sorted(result["objects"].items()):
            lines.append(f"| {name} | {r['episodes']} | {r['success']:.2f} | "
                         f"{r.get('reached_any', math.nan):.2f} | "
                         f"{r.get('closest_angle', math.nan):.2f} | {r['drops_per_100']:.1f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def evaluate_run(target: str, policy: str = "trained", seeds=SEEDS, episodes: int = EPISODES,
                 num_envs: int = 20, threads: int | None = None, checkpoint: str | None = None,
                 objects: str | None = None, max_angle: float | None = None) -> dict:  # fmt: skip
    """The protocol on a run or shipped policy (or a baseline on its hand and config)."""
    from dexrl.learners import rsl_ppo
    from dexrl.models import objects as objects_mod

    threads = threads or os.cpu_count() or 1
    torch.set_num_threads(threads)
    run, out_dir = open_target(target)
    task_cfg = eval_task_config(run.cfg.task)
    if objects is not None:
        task_cfg = replace(task_cfg, objects=objects)  # the config refuses unknown splits
    if max_angle is not None:  # a reduced task (targets near the object), not the protocol
        task_cfg = replace(task_cfg, target_max_angle=max_angle)
    n = max(1, min(num_envs, episodes))
    split = task_cfg.objects
    print(f"dexrl: evaluating {policy} policy of {target} on {split} objects ({episodes} "
          f"episodes × seeds {list(seeds)})")  # fmt: skip
    names = [s.name for s in objects_mod.objects("all", seed=task_cfg.scene.object_seed)]
    result = evaluate(
        lambda s: rsl_ppo.make_env(run, n, s, threads=threads, task_cfg=task_cfg),
        lambda env, s: play.make_actor(run, policy, env, s, checkpoint),
        seeds=seeds,
        episodes=episodes,
        names=names,
    )
    title = (f"visual-reorient, {run.hand}, {task_cfg.scene.setting}, {split} objects, "
             f"{policy} policy")  # fmt: skip
    # "split", not "objects": that key holds the per-object rows (an earlier version wrote
    # the split's name over them)
    result.update(policy=policy, hand=run.hand, split=split, target=str(target),
                  setting=task_cfg.scene.setting)  # fmt: skip
    name = policy if objects is None else f"{policy}-{split}"
    if max_angle is not None:
        name += f"-near{max_angle:g}"
        title += f", targets ≤ {max_angle:g} rad"
    out = out_dir / "eval"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / f"{name}.md", markdown_table(result, title))
    atomic_write_text(out / f"{name}.json", json.dumps(result, indent=2))
    print(markdown_table(result, title))
    print(f"dexrl: results in {out / (name + '.md')} and {out / (name + '.json')}")
    return result


def eval_main(target: str, argv: list[str]) -> int:
    p = protocol.eval_parser(__doc__.splitlines()[0], EPISODES)
    p.add_argument("--objects", default=None, choices=["train", "held-out", "symmetric", "all"],
                   help="object split (default: the run's)")  # fmt: skip
    p.add_argument("--max-angle", type=float, default=None,
                   help="targets at most this far (rad) from the object: a reduced task, not "
                   "the protocol (uniform SO(3) targets)")  # fmt: skip
    args = p.parse_args(argv)
    seeds = protocol.checked_seeds(args)
    if seeds is None:
        return 2
    if args.max_angle is not None and not 0.45 <= args.max_angle <= 3.1416:
        print(f"dexrl eval: --max-angle must be in [0.45, π] rad, got {args.max_angle}",
              file=sys.stderr)  # fmt: skip
        return 2
    try:
        evaluate_run(target, args.policy, seeds, args.episodes, args.num_envs, args.threads,
                     args.checkpoint, args.objects, args.max_angle)  # fmt: skip
    except CheckpointError as e:
        print(f"dexrl eval: {e}", file=sys.stderr)
        return 2
    return 0


def violin(results: dict[str, dict], out: Path, title: str = "") -> Path:
    """The paper's violin plot: the distribution of the orientation error at the episode's end
    (with a done action: when the policy said done), one violin per evaluation, 0.4 rad marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(results)
    data = [np.asarray(results[k]["episodes"]["final_angle"]) for k in labels]
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(labels), 4.0))
    ax.violinplot(data, showmedians=True)
    ax.axhline(0.4, color="k", lw=0.8, ls="--", label="success (0.4 rad)")
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("orientation error at the end (rad)")
    ax.set_title(title or "orientation error per evaluation")
    ax.legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_main(run_dirs: list[str], argv: list[str]) -> int:
    out = protocol.plot_curves(run_dirs, argv, CURVES, "training curves, and a violin plot "
                               "of the evaluations in RUN/eval/")  # fmt: skip
    results = {}
    for rd in run_dirs:
        for f in sorted((Path(rd) / "eval").glob("*.json")):
            r = json.loads(f.read_text())
            if "episodes" in r:
                results[f"{Path(rd).name}/{f.stem}" if len(run_dirs) > 1 else f.stem] = r
    if results:
        print(f"dexrl: wrote {violin(results, out / 'violin_orientation_error.png')}")
    return 0


def play_main(target: str, argv: list[str]) -> int:
    """``dexrl play``: a video of one world, ending with the targets its last episode reached."""
    return play.play_main(target, argv, metric="consecutive_successes",
                          label="targets reached in the last episode", default_steps=240)  # fmt: skip
