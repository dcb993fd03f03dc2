"""``dexrl eval | plot | play`` for pen-spinning runs and shipped policies.

See docs/tasks/pen-spin.md "Evaluation".

``dexrl eval RUN`` runs the protocol (:mod:`dexrl.eval.pen_spin`) on rows: the scripted
phase-timed gait, the searched open-loop gait, the random policy (on the run's hand and task
settings, full reward and touch on) and the run's PPO policy, plus ``--rows RUN2 ...``;
tables go to ``RUN/eval/eval.{csv,md}``. ``dexrl plot RUN...`` draws the training curves and,
per run, the per-fingertip touch over one episode and the finger × pen-third contact heat map
(``RUN/plots/``). ``dexrl play RUN`` rolls one episode: its metrics, and a video with
``--video``.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from dexrl.eval import pen_spin as ev
from dexrl.pretrained import open_target
from dexrl.runtime import CheckpointError

ROW_NAMES = {"full": "PPO (full)", "sparse": "PPO (sparse reward)", "notouch": "PPO (no touch)"}


def make_env(run, num_envs: int, *, seed: int = 0, threads: int = 1, task_cfg=None):
    """A BatchEnv of the run's task, hand and config (``task_cfg`` overrides it)."""
    from dexrl import registry

    cfg = run.cfg.task if task_cfg is None else task_cfg
    return registry.make_env(run.task, num_envs, run.hand, cfg, seed=seed, nthread=threads)


def row_name(run) -> str:
    """The row of a run: its variant's, and the learner's when it is not SB3 (the paper's)."""
    from dexrl.learners.sb3_ppo import variant_of

    name = ROW_NAMES[variant_of(run.cfg.task)]
    return name if run.learner == "sb3-ppo" else f"{name}, {run.learner}"


class RslPolicy:
    """An rsl_rl actor (a ``rsl-ppo`` run) as the protocol calls a policy: ``policy(obs [N, O],
    step) → actions [N, A]``, numpy in and out, around the reorientation evaluation's
    :class:`~dexrl.eval.reorient.PolicyActor` (mean actions unless ``deterministic`` is False).
    A recurrent actor's state is reset at step 0 (the protocol plays one episode per world)."""

    def __init__(self, model, deterministic: bool = True) -> None:
        from dexrl.eval.reorient import PolicyActor

        self.actor = PolicyActor(model, deterministic)

    def __call__(self, obs: np.ndarray, step: int = 0) -> np.ndarray:
        if step == 0:
            self.actor.reset(None)
        td = TensorDict({"policy": torch.as_tensor(obs, dtype=torch.float32)},
                        batch_size=[len(obs)])  # fmt: skip
        with torch.inference_mode():
            return self.actor(td).cpu().numpy()


def trained_policy(run, env, deterministic: bool = True, checkpoint=None):
    """The trained policy of ``run`` as the protocol calls it, whichever learner trained it:
    SB3's :class:`~dexrl.learners.sb3_ppo.Actor` (``sb3-ppo``) or rsl_rl's actor behind
    :class:`RslPolicy` (``rsl-ppo``); ``env`` is the BatchEnv it will act in, ``checkpoint``
    a checkpoint file of the run (default its latest)."""
    if run.learner == "sb3-ppo":
        from dexrl.learners import sb3_ppo

        return sb3_ppo.load_actor(run, checkpoint=checkpoint, deterministic=deterministic)
    if run.learner != "rsl-ppo":
        raise ValueError(f"run {run.dir} was trained with '{run.learner}'; pen-spin policies "
                         f"come from sb3-ppo or rsl-ppo")  # fmt: skip
    from dexrl.envs.adapters import RslVecEnv

    model = run.learner_module().load_actor(run, RslVecEnv(env), checkpoint)
    return RslPolicy(model, deterministic)


# settings that define a variant or the policy's interface: an evaluation cannot change them
FIXED_AT_EVAL = ("touch", "sparse", "actuators")


