"""One run lifecycle for every system: run folder, resolved config, atomic checkpoints, resume,
SIGTERM, and the process group of data-parallel training.

``dexrl train TASK`` parses the shared options (:func:`train_parser`), resolves the config
(task preset + learner preset + ``--set``; :func:`resolve_config`), creates or reopens a
:class:`Run`, and hands it to the task's learner (``dexrl.learners.<family>.train(run, args)``),
which owns its loop. The learner writes checkpoints with :meth:`Run.save_checkpoint` (atomic)
and reads them back with :meth:`Run.load_checkpoint`.

``run.json`` holds the task, hand, seed, learner family, backend, device, world size and the
*resolved* config (``config.task`` and ``config.learner``, as dicts), never raw ``--set``
strings.
"""

from __future__ import annotations

import argparse
import os
import shutil
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from dexrl import config as config_mod
from dexrl import registry
from dexrl.runs import common
from dexrl.runtime import (  # noqa: F401 - re-exported for the verbs
    CKPT_FORMAT,
    CheckpointError,
    distributed_info,
    load_checkpoint,
    sigterm_as_interrupt,
)


@dataclass(frozen=True)
class RunConfig:
    """What a run is trained with: the task's config and the learner's config."""

    task: Any
    learner: Any


def learner_module(task: str, family: str | None = None):
    """The learner module of ``family``, by default the one the task's registry entry names."""
    from dexrl import learners

    return learners.get(family or registry.get(task).learner)


def resolve_config(
    task: str, preset_name: str, sets: list[str], learner: str | None = None
) -> RunConfig:
    """Task preset + learner preset of the same name (with the task's changes to it,
    :func:`dexrl.registry.learner_preset_changes`), then ``--set`` items (errors list keys).

    A key may be a full path (``task.scene.control_hz``, ``learner.num_envs``) or a unique
    suffix of one (``control_hz``, ``num_envs``, ``weights.dist``)."""
    task_presets = registry.presets(task)
    family = learner or registry.get(task).learner
    learner = learner_module(task, family)
    valid = sorted(set(task_presets) | set(learner.PRESETS))
    if preset_name not in valid:
        raise KeyError(
            f"unknown preset '{preset_name}' of {task}; valid presets: {', '.join(valid)}"
        )
    task_cfg = task_presets.get(preset_name, task_presets["paper"])
    learner_cfg = learner.PRESETS.get(preset_name, learner.PRESETS["paper"])
    changes = registry.learner_preset_changes(task, family, preset_name)
    if changes:
        learner_cfg = replace(learner_cfg, **changes)
    return config_mod.apply_sets(RunConfig(task_cfg, learner_cfg), sets)


