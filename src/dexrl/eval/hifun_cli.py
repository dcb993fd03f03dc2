"""``dexrl eval | plot | play`` for HiFun runs and shipped policies (docs/tasks/hifun.md
"Evaluation").

``dexrl eval RUN`` runs the protocol on the run's task: ``--trials`` held-out episodes
(unseen seeds) and ``--perturb-trials`` episodes under each of the seed's perturbations
(randomised object poses, an approach-phase displacement, and for ``unscrew`` a re-tightened
chuck), for the trained coordination policy and for the reference rows measured the same way:
the scripted demonstrator (the stand-in for the human, privileged), the DMP open-loop replay
of one demonstration (the warm start's generator), and the hand alone (the demonstrator's arm
with the hand never activated). Metrics: success rate, cycle time, the grip error at skill
activation (95th percentile; the seed: 2.00 cm), the share of episodes that activated the
skill. Tables go to ``RUN/eval/``. ``dexrl plot RUN...`` draws success, evaluation success,
the intervention rate and the activation error over training (``RUN/plots/``). ``dexrl play
RUN`` runs one episode and can write a video.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from dexrl.pretrained import open_target
from dexrl.runtime import CheckpointError

EVAL_SEED = 10_000
"""First seed of the held-out episodes (training uses others)."""


def _open(verb: str, targets: list[str]):
    try:
        return [open_target(t) for t in targets]
    except CheckpointError as e:
        print(f"dexrl {verb}: {e}", file=sys.stderr)
        return None


def _env(run, perturb: tuple[str, ...] = ()):
    """The run's env under ``perturb``, with the frozen skill the run was trained with."""
    from dexrl.learners import rlpd

    return rlpd.make_env(run, perturb=perturb)


def _plain_env(run, perturb: tuple[str, ...] = ()):
    from dexrl.envs.hifun import HiFunEnv

    return HiFunEnv(run.cfg.learner.task, replace(run.cfg.task, perturb=perturb))


def perturbations(task: str) -> list[tuple[str, ...]]:
    """The seed's perturbation conditions that apply to ``task``."""
    out = [("pose",), ("displace",)]
    if task == "unscrew":
        out.append(("tighten",))
    return out


def row_name(run) -> str:
    cfg = run.cfg.learner
    if cfg.bc_demos:
        space = "arm + hand" if cfg.flat else "[Δx, α]"
        return f"BC on {cfg.bc_demos} scripted demonstrations, {space} ({run.name})"
    if cfg.flat:
        return f"flat RLPD, arm + hand (HIL-SERL-like) ({run.name})"
    parts = ["multi-head" if cfg.multi_head else "single-head",
             "residual skill" if cfg.skill_run else "kinesthetic-replay skill"]  # fmt: skip
    if cfg.warm_start != "dmp":
        parts.append(f"warm start from {cfg.warm_start}")
    if not cfg.interventions:
        parts.append("no interventions")
    elif cfg.agent.intervention_weighting != "iaw":
        parts.append(f"{cfg.agent.intervention_weighting} intervention weights")
    return f"HiFun (ours): RLPD coordination, {', '.join(parts)} ({run.name})"


def rows_of(runs) -> list[tuple[str, object, object]]:
    """(row name, env factory(perturb), policy(obs, env)) for the trained runs and the
    reference rows (on the first run's task)."""
    from dexrl.learners import rlpd
    from dexrl.tasks import hifun as hf

    rows = []
    for run in runs:
        actor = rlpd.load_actor(run)
        rows.append((row_name(run), lambda pt, run=run: _env(run, pt),
                     lambda obs, env, actor=actor: actor.act(obs)))  # fmt: skip

    def no_hand(obs, env):
        a = hf.demonstrator(env)
        a[6] = 0.0
        return a

    first = runs[0]
    rows.append(("scripted demonstrator (privileged)", lambda pt: _plain_env(first, pt),
                 lambda obs, env: hf.demonstrator(env)))  # fmt: skip
    rows.append(("arm only (hand never activated)", lambda pt: _plain_env(first, pt), no_hand))
    return rows