def perturbed(task_cfg, sets: list[str] | tuple[str, ...] = ()):
    """``task_cfg`` with the evaluation's ``--set`` items applied (a changed scene or start:
    ``init_noise``, ``scene.pen_mass``, ...). Settings of
    :data:`FIXED_AT_EVAL` are refused: they define the variant and the observation the
    policy was trained on."""
    from dexrl import config as config_mod

    for item in sets:
        key = item.split("=", 1)[0].strip()
        path = config_mod.resolve_key(task_cfg, key)
        if path.split(".")[0] in FIXED_AT_EVAL:
            raise ValueError(
                f"--set {item}: '{path}' defines the variant and the policy's observation and "
                f"cannot change at evaluation; allowed are the scene, start and task settings "
                f"but {', '.join(FIXED_AT_EVAL)}"
            )
    return config_mod.apply_sets(task_cfg, list(sets))


def evaluate_baselines(run, cfg: ev.EvalConfig, threads: int = 1,
                       baselines=ev.BASELINES, sets=()) -> dict:  # fmt: skip
    """The baseline rows on ``run``'s hand and task settings (with ``sets`` applied), with full
    reward and touch on."""
    base_cfg = perturbed(replace(run.cfg.task, touch=True, sparse=False), sets)
    return {name: ev.evaluate(lambda n: make_env(run, n, threads=threads, task_cfg=base_cfg),
                              lambda env, seed, name=name: ev.baseline(name, env, seed), cfg)
            for name in baselines}  # fmt: skip


def evaluate_run(run, cfg: ev.EvalConfig, deterministic: bool = True, threads: int = 1,
                 sets=(), checkpoint=None) -> dict:  # fmt: skip
    """The protocol metrics of ``run``'s PPO policy (mean actions unless ``deterministic`` is
    False; its ``checkpoint``, default the latest), in its task with ``sets`` applied."""
    task_cfg = perturbed(run.cfg.task, sets)
    actor = None

    def make_policy(env, seed):
        nonlocal actor  # loaded once, for the first seed's env (every seed's env is the same)
        actor = actor or trained_policy(run, env, deterministic, checkpoint)
        return actor

    return ev.evaluate(lambda n: make_env(run, n, threads=threads, task_cfg=task_cfg),
                       make_policy, cfg)  # fmt: skip


def evaluate_rows(targets: list[str], cfg: ev.EvalConfig, deterministic: bool = True,
                  threads: int = 1, baselines=ev.BASELINES, sets=()) -> dict:  # fmt: skip
    """The baseline rows (on the first run's hand and task, full reward, touch on), then one
    PPO row per run or shipped policy; ``sets`` changes every row's task alike."""
    runs = [open_target(t)[0] for t in targets]
    for run in runs:  # a bad --set fails before any episode
        perturbed(run.cfg.task, sets)
    results = evaluate_baselines(runs[0], cfg, threads, baselines, sets)
    for run in runs:
        name = row_name(run) + ("" if deterministic else ", sampled actions")
        while name in results:
            name += "'"
        results[name] = evaluate_run(run, cfg, deterministic, threads, sets)
    return results


