"""The on-policy loop that drives rsl_rl's algorithms (PPO, distillation) over a run, top to
bottom: act → step → store → returns → update → log → checkpoint.

Both rsl_rl algorithms speak the same protocol (``act``, ``process_env_step``,
``compute_returns``, ``update``, ``save``/``load``, ``train_mode``), so one loop serves both; a
learner module hands it an :class:`Algorithm` naming only what differs (how the algorithm is
built and restored, what its checkpoint adds, the extra figures it logs). The loop owns the
rest: seeding per torchrun rank, resume, budgets (``--iterations``, ``--timesteps``,
``--minutes``), metrics.csv + TensorBoard, atomic checkpoints, SIGTERM.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch

from dexrl.learners import distributed
from dexrl.runtime import CheckpointError, distributed_info, sigterm_as_interrupt


@dataclass
class Algorithm:
    """An rsl_rl algorithm and what the loop needs to know about it."""

    alg: Any
    """rsl_rl ``PPO`` or ``Distillation``."""
    load_cfg: dict[str, bool]
    """Which state dicts a checkpoint restores (``alg.load``'s ``load_cfg``)."""
    synced: torch.nn.Module
    """The model every data-parallel rank must end with (the actor, the student)."""
    banner: str
    """What the first progress line says is being trained."""
    reward_scale: float = 1.0
    """Rewards are multiplied by this before the algorithm sees them (logs stay unscaled)."""
    update: Callable[[], dict] | None = None
    """The update (default ``alg.update``)."""
    extra_state: dict[str, Any] = field(default_factory=dict)
    """Checkpoint entries beyond the models, counters, RNGs and task state."""
    figures: Callable[[], dict[str, float]] = dict
    """Figures logged after each update beyond the losses (e.g. the action std)."""
    loss_label: str = ""
    """``loss_*`` column shown on the progress line ("" for none)."""


def checkpoint_state(algo: Algorithm, env, iteration: int, env_steps: int) -> dict:
    """Models, optimiser and normalisers (``alg.save``), counters, RNGs, task state."""
    task_state = env.task.state_dict() if hasattr(env.task, "state_dict") else {}
    return {
        "iteration": int(iteration),
        "env_steps": int(env_steps),
        "learning_rate": float(algo.alg.learning_rate),
        **algo.extra_state,
        **algo.alg.save(),
        "rng": {"torch": torch.get_rng_state(), "env": env.generator.get_state().cpu()},
        "task_state": task_state,
    }


def restore(algo: Algorithm, env, checkpoint: dict, rng: bool = True, task_state: bool = True):
    """The models (and optimiser), learning rate, RNGs and task state of a checkpoint.

    The learning rate is the checkpoint's only under an adaptive schedule, whose current value
    is state the run has learned. Otherwise it is the config's: the optimiser's state would
    bring back the checkpoint's, so a fork's ``--set learning_rate=…`` would have trained at
    the source's rate while its run.json said otherwise."""
    alg = algo.alg
    configured = alg.learning_rate  # rsl_rl's load sets it from the optimiser's state
    try:
        alg.load(checkpoint, algo.load_cfg, strict=True)
    except (RuntimeError, KeyError, ValueError) as e:
        raise CheckpointError(f"checkpoint does not match this model ({e})") from e
    alg.learning_rate = configured
    if "learning_rate" in checkpoint and getattr(alg, "schedule", "fixed") == "adaptive":
        alg.learning_rate = checkpoint["learning_rate"]
    for g in alg.optimizer.param_groups:
        g["lr"] = alg.learning_rate
    if rng:
        torch.set_rng_state(checkpoint["rng"]["torch"])
        env.generator.set_state(checkpoint["rng"]["env"].to(env.generator.device))
    if task_state and hasattr(env.task, "load_state_dict"):
        env.task.load_state_dict(checkpoint.get("task_state", {}))


def _progress(row: dict, end_it, left_s: float, loss_label: str) -> str:
    def get(k):
        return row.get(k, float("nan"))

    left_s = max(left_s, 0.0)  # a --minutes budget overrun by the last iteration reads 0, not < 0
    left = "?" if not math.isfinite(left_s) else f"{int(left_s) // 60}m{int(left_s) % 60:02d}s"
    loss = f"{loss_label} {get('loss_' + loss_label):.4f} | " if loss_label else ""
    std = f"std {row['action_std']:.2f} | " if "action_std" in row else ""
    return (
        f"it {row['iteration']:>5}/{end_it} | steps {row['env_steps']:>11,} | "
        f"{row['steps_per_s']:>6,.0f} sps | rew/step {row['reward']:7.3f} | "
        f"ep rew {get('episode_reward'):8.1f} | ep len {get('episode_steps'):6.1f} | "
        f"{loss}{std}ETA {left}"
    )


def train(run, args, cfg, make_env, build: Callable[..., Algorithm]) -> int:
    """The loop for ``run``. ``cfg`` has ``num_envs``, ``num_steps_per_env``,
    ``max_iterations`` and ``save_interval``; ``make_env(run, n, seed, threads=, backend=,
    device=)`` gives the rsl_rl VecEnv; ``build(env, device, multi_gpu)`` the algorithm."""
    from torch.utils.tensorboard import SummaryWriter

    from dexrl.learners.logger import StepLogger

    rank, _, world = distributed_info()
    backend = run.meta.get("backend", "cpu")
    multi_gpu, device = distributed.setup(run.meta.get("device", "cpu"))
    threads = args.threads or max(1, (os.cpu_count() or 1) // world)
    torch.set_num_threads(threads)
    seed = run.seed + 1000 * rank  # each rank its own worlds
    torch.manual_seed(seed)
    env = make_env(run, cfg.num_envs, seed, threads=threads, backend=backend, device=device)
    try:
        algo = build(env, device, multi_gpu)
    except BaseException:
        env.close()
        raise
    alg = algo.alg
    update = algo.update or alg.update
    it = env_steps = 0
    if run.checkpoint_path().is_file():  # a resumed run
        ck = run.load_checkpoint()
        it, env_steps = ck["iteration"], ck["env_steps"]
        algo.extra_state.update({k: ck[k] for k in algo.extra_state if k in ck})
        # rank 0 saved its RNG states; the other ranks draw their own worlds again
        restore(algo, env, ck, rng=rank == 0)
        if rank > 0:
            torch.manual_seed(seed + it)
            env.seed(seed + it)
        env.reset()  # new episodes; the env's generator state was restored just above
    if hasattr(env.task, "desynchronise"):
        # spread the per-target clocks over the worlds, after a resume's reset too: with every
        # clock at 0 no target can time out in the first steps_per_target steps, the share of
        # targets reached reads high, and the curriculum widened on it (trial R10's resume)
        env.task.desynchronise(env.generator)
    it0 = it  # the iteration of the reset above (or of the start): the curriculum's clock
    if multi_gpu:
        alg.broadcast_parameters()
    lead = rank == 0
    metrics = run.metrics() if lead else None
    if metrics is not None:
        metrics.truncate_after("iteration", it)
    writer = SummaryWriter(str(run.dir / "tb"), purge_step=it + 1 if it else None) if lead else None
    end_it = cfg.max_iterations
    if args.iterations is not None:
        end_it = min(end_it, it + args.iterations)
    end_steps = args.timesteps or math.inf
    budget = args.minutes * 60 if args.minutes is not None else math.inf
    if lead:
        print(f"dexrl: {algo.banner} ({cfg.num_envs} envs × {world} process(es), "
              f"{env.num_actions} actions, {backend}/{device}) → {run.dir}"
              + (f" (resumed at iteration {it})" if it else ""), flush=True)  # fmt: skip
    logger = StepLogger(env.num_envs, env.device)
    batch = cfg.num_steps_per_env * env.num_envs * world
    t0, last = time.time(), 0.0
    t_prev = float(metrics.rows[-1].get("time_s") or 0.0) if metrics and metrics.rows else 0.0
    interrupted = False
    obs = env.get_observations()
    alg.train_mode()
    with sigterm_as_interrupt() as interrupts:
        try:
            while it < end_it and env_steps < end_steps and time.time() - t0 + last <= budget:
                ts = time.time()
                with torch.inference_mode():
                    for _ in range(cfg.num_steps_per_env):
                        actions = alg.act(obs)
                        obs, reward, done, extras = env.step(actions)
                        alg.process_env_step(obs, reward * algo.reward_scale, done, extras)
                        logger.process_env_step(reward, done, extras)
                    alg.compute_returns(obs)
                # the update, its row and its checkpoint commit together (a SIGTERM waits)
                with interrupts.deferred():
                    losses = update()
                    it += 1
                    env_steps += batch
                    last = time.time() - ts
                    row = {"iteration": it, "env_steps": env_steps, "steps_per_s": batch / last,
                           **logger.summary()}  # fmt: skip
                    row.update({f"loss_{k}": float(v) for k, v in losses.items()})
                    row["learning_rate"] = float(alg.learning_rate)
                    row.update(algo.figures())
                    row["time_s"] = t_prev + time.time() - t0
                    if hasattr(env.task, "curriculum"):  # judged once the clocks have settled
                        since = (it - 1 - it0) * cfg.num_steps_per_env
                        row.update(env.task.curriculum(row, since_reset=since))
                    if not lead:
                        continue
                    metrics.log(row)
                    for k, v in row.items():
                        if k != "iteration" and isinstance(v, float) and math.isfinite(v):
                            writer.add_scalar(k, v, it)
                    state = checkpoint_state(algo, env, it, env_steps)
                    run.save_checkpoint(state)
                    if it % cfg.save_interval == 0:
                        run.save_checkpoint(state, f"model_{it}")
                if not args.quiet:
                    left = min((end_it - it) * last, budget - (time.time() - t0))
                    print(_progress(row, end_it, left, algo.loss_label), flush=True)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if lead and it > 0:
                run.save_checkpoint(checkpoint_state(algo, env, it, env_steps))
            if writer is not None:
                writer.close()
            env.close()
    if multi_gpu and not interrupted:
        distributed.check_in_sync(algo.synced, lead, world)
    if multi_gpu:
        distributed.teardown()
    if lead:
        print(f"dexrl: {'interrupted; ' if interrupted else ''}saved iteration {it} "
              f"({env_steps:,} env steps) to {run.checkpoint_path()}", flush=True)  # fmt: skip
    return 130 if interrupted else 0