def to_markdown(table: dict[str, dict[str, dict[str, float]]]) -> str:
    conds = list(next(iter(table.values())))
    head = "| row | " + " | ".join(f"{c}: success · cycle s · activation p95 cm" for c in conds)
    lines = [head + " |", "|---|" + "---|" * len(conds)]
    for name, per in table.items():
        cells = []
        for c in conds:
            m = per[c]
            t = "–" if math.isnan(m["cycle_time_s"]) else f"{m['cycle_time_s']:.1f}"
            d = (
                "–"
                if math.isnan(m["activation_error_p95"])
                else f"{100 * m['activation_error_p95']:.2f}"
            )
            cells.append(f"{100 * m['success_rate']:.0f} % · {t} · {d}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def eval_main(target: str, argv: list[str]) -> int:
    from dexrl.runs.common import atomic_write_text
    from dexrl.tasks import hifun as hf

    p = argparse.ArgumentParser(prog="dexrl eval RUN", description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=50, help="held-out episodes (the seed: 50)")
    p.add_argument("--perturb-trials", type=int, default=20,
                   help="episodes per perturbation (the seed: 20; 0 leaves them out)")  # fmt: skip
    p.add_argument("--seed", type=int, default=EVAL_SEED)
    p.add_argument("--rows", nargs="*", default=[], metavar="RUN",
                   help="more runs of the same task as rows (a flat or single-head run, …)")  # fmt: skip
    p.add_argument("--out", default=None, help="folder for the tables (default RUN/eval)")
    a = p.parse_args(argv)
    if a.trials < 1 or a.perturb_trials < 0:
        print("dexrl eval: --trials must be >= 1 and --perturb-trials >= 0", file=sys.stderr)
        return 2
    opened = _open("eval", [target, *a.rows])
    if opened is None:
        return 2
    run, out_dir = opened[0]
    tasks = {r.cfg.learner.task for r, _ in opened}
    if len(tasks) > 1 or any(r.cfg.learner.stage != "coordination" for r, _ in opened):
        print(f"dexrl eval: every row must be a coordination (or flat) run of one task; got "
              f"tasks {sorted(tasks)}", file=sys.stderr)  # fmt: skip
        return 2
    conds = [((), a.trials)]
    if a.perturb_trials:
        conds += [(c, a.perturb_trials) for c in perturbations(run.cfg.learner.task)]
    table: dict[str, dict[str, dict[str, float]]] = {}
    for name, make, policy in rows_of([r for r, _ in opened]):
        for perturb, n in conds:
            env = make(perturb)
            try:
                m = hf.run_episodes(env, policy, n, a.seed)
            finally:
                env.close()
            table.setdefault(name, {})["+".join(perturb) or "nominal"] = m
    md = (f"HiFun {run.cfg.learner.task}: {a.trials} held-out episodes, {a.perturb_trials} per "
          f"perturbation (seeds from {a.seed})\n\n" + to_markdown(table))  # fmt: skip
    out = Path(a.out) if a.out else out_dir / "eval"
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "hifun_table.md", md + "\n")
    atomic_write_text(out / "hifun_table.json", json.dumps(table, indent=1) + "\n")
    print(md)
    print(f"dexrl eval: tables in {out}")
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
    p.add_argument("--window", type=int, default=10, help="episodes per moving average")
    a = p.parse_args(argv)
    opened = _open("plot", targets)
    if opened is None:
        return 2
    out = Path(a.out) if a.out else opened[0][1] / "plots"
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))

    def smooth(v):
        v = np.asarray(v, dtype=float)
        k = min(a.window, len(v))
        return np.convolve(v, np.ones(k) / k, mode="valid") if k else v

    for run, _ in opened:
        rows = read_metrics(run.dir)
        ep = [r for r in rows if "success" in r and r.get("success") not in (None, "")]
        ev = [r for r in rows if r.get("eval/success_rate") not in (None, "")]
        if ep:
            x = [r["steps"] for r in ep][len(ep) - len(smooth([r["success"] for r in ep])) :]
            axes[0].plot(x, smooth([r["success"] for r in ep]), label=f"{run.name} (training)")
            axes[1].plot(x, smooth([r["intervention_rate"] for r in ep]), label=run.name)
            act = [(r["steps"], r["activation_error"]) for r in ep
                   if r.get("activation_error") not in (None, "") and math.isfinite(float(r["activation_error"]))]  # fmt: skip
            if act:
                axes[2].plot(*zip(*act, strict=True), ".", alpha=0.5, label=run.name)
        if ev:
            axes[0].plot([r["steps"] for r in ev], [r["eval/success_rate"] for r in ev], "o-",
                         label=f"{run.name} (evaluation)")  # fmt: skip
    axes[0].set(xlabel="online env steps", ylabel="success rate")
    axes[1].set(xlabel="online env steps", ylabel="intervention rate (steps ÷ episode steps)")
    axes[2].set(xlabel="online env steps", ylabel="grip error at activation (m)")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "training_curves.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"dexrl plot: {path}")
    return 0


def play_main(target: str, argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl play RUN", description=__doc__.splitlines()[0])
    p.add_argument("--seed", type=int, default=EVAL_SEED)
    p.add_argument("--perturb", default="", help="comma-separated: pose, displace, tighten")
    p.add_argument("--policy", choices=["trained", "demonstrator"], default="trained")
    p.add_argument("--video", nargs="?", const="", default=None, metavar="PATH",
                   help="write the side view (MP4, else GIF)")  # fmt: skip
    a = p.parse_args(argv)
    opened = _open("play", [target])
    if opened is None:
        return 2
    run, out = opened[0]
    from dexrl.tasks import hifun as hf

    try:
        env = _env(run, tuple(x for x in a.perturb.split(",") if x))
    except ValueError as e:
        print(f"dexrl play: {e}", file=sys.stderr)
        return 2
    from dexrl.learners import rlpd

    actor = rlpd.load_actor(run)
    act = ((lambda obs, env: actor.act(obs)) if a.policy == "trained"
           else (lambda obs, env: hf.demonstrator(env)))  # fmt: skip
    frames = []
    try:
        obs, info = env.reset(seed=a.seed)
        frames.append(env.render())
        for _ in range(env.cfg.max_steps):
            obs, _, term, trunc, info = env.step(act(obs, env))
            frames.append(env.render())
            if term or trunc:
                break
        print(f"{run.cfg.learner.task}: {'success' if info['success'] else 'failure'} after "
              f"{env.steps} steps; part {info['part']:.3f}; grip error at activation "
              f"{info['activation_error']:.4f} m")  # fmt: skip
    finally:
        env.close()
    if a.video is not None:
        import imageio.v2 as imageio

        path = Path(a.video) if a.video else out / "videos" / f"play_{a.seed}"
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            path = path.with_suffix(".mp4") if not path.suffix else path
            imageio.mimsave(path, frames, fps=10)
        except (ValueError, RuntimeError, ImportError):
            path = path.with_suffix(".gif")
            imageio.mimsave(path, frames, duration=0.1)
        print(f"video: {path}")
    return 0