class Run:
    """A run folder ``ROOT/TASK/NAME``: ``run.json``, ``metrics.csv``, ``tb/``, ``checkpoints/``,
    and the outputs of the verbs (``eval/``, ``plots/``, ``videos/``, ``export/``)."""

    def __init__(self, path: str | os.PathLike, meta: dict[str, Any], cfg: RunConfig) -> None:
        self.dir = Path(path)
        self.meta = meta
        self.cfg = cfg
        self._lock = None  # the open lock file while this process trains the run

    # ------------------------------------------------------------------------------ lock
    LOCK = ".lock"

    def lock(self) -> None:
        """Claim the run folder for this process's training, or refuse before any work.

        Two processes training one folder both write its checkpoints and metrics and corrupt
        the run. The claim is an exclusive ``flock`` on ``RUN/.lock``, which the kernel
        releases when the process ends however it ends (a killed run leaves no stale lock);
        the file holds the owner's pid for the error message. Where ``fcntl`` does not exist
        (Windows), or the file system has no ``flock`` (some network mounts), the claim is
        skipped."""
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX
            return
        if self._lock is not None:
            return
        path = self.dir / self.LOCK
        f = open(path, "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # held by another process
            f.seek(0)
            owner = f.read().strip() or "unknown"
            f.close()
            raise CheckpointError(
                f"run folder '{self.dir}' is being trained by another process (pid {owner}); "
                f"wait for it to end or stop it (kill -TERM {owner} saves and exits)"
            ) from None
        except OSError:  # no flock on this file system: train unclaimed, as without fcntl
            f.close()
            return
        f.seek(0)
        f.truncate()
        f.write(f"{os.getpid()}\n")
        f.flush()
        self._lock = f

    def unlock(self) -> None:
        """Release :meth:`lock`'s claim (also released when the process ends)."""
        if self._lock is not None:
            self._lock.close()  # closing the descriptor drops the flock
            self._lock = None

    # ------------------------------------------------------------------------------ create
    @classmethod
    def create(cls, root, task: str, name: str | None, cfg: RunConfig, *, hand: str, seed: int,
               preset: str, backend: str = "cpu", device: str = "cpu", world_size: int = 1,
               write: bool = True, learner: str | None = None,
               meta_extra: dict[str, Any] | None = None) -> Run:  # fmt: skip
        """A new run folder with its ``run.json`` (``write=False``: another rank writes it);
        ``meta_extra``: more run.json entries (a fork's ``forked_from``)."""
        entry = registry.get(task)
        extra = dict(
            hand=hand, preset=preset, learner=learner or entry.learner, backend=backend, device=device,
            world_size=int(world_size), **(meta_extra or {}),
        )  # fmt: skip
        config = {"task": config_mod.to_dict(cfg.task), "learner": config_mod.to_dict(cfg.learner)}
        if write:
            path = common.new_run_dir(root, task, name)
            meta = common.write_run_meta(path, task, config, seed, **extra)
        else:
            path = Path(root) / task / (name or "rank-local")
            meta = {"task": task, "seed": int(seed), "config": config, **extra}
        return cls(path, meta, cfg)

    @classmethod
    def open(cls, path: str | os.PathLike) -> Run:
        """An existing run folder, its config typed again; clear errors for a bad folder."""
        p = Path(path)
        if not p.is_dir():
            raise CheckpointError(f"run folder '{p}' does not exist")
        try:
            meta = common.read_run_meta(p)
        except (FileNotFoundError, ValueError) as e:
            raise CheckpointError(str(e)) from e
        task = meta.get("task")
        try:
            entry = registry.get(task)
        except KeyError as e:
            raise CheckpointError(f"'{p}': {e.args[0]}") from e
        conf = meta.get("config", {})
        if "task" not in conf or "learner" not in conf:
            raise CheckpointError(
                f"'{p}' was written by an older dexrl (no config.task / config.learner in "
                f"run.json); train it again"
            )
        try:
            task_cfg = config_mod.from_dict(registry.load(entry.config), conf["task"])
            family = meta.get("learner") or entry.learner
            learner_cfg = config_mod.from_dict(learner_module(task, family).Config, conf["learner"])
        except (config_mod.ConfigError, TypeError, ValueError) as e:
            raise CheckpointError(f"'{p}/run.json' does not fit this dexrl ({e})") from e
        return cls(p, meta, RunConfig(task_cfg, learner_cfg))

    # ------------------------------------------------------------------------------ fields
    @property
    def task(self) -> str:
        return self.meta["task"]

    @property
    def learner(self) -> str:
        """The learner family that trained the run."""
        return self.meta.get("learner") or registry.get(self.task).learner

    def learner_module(self):
        return learner_module(self.task, self.learner)

    @property
    def hand(self) -> str:
        return self.meta["hand"]

    @property
    def seed(self) -> int:
        return int(self.meta["seed"])

    @property
    def name(self) -> str:
        return self.dir.name

    def metrics(self) -> common.MetricsCSV:
        return common.MetricsCSV(self.dir / common.METRICS)

    # ------------------------------------------------------------------------------ checkpoints
    def checkpoint_path(self, name: str = "latest") -> Path:
        return self.dir / "checkpoints" / f"{name}.pt"

    def save_checkpoint(self, state: dict[str, Any], name: str = "latest") -> Path:
        """``state`` (tensors, numbers, strings) written atomically, tagged with task and hand."""
        path = self.checkpoint_path(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        tagged = {"format": CKPT_FORMAT, "task": self.task, "hand": self.hand, **state}
        common.atomic_torch_save(tagged, path)
        return path

    def load_checkpoint(self, path: str | os.PathLike | None = None) -> dict[str, Any]:
        """A checkpoint read with ``weights_only=True``; clear errors for bad or foreign files."""
        return load_checkpoint(path or self.checkpoint_path(), self.task, self.hand)


def train_parser(task: str, learner: str | None = None) -> argparse.ArgumentParser:
    """The options every ``dexrl train TASK`` takes, plus those of the learner (``--learner``,
    default the task's own), which may add its own."""
    from dexrl import learners

    entry = registry.get(task)
    family = learner or entry.learner
    p = argparse.ArgumentParser(
        prog=f"dexrl train {task}",
        description=f"Train {entry.description} with the '{family}' learner.",
    )
    p.add_argument("--learner", default=family, choices=list(learners.LEARNERS),
                   help=f"learner family (default for {task}: {entry.learner})")  # fmt: skip
    p.add_argument("--hand", default=None, help="hand name (`dexrl models list`)")
    p.add_argument("--preset", default="cpu", help="named settings: paper | cpu (task + learner)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                   help="override a setting by path or unique suffix, e.g. weights.dist=0")  # fmt: skip
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--iterations", type=int, default=None, help="iterations (updates) to run now")
    p.add_argument("--timesteps", type=int, default=None, help="total env steps of the run")
    p.add_argument("--minutes", type=float, default=None, help="wall-clock budget of this sitting")
    p.add_argument("--run-dir", default="runs", help="root folder of runs")
    p.add_argument("--name", default=None, help="run name (default: a time stamp)")
    p.add_argument("--resume", default=None, metavar="RUN", help="continue this run folder")
    p.add_argument("--fork", default=None, metavar="RUN",
                   help="a new run (--name) that continues RUN's latest checkpoint (weights, "
                        "optimiser, curriculum, curve) under RUN's settings changed by --set")  # fmt: skip
    p.add_argument("--backend", default="cpu", choices=["cpu", "warp"], help="physics backend")
    p.add_argument("--device", default="cpu", help="torch device: cpu | cuda | cuda:i")
    p.add_argument("--threads", type=int, default=None, help="CPU threads (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    extra = getattr(learner_module(task, family), "add_train_args", None)
    if extra is not None:  # the learner's own options (e.g. SB3's --variant)
        extra(p)
    return p


def open_or_create(task: str, args: argparse.Namespace) -> Run:
    """The run of ``dexrl train``: reopened with ``--resume`` (no ``--set`` then), else new,
    and claimed for this process (:meth:`Run.lock`; the caller releases it with
    :meth:`Run.unlock`).

    Under torchrun every rank builds the same config; rank 0 creates and claims the folder."""
    rank, _, world = distributed_info()
    if getattr(args, "fork", None):
        if args.resume:
            raise ValueError("--fork and --resume exclude each other")
        run = fork(args.fork, task, args.run_dir, args.name, args.sets, world_size=world,
                   learner=getattr(args, "learner", None), write=rank == 0)  # fmt: skip
        if rank == 0:
            run.lock()
        return run
    if args.resume:
        if args.sets:
            raise ValueError("--set cannot change a resumed run; start a new run instead")
        run = _open_source(args.resume, task, getattr(args, "learner", None))
        if rank == 0:
            run.lock()  # another process training this folder is refused here
        return run
    hand = args.hand or registry.default_hand(task)
    registry.check_hand(task, hand)  # unknown hands refused before any work
    cfg = resolve_config(task, args.preset, args.sets, args.learner)
    check = getattr(learner_module(task, args.learner), "check_config", None)
    if registry.get(task).batch:
        # build the task once before any folder exists: a bad setting (an unknown actuator,
        # a value the task refuses) fails here, with nothing written
        env = registry.make_env(task, 1, hand, cfg.task, nthread=1)
        try:
            if check is not None:  # e.g. a distillation teacher that fits this task and hand
                check(cfg.learner, task, hand, env=env, task_cfg=cfg.task)
        finally:
            env.close()
    elif check is not None:  # a non-batch task's configs check themselves when built
        check(cfg.learner, task, hand, env=None, task_cfg=cfg.task)
    if world > 1 and args.name is None:
        raise ValueError("under torchrun, name the run (--name) so that every rank agrees on it")
    run = Run.create(args.run_dir, task, args.name, cfg, hand=hand, seed=args.seed,
                     preset=args.preset, backend=args.backend, device=args.device,
                     world_size=world, write=rank == 0, learner=args.learner)  # fmt: skip
    if rank == 0:
        run.lock()
    return run


def _shapes(task: str, hand: str, cfg) -> dict[str, tuple]:
    """Observation groups' widths and the action count of the task's env under ``cfg``."""
    env = registry.make_env(task, 1, hand, cfg, nthread=1)
    try:
        shapes = {k: tuple(v.shape[1:]) for k, v in env.observe().items()}
        shapes["actions"] = (env.num_actions,)
        return shapes
    finally:
        env.close()


def _open_source(path: str | os.PathLike, task: str, learner: str | None) -> Run:
    """The run folder a resume or a fork continues, refused if it is another task's or was
    trained by another learner than ``learner`` (None: any)."""
    run = Run.open(path)
    if run.task != task:
        raise CheckpointError(f"'{path}' is a run of task '{run.task}', not '{task}'")
    if learner not in (None, run.learner):
        raise ValueError(f"'{path}' was trained by '{run.learner}', not '{learner}'")
    return run


def fork(source: str | os.PathLike, task: str, root: str | os.PathLike, name: str | None,
         sets: list[str], *, learner: str | None = None, world_size: int = 1,
         write: bool = True) -> Run:  # fmt: skip
    """A new run ``ROOT/TASK/NAME`` that continues ``source``'s latest checkpoint under its
    settings changed by ``sets`` (``dexrl train TASK --fork SOURCE --name NAME --set …``).

    The new folder gets the source's checkpoint and metrics.csv (so that its curve starts
    where the source's stood) and a run.json with the changed config, the source's hand,
    learner, preset, backend, device and seed, and ``forked_from`` (the source, its iteration
    and env steps, the changes). Training then resumes it as any run. Only
    ``checkpoints/latest.pt`` and ``metrics.csv`` are copied: a learner's side files (RLPD's
    replay buffers) start empty, as they do when a run is resumed from a copy without them.
    A learner module's ``fork_checkpoint(ck, before, after, seed)``, where it has one, carries
    the checkpoint over a change of its networks (rsl-ppo: wider hidden layers) and refuses
    what it cannot carry. A change that alters the observation or action shapes, an unknown
    key, a source of another task or learner, or a source without a checkpoint is refused
    before the folder exists.
    Written here because rsl_rl and SB3 load weights into a runner, not into a new run folder
    with its own config and curve."""
    src = _open_source(source, task, learner)
    if not sets:
        raise ValueError("--fork needs at least one --set (else resume the run itself)")
    if name is None:
        raise ValueError("--fork needs --name for the new run")
    ck_path = src.checkpoint_path()
    if not ck_path.is_file():
        raise CheckpointError(f"'{source}' has no checkpoint to fork ({ck_path})")
    cfg = config_mod.apply_sets(src.cfg, sets)
    if registry.get(task).batch:
        before, after = _shapes(task, src.hand, src.cfg.task), _shapes(task, src.hand, cfg.task)
        diff = {k: (before.get(k), after.get(k)) for k in before.keys() | after.keys()
                if before.get(k) != after.get(k)}  # fmt: skip
        if diff:
            raise ValueError(f"--set {' '.join(sets)} changes the shape of {diff} (before, after): "
                             f"the checkpoint's networks would not fit; start a new run instead")  # fmt: skip
    ck = src.load_checkpoint()
    # a learner may carry its weights over a change of its networks' shape (rsl-ppo: wider
    # hidden layers); it refuses what it cannot carry, before the folder exists
    carry = getattr(learner_module(task, src.learner), "fork_checkpoint", None)
    forked = carry(ck, src.cfg.learner, cfg.learner, seed=src.seed) if carry else ck
    origin = {"run": str(source), "iteration": int(ck.get("iteration", 0)),
              "env_steps": int(ck.get("env_steps", 0)), "sets": list(sets)}  # fmt: skip
    meta = src.meta
    run = Run.create(root, task, name, cfg, hand=src.hand, seed=src.seed,
                     preset=meta.get("preset", "cpu"), backend=meta.get("backend", "cpu"),
                     device=meta.get("device", "cpu"), world_size=world_size, write=write,
                     learner=src.learner, meta_extra={"forked_from": origin})  # fmt: skip
    if write:
        run.checkpoint_path().parent.mkdir(parents=True, exist_ok=True)
        if forked is ck:
            shutil.copy2(ck_path, run.checkpoint_path())
        else:
            run.save_checkpoint(forked)
        if (src.dir / common.METRICS).is_file():
            shutil.copy2(src.dir / common.METRICS, run.dir / common.METRICS)
    return run