def eval_main(target: str, argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl eval RUN", description=__doc__.splitlines()[0])
    p.add_argument("--rows", nargs="*", default=[], metavar="RUN", help="more runs as rows")
    p.add_argument("--episodes", type=int, default=5, help="episodes per seed")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--out", default=None, help="folder for eval.csv / eval.md (default RUN/eval)")
    p.add_argument("--stochastic", action="store_true", help="sample PPO actions (not the mean)")
    p.add_argument("--threads", type=int, default=1, help="physics threads")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="change every row's task alike, e.g. init_noise=0.025 or "
                        "scene.pen_mass=0.03 (a robustness test; tables in RUN/eval/set-...)")  # fmt: skip
    a = p.parse_args(argv)
    if a.episodes < 1:
        print("dexrl eval: --episodes must be >= 1", file=sys.stderr)
        return 2
    cfg = ev.EvalConfig(seeds=tuple(a.seeds), episodes=a.episodes, max_steps=a.max_steps)
    try:
        _, out_dir = open_target(target)
        results = evaluate_rows([target, *a.rows], cfg, not a.stochastic, a.threads,
                                sets=a.sets)  # fmt: skip
    except (CheckpointError, ValueError, KeyError) as e:
        msg = e.args[0] if isinstance(e, KeyError) and e.args else e
        print(f"dexrl eval: {msg}", file=sys.stderr)
        return 2
    default_out = out_dir / "eval"
    if a.sets:  # a perturbed table never overwrites the protocol's
        slug = "_".join(x.replace("=", "-").replace("/", "-").replace(" ", "") for x in a.sets)
        default_out = default_out / f"set-{slug}"
        print("task changed for every row: " + ", ".join(a.sets))
    csv_path, md_path = ev.write_tables(results, a.out or default_out)
    print(ev.to_markdown(results))
    print(f"dexrl: wrote {csv_path} and {md_path}")
    return 0


CURVES = {
    "reward": "rollout/ep_rew_mean",
    "KL": "train/approx_kl",
    "entropy": "train/entropy_loss",
    "value loss": "train/value_loss",
    "policy loss": "train/policy_gradient_loss",
    "rotation": "rollout/ep_rotation",
}
"""Panel → ``metrics.csv`` column of an ``sb3-ppo`` run (x: ``timesteps``)."""
RSL_CURVES = {
    "reward": "episode_reward",
    "KL": None,  # rsl_rl's PPO does not report it
    "entropy": "loss_entropy",
    "value loss": "loss_value",
    "policy loss": "loss_surrogate",
    "rotation": "final/rotation",
}
"""The same panels of an ``rsl-ppo`` run (x: ``env_steps``)."""


