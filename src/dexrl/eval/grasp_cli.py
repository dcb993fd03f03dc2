"""``dexrl eval | plot | play`` for grasping runs and shipped policies (docs/tasks/grasp.md
"Evaluation").

``dexrl eval RUN`` runs the protocol (:mod:`dexrl.eval.grasp`): Table 1 (success rate per
scenario, ``--trials`` attempts each, unseen scene seeds) for the run's policy and random
grasps on object pixels with the same gripper, plus ``--rows RUN2 ...`` (a two-finger run, say),
the seed's rows beside them; and Table 2 (Huber loss and success per epoch) from the run's
metrics. Tables go to ``RUN/eval/``. ``dexrl plot RUN...`` draws the training curves and a
height map with its Q-map and the chosen grasp (``RUN/plots/``). ``dexrl play RUN`` clears one
scene, printing each attempt (``--video`` also writes the side view after each attempt).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from dexrl.eval import grasp as ev
from dexrl.pretrained import open_target
from dexrl.runtime import CheckpointError


def _env(run, scenario: str):
    from dexrl.learners import fcn_q

    return fcn_q.make_env(run, scenario)


def _actor(run):
    from dexrl.learners import fcn_q

    return fcn_q.load_actor(run)


def _open(verb: str, targets: list[str]):
    """[(run, output folder)] of run folders or shipped policies; None (after printing why)
    when one cannot be opened."""
    try:
        return [open_target(t) for t in targets]
    except CheckpointError as e:
        print(f"dexrl {verb}: {e}", file=sys.stderr)
        return None


def row_name(run) -> str:
    return f"ours: FCN Q-learning, {run.hand} ({run.name})"


def eval_main(target: str, argv: list[str]) -> int:
    from dexrl.runs.common import atomic_write_text, read_metrics

    p = argparse.ArgumentParser(prog="dexrl eval RUN", description=__doc__.splitlines()[0])
    p.add_argument("--rows", nargs="*", default=[], metavar="RUN", help="more runs as rows")
    p.add_argument("--trials", type=int, default=30, help="grasp attempts per scenario")
    p.add_argument("--scenarios", nargs="+", default=list(ev.TABLE1_SCENARIOS))
    p.add_argument("--seed", type=int, default=10_000, help="first scene seed")
    p.add_argument("--no-random", action="store_true", help="leave out the random-grasp rows")
    p.add_argument("--out", default=None, help="folder for the tables (default RUN/eval)")
    a = p.parse_args(argv)
    from dexrl.models.grasp_scene import SCENARIOS

    bad = [s for s in a.scenarios if s not in SCENARIOS]
    if a.trials < 1 or bad:
        print(f"dexrl eval: --trials must be >= 1 and scenarios one of {', '.join(SCENARIOS)}"
              + (f" (got {', '.join(bad)})" if bad else ""), file=sys.stderr)  # fmt: skip
        return 2
    opened = _open("eval", [target, *a.rows])
    if opened is None:
        return 2
    cfg = ev.EvalConfig(trials=a.trials, seed=a.seed)
    table: dict[str, dict[str, float]] = {}
    by_gripper: dict[str, list] = {}
    for run, _ in opened:
        by_gripper.setdefault(run.hand, []).append(run)
    for gripper, runs in by_gripper.items():
        policies = {}
        for run in runs:
            actor = _actor(run)
            policies[row_name(run)] = lambda env, actor=actor: actor.act
        if not a.no_random:
            policies[f"random grasps on object pixels, {gripper}"] = (
                lambda env: ev.random_policy(seed=a.seed))  # fmt: skip
        table.update(ev.evaluate(lambda s, run=runs[0]: _env(run, s), policies, a.scenarios, cfg,
                                 log=lambda m: print(f"dexrl eval: {m}", flush=True)))  # fmt: skip
    md = ev.to_markdown(table, a.scenarios)
    run0, out0 = opened[0]
    lines = ["", f"Table 2 ({run0.name}: epochs of {run0.cfg.learner.epoch_attempts} attempts, "
             "all attempts of the epoch, exploratory ones included):", "",
             "| epoch | mean Huber loss | success rate (%) | attempts |", "|---|---|---|---|"]  # fmt: skip
    for e, loss, succ, n in ev.epoch_table(read_metrics(run0.dir),
                                           epoch_attempts=run0.cfg.learner.epoch_attempts):  # fmt: skip
        lines.append(f"| {e} | {loss:.4f} | {succ:.1f} | {n} |")
    text = md + "\n".join(lines) + "\n"
    out = Path(a.out) if a.out else out0 / "eval"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "table1.md", text)
    atomic_write_text(out / "table1.csv", ev.to_csv(table))
    print(text + f"\ntables in {out}")
    return 0


def plot_main(targets: list[str], argv: list[str]) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexrl.runs.common import read_metrics

    p = argparse.ArgumentParser(
        prog="dexrl plot RUN [RUN ...]", description=__doc__.splitlines()[0]
    )
    p.add_argument("--out", default=None, help="folder (default RUN/plots of the first run)")
    p.add_argument("--scenario", default="mixed", help="scene of the Q-map picture")
    p.add_argument("--seed", type=int, default=10_000)
    a = p.parse_args(argv)
    opened = _open("plot", targets)
    if opened is None:
        return 2
    out = Path(a.out) if a.out else opened[0][1] / "plots"
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for run, _ in opened:
        rows = read_metrics(run.dir)
        x = [r["attempts"] for r in rows]
        axes[0].plot(x, [r["success_rate"] for r in rows], label=f"{run.name} (all)")
        g = [(r["attempts"], r["greedy_success_rate"]) for r in rows if "greedy_success_rate" in r]
        if g:
            axes[0].plot(*zip(*g, strict=True), ".", alpha=0.5, label=f"{run.name} (greedy)")
        axes[1].plot(x, [r["loss"] for r in rows], label=run.name)
    axes[0].set(xlabel="grasp attempts", ylabel="success rate (per 10 attempts)")
    axes[1].set(xlabel="grasp attempts", ylabel="Huber loss", yscale="log")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "training_curves.png", dpi=120)
    plt.close(fig)
    for run, _ in opened:
        path = out / f"qmap_{run.name}_{a.scenario}.png"
        qmap_picture(run, a.scenario, a.seed, path)
        print(f"dexrl plot: {path}")
    print(f"dexrl plot: {out / 'training_curves.png'}")
    return 0


def qmap_picture(run, scenario: str, seed: int, path: Path) -> None:
    """The height map (colour, height), the best Q over rotations per cell, and the greedy
    grasp (a bar along the closing axis)."""
    import matplotlib.pyplot as plt

    from dexrl.envs.grasp import yaw_of
    from dexrl.learners.fcn_q import greedy

    env = _env(run, scenario)
    try:
        obs, _ = env.reset(seed=seed)
        q = _actor(run).q_maps(obs)
        rot, row, col = greedy(q)
        fig, axes = plt.subplots(1, 3, figsize=(12, 4))
        axes[0].imshow(obs["color"])
        axes[1].imshow(obs["depth"], cmap="viridis")
        im = axes[2].imshow(q.max(0).values.numpy(), cmap="magma")
        fig.colorbar(im, ax=axes[2], fraction=0.046)
        yaw = yaw_of(rot)
        dx, dy = 20 * np.cos(yaw), -20 * np.sin(yaw)  # image rows point to −y
        for ax in axes:
            ax.plot([col - dx, col + dx], [row - dy, row + dy], "c-", lw=2)
            ax.plot(col, row, "co")
            ax.set_xticks([]), ax.set_yticks([])
        axes[0].set_title(f"{scenario}: colour")
        axes[1].set_title("height (m)")
        axes[2].set_title(f"max Q over rotations; grasp at {rot * 22.5:.1f}°")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
    finally:
        env.close()


def play_main(target: str, argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl play RUN", description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default="mixed")
    p.add_argument("--seed", type=int, default=10_000)
    p.add_argument("--policy", choices=["trained", "random"], default="trained")
    p.add_argument("--video", nargs="?", const="", default=None, metavar="PATH",
                   help="write the side view after each attempt (MP4, else GIF)")  # fmt: skip
    a = p.parse_args(argv)
    opened = _open("play", [target])
    if opened is None:
        return 2
    run, out = opened[0]
    env = _env(run, a.scenario)
    policy = _actor(run).act if a.policy == "trained" else ev.random_policy(seed=a.seed)
    frames = []
    try:
        obs, info = env.reset(seed=a.seed)
        frames.append(env.render())
        done, wins, n = False, 0, 0
        while not done:
            action = policy(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            n, wins, done = n + 1, wins + int(reward > 0), terminated or truncated
            print(f"attempt {n}: rotation {action[0]}, cell ({action[1]}, {action[2]}) → "
                  f"{info['reason']} {info['object']} ({info['objects_left']} left)")  # fmt: skip
            frames.append(env.render())
        print(f"{a.scenario}: {wins}/{n} grasps succeeded")
    finally:
        env.close()
    if a.video is not None:
        import imageio.v2 as imageio

        path = Path(a.video) if a.video else out / "videos" / f"play_{a.scenario}_{a.seed}"
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            path = path.with_suffix(".mp4") if not path.suffix else path
            imageio.mimsave(path, [f for f in frames for _ in range(10)], fps=10)
        except (ValueError, RuntimeError, ImportError):
            path = path.with_suffix(".gif")
            imageio.mimsave(path, frames, duration=1.0)
        print(f"video: {path}")
    return 0