def plot_per_seed(per_run: dict[str, dict[str, dict]], baselines: dict[str, dict],
                  path: str | Path) -> Path:  # fmt: skip
    """The paper's per-seed results: for every variant (``per_run``: variant → run name → its
    protocol result, metric → (mean, std over the evaluation seeds)) one bar per training run,
    success rate and final rotation side by side, with the ``baselines`` rows (row → result) as
    dashed lines. Written to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [(v, name) for v, runs in per_run.items() for name in runs]
    fig, axes = plt.subplots(1, 2, figsize=(max(6.0, 0.7 * len(labels) + 3), 3.6))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, key, title in zip(axes, ("success", "rotation"),
                              ("success rate", "final rotation (rad)"), strict=True):  # fmt: skip
        for i, (variant, name) in enumerate(labels):
            mean, std = per_run[variant][name][key]
            c = colours[list(per_run).index(variant) % len(colours)]
            ax.bar(i, mean, yerr=std, color=c, capsize=3,
                   label=variant if name == next(iter(per_run[variant])) else None)  # fmt: skip
        for j, (row, res) in enumerate(baselines.items()):
            ax.axhline(res[key][0], ls="--", lw=1, color=colours[(len(per_run) + j) % len(colours)],
                       label=row)  # fmt: skip
        ax.set_xticks(range(len(labels)), [n for _, n in labels], rotation=45, ha="right",
                      fontsize=7)  # fmt: skip
        ax.set_title(title)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_main(targets: list[str], argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl plot RUN...", description="pen-spinning plots")
    p.add_argument("--out", default=None, help="folder for the PNGs (default: FIRST_RUN/plots)")
    p.add_argument("--seed", type=int, default=0, help="episode seed for the touch plots")
    p.add_argument("--max-steps", type=int, default=None)
    a = p.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dexrl.runs import common
    from dexrl.tasks import pen_spin as task

    try:
        opened = [open_target(t) for t in targets]
    except CheckpointError as e:
        print(f"dexrl plot: {e}", file=sys.stderr)
        return 2
    out = Path(a.out) if a.out else opened[0][1] / "plots"
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(CURVES), figsize=(4 * len(CURVES), 3.2))
    for run, _ in opened:  # training curves, from metrics.csv (the numbers TensorBoard has)
        rows = common.read_metrics(run.dir)
        sb3 = run.learner == "sb3-ppo"
        x, keys = ("timesteps", CURVES) if sb3 else ("env_steps", RSL_CURVES)
        for ax, label in zip(axes, CURVES, strict=True):
            key = keys[label]
            pts = [(row[x], row[key]) for row in rows if key in row and row[key] == row[key]]
            if pts:
                ax.plot(*zip(*pts, strict=True), label=run.name)
            ax.set_title(label)
            ax.set_xlabel("timesteps")
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7)
    fig.tight_layout()
    written = [out / "training_curves.png"]
    fig.savefig(written[0], dpi=90)
    plt.close(fig)
    for run, _ in opened:  # touch over one episode and the contact heat map, per policy
        env = make_env(run, 1)
        ep = ev.run_episode(env, trained_policy(run, env), a.seed, a.max_steps, record=True)
        dt = env.control_dt
        env.close()
        fig, ax = plt.subplots(figsize=(8, 3.2))
        t = np.arange(len(ep["touch"])) * dt
        for i, f in enumerate(task.FINGERS):
            ax.plot(t, ep["touch"][:, i], label=f)
        ax.set(
            xlabel="time (s)",
            ylabel="fingertip touch (N)",
            title=f"{run.name}: per-fingertip touch",
        )
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / f"touch_{run.name}.png", dpi=90)
        plt.close(fig)
        heat = ep["contacts"].mean(axis=0)  # [5 fingers, 3 thirds]: share of steps in contact
        fig, ax = plt.subplots(figsize=(4.5, 4))
        im = ax.imshow(heat, cmap="viridis", vmin=0)
        ax.set_xticks(range(3), task.PEN_SITES)
        ax.set_yticks(range(5), task.FINGERS)
        ax.set_title(f"{run.name}: contact share")
        fig.colorbar(im, ax=ax)
        fig.tight_layout()
        fig.savefig(out / f"contact_heatmap_{run.name}.png", dpi=90)
        plt.close(fig)
        written += [out / f"touch_{run.name}.png", out / f"contact_heatmap_{run.name}.png"]
    for w in written:
        print(f"dexrl: wrote {w}")
    return 0


def play_main(target: str, argv: list[str]) -> int:
    """Roll one episode of the policy: print its metrics; ``--video`` also writes a video."""
    p = argparse.ArgumentParser(prog="dexrl play RUN", description=play_main.__doc__)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--video", nargs="?", const="", default=None,
                   help="write a video (MP4 with imageio-ffmpeg, else GIF); default path "
                        "RUN/videos/play_SEED")  # fmt: skip
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--policy", default="trained", choices=["trained", *ev.BASELINES, "zero"])
    a = p.parse_args(argv)
    try:
        run, out_dir = open_target(target)
        env = make_env(run, 1, seed=a.seed)
        policy = (
            trained_policy(run, env)
            if a.policy == "trained"
            else ev.baseline(a.policy, env, a.seed)
        )
    except (CheckpointError, ValueError) as e:
        print(f"dexrl play: {e}", file=sys.stderr)
        return 2
    frames: list[np.ndarray] = []
    act = policy
    if a.video is not None:

        def act(obs, step):  # noqa: F811 - the same policy, rendering each step first
            frames.append(env.render(0))
            return policy(obs, step)

    ep = ev.run_episode(env, act, a.seed, a.max_steps)
    print(json.dumps({k: ep[k] for k in ev.METRICS}))
    if a.video is not None:
        from dexrl.eval.play import write_video

        stem = out_dir / "videos" / f"play_{a.seed}"
        path = write_video(frames, env.control_dt, a.video or None, stem)
        print(f"dexrl: wrote {path} ({len(frames)} frames)")
    env.close()
    return 0
