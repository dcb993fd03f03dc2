"""Shipped policies: small trained weights installed with the package.

A shipped policy ``NAME`` (``reorient/shadow-like``, ``test/reorient-tiny``) is a run-like folder
inside this package, ``dexrl/pretrained/NAME/``:

- ``run.json``: the run's metadata and resolved config, as written by ``dexrl train``;
- ``checkpoints/latest.pt``: its weights;
- ``card.md`` (optional): how it was trained and its protocol figures;
- ``metrics.csv`` (optional): its training curves.

Because the folder is run-like, ``dexrl eval|play pretrained:NAME`` work as on a run folder
(:func:`open_target`). From Python::

    import dexrl.pretrained as pretrained

    pretrained.names()                         # what ships
    policy = pretrained.load("test/reorient-tiny")
    env = policy.make_env()                    # the Gymnasium env it was trained for, eval-ready
    obs, info = env.reset(seed=0)
    policy.reset()                             # clears recurrent state (call at every reset)
    action = policy.act(obs)                   # deterministic float32 action [A]

A run is shipped with ``python -m dexrl.pretrained.ship RUN NAME`` (:mod:`dexrl.pretrained.ship`).
This module imports nothing heavy until :func:`load` is called.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import fields, is_dataclass, replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent
"""The folder that holds the shipped policies (this package)."""

RUN_JSON = "run.json"
CHECKPOINT = "checkpoints/latest.pt"
CARD = "card.md"
METRICS = "metrics.csv"

_SEGMENT = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")

EVAL_FIELDS: dict[str, Any] = {
    "curriculum_step": 0.0,
    "target_max_angle": math.pi,
    "reset_cache_size": 0,
}
"""Task-config fields set for evaluation wherever a task config has them: no training
curriculum, targets over the whole task (for reorientation: uniform on SO(3), the protocol),
resets from the task's own start distribution (no cache of training states)."""


# ------------------------------------------------------------------------------------ names
def check_name(name: str) -> str:
    """``name`` if it is a valid policy name (``/``-separated segments of letters, digits,
    ``.``, ``_``, ``-``, none starting with ``.`` or ``-``), else ValueError."""
    parts = str(name).split("/")
    if not name or not all(_SEGMENT.match(p) for p in parts):
        raise ValueError(
            f"invalid pretrained policy name {name!r}: use '/'-separated segments of letters, "
            f"digits, '.', '_' and '-' (e.g. 'reorient/shadow-like')"
        )
    return str(name)


def _root(root: str | Path | None) -> Path:
    return ROOT if root is None else Path(root)


def names(root: str | Path | None = None) -> list[str]:
    """The shipped policies (every folder under the package with a ``run.json``), sorted."""
    base = _root(root)
    if not base.is_dir():
        return []
    found = []
    for p in base.rglob(RUN_JSON):
        rel = p.parent.relative_to(base)
        if rel.parts and not any(part.startswith((".", "_")) for part in rel.parts):
            found.append(rel.as_posix())
    return sorted(found)


def folder(name: str, root: str | Path | None = None) -> Path:
    """The run-like folder of shipped policy ``name``; unknown names raise KeyError listing
    :func:`names`."""
    base = _root(root)
    valid = names(root)
    if name not in valid:
        listed = ", ".join(valid) if valid else "(none)"
        raise KeyError(f"unknown pretrained policy '{name}'; shipped policies: {listed}")
    return base / name


def card(name: str, root: str | Path | None = None) -> str:
    """The policy's ``card.md``, or a short description from its ``run.json`` when none ships."""
    d = folder(name, root)
    p = d / CARD
    if p.is_file():
        return p.read_text()
    import json

    meta = json.loads((d / RUN_JSON).read_text())
    return (
        f"# {name}\n\nTask `{meta.get('task')}`, hand `{meta.get('hand')}`, learner "
        f"`{meta.get('learner')}`, seed {meta.get('seed')}. No card.md ships with this policy.\n"
    )


# ------------------------------------------------------------------------------------ policy
def eval_task_config(cfg: Any) -> Any:
    """A task config made evaluation-ready: :data:`EVAL_FIELDS` set where the config has them."""
    if not is_dataclass(cfg):
        return cfg
    have = {f.name for f in fields(cfg)}
    return replace(cfg, **{k: v for k, v in EVAL_FIELDS.items() if k in have})


class PretrainedPolicy:
    """A shipped (or any run folder's) policy, ready to act in one Gymnasium env.

    ``name``, ``task``, ``hand``, ``learner``, ``run`` (the :class:`~dexrl.runs.lifecycle.Run`),
    ``task_config`` (the run's task config made evaluation-ready), ``checkpoint_info``
    (iteration, env steps), ``action_dim``, ``obs_groups`` (what :meth:`act` reads) and
    ``obs_dims`` (the size of every observation group of one env)."""

    def __init__(self, name: str, run, actor) -> None:
        self.name = name
        self.run = run
        self._actor = actor
        self.task_config = actor.task_config
        self.checkpoint_info: dict[str, Any] = dict(actor.checkpoint_info)
        self.action_dim: int = int(actor.num_actions)
        self.obs_groups: list[str] = list(actor.obs_groups)
        self.obs_dims: dict[str, int] = dict(actor.obs_dims)

    @property
    def task(self) -> str:
        return self.run.task

    @property
    def hand(self) -> str:
        return self.run.hand

    @property
    def learner(self) -> str:
        return _learner_family(self.run)

    def __repr__(self) -> str:
        return (
            f"PretrainedPolicy({self.name!r}, task={self.task!r}, hand={self.hand!r}, "
            f"learner={self.learner!r}, iteration={self.checkpoint_info.get('iteration')})"
        )

    def make_env(self, **overrides: Any):
        """``gymnasium.make`` of the task's id with the policy's hand and its evaluation-ready
        task config. ``overrides`` go to the env (``render_mode``, ``seed``, ``nthread``, a full
        ``cfg``, or task-config fields by path or unique suffix, e.g. ``weights__dist=0``); the
        hand is the policy's and cannot be changed."""
        import gymnasium as gym

        from dexrl import registry

        if "hand" in overrides and overrides["hand"] != self.hand:
            raise ValueError(
                f"policy '{self.name}' was trained for hand '{self.hand}', not "
                f"'{overrides['hand']}'"
            )
        overrides.pop("hand", None)
        registry.register_gym()  # idempotent; `import dexrl` has normally done it
        # e.g. a HiFun policy's task and frozen skill
        kw = {"cfg": self.task_config, **getattr(self._actor, "env_kwargs", {}), **overrides}
        return gym.make(registry.get(self.task).env_id, hand=self.hand, **kw)

    def reset(self) -> None:
        """Clear the recurrent state; call it whenever the env is reset."""
        self._actor.reset()

    def act(self, obs) -> Any:
        """The deterministic action (numpy float32 [A], clipped to [−1, 1]) for ONE env's
        observation: the Gymnasium env's dict of arrays (``policy``/``critic``), or the
        ``policy`` array alone. Advances the recurrent state. (A grasping policy takes the
        env's ``color`` / ``depth`` dict and returns its int64 (rotation, row, col).)"""
        import numpy as np

        groups = self.obs_groups
        if getattr(self._actor, "raw_obs", False):  # a dict of images, a discrete action
            if not isinstance(obs, Mapping) or any(g not in obs for g in groups):
                raise ValueError(f"policy '{self.name}' reads an observation dict with "
                                 f"{groups}; got {type(obs).__name__}")  # fmt: skip
            return np.asarray(self._actor.act(obs), dtype=np.int64)
        if not isinstance(obs, Mapping):
            if len(groups) != 1:
                raise ValueError(
                    f"policy '{self.name}' reads observation groups {groups}; pass a dict"
                )
            obs = {groups[0]: obs}
        missing = [g for g in groups if g not in obs]
        if missing:
            raise ValueError(
                f"observation lacks group(s) {missing} (policy '{self.name}' reads {groups}; "
                f"got {sorted(obs)})"
            )
        arrays = {}
        for g in groups:
            a = np.asarray(obs[g], dtype=np.float32).reshape(-1)
            want = self.obs_dims[g]
            if a.shape != (want,):
                raise ValueError(
                    f"observation group '{g}' must have {want} values for one env, got "
                    f"shape {np.shape(obs[g])} (act() takes one env's observation)"
                )
            arrays[g] = a
        action = np.asarray(self._actor.act(arrays), dtype=np.float32).reshape(-1)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    __call__ = act


# ------------------------------------------------------------------------------------ loaders
class _RslActor:
    """An rsl_rl actor restored from a run's checkpoint, for one env at a time: a PPO actor
    (``rsl-ppo``) or a distilled student (``rsl-distill``; its teacher is not needed)."""

    def __init__(self, run, task_cfg, checkpoint: str | Path | None = None) -> None:
        import contextlib
        import io

        from dexrl.learners import rsl_ppo

        self.task_config = task_cfg
        # rsl_rl builds its models from an observation TensorDict and an env: one world, once
        with contextlib.redirect_stdout(io.StringIO()):
            env = rsl_ppo.make_env(run, 1, 0, threads=1, task_cfg=task_cfg)
        try:
            self.model = run.learner_module().load_actor(run, env, checkpoint)
            self.obs_dims = {k: int(v.shape[-1]) for k, v in env.get_observations().items()}
            self.num_actions = int(env.num_actions)
        finally:
            env.close()
        self.model.eval()
        self.obs_groups = list(self.model.obs_groups)
        self.checkpoint_info = dict(getattr(self.model, "checkpoint_info", {}))
        self.reset()

    def reset(self) -> None:
        self.model.reset(None)

    def act(self, arrays: dict) -> Any:
        import torch
        from tensordict import TensorDict

        td = TensorDict(
            {k: torch.from_numpy(v.copy())[None] for k, v in arrays.items()}, batch_size=[1]
        )
        with torch.inference_mode():
            action = self.model(td, stochastic_output=False)
        return action[0].detach().cpu().numpy()


def _load_rsl(run, task_cfg, checkpoint=None):
    return _RslActor(run, task_cfg, checkpoint)


def _load_sb3_ppo(run, task_cfg, checkpoint=None):
    from dexrl.learners import sb3_ppo

    actor = sb3_ppo.load_actor(run, None, checkpoint)
    actor.task_config = task_cfg
    return actor


class _GraspActor:
    """A grasping FCN (``fcn-q``) restored from a run's checkpoint: height-map dict in,
    greedy (rotation, row, col) out."""

    raw_obs = True

    def __init__(self, run, task_cfg, checkpoint: str | Path | None = None) -> None:
        from dexrl.learners import fcn_q

        self.task_config = task_cfg
        self.actor = fcn_q.load_actor(run, None, checkpoint)
        self.size = int(task_cfg.heightmap_size)
        self.checkpoint_info = self.actor.checkpoint_info
        self.num_actions = 3
        self.obs_groups = ["color", "depth"]
        self.obs_dims = {"color": self.size * self.size * 3, "depth": self.size * self.size}

    def reset(self) -> None:
        pass

    def act(self, obs) -> Any:
        import numpy as np

        s = self.size
        o = {"color": np.asarray(obs["color"], np.uint8).reshape(s, s, 3),
             "depth": np.asarray(obs["depth"], np.float32).reshape(s, s)}  # fmt: skip
        return np.array(self.actor.act(o), dtype=np.int64)


def _load_fcn_q(run, task_cfg, checkpoint=None):
    return _GraspActor(run, task_cfg, checkpoint)


class _HiFunActor:
    """A HiFun coordination policy (``rlpd``) restored from a run's checkpoint: its env is the
    run's task with the frozen skill it was trained with (``env_kwargs``)."""

    def __init__(self, run, task_cfg, checkpoint: str | Path | None = None) -> None:
        from dexrl.envs.hifun import OBS_DIM
        from dexrl.learners import rlpd

        self.task_config = task_cfg
        self.actor = rlpd.load_actor(run, None, checkpoint)
        self.checkpoint_info = self.actor.checkpoint_info
        self.num_actions = rlpd.act_dim(run.cfg.learner)
        self.obs_groups = ["policy"]
        self.obs_dims = {"policy": OBS_DIM}
        env = rlpd.make_env(run)  # the frozen skill, if the run had one
        skill = None if env.__class__.__name__ == "FlatHiFunEnv" else env.skill
        env.close()
        self.env_kwargs = {"task": run.cfg.learner.task}
        if skill is not None and skill.__class__.__name__ == "ResidualSkill":
            self.env_kwargs["skill"] = skill

    def reset(self) -> None:
        pass

    def act(self, arrays: dict) -> Any:
        return self.actor.act(arrays["policy"])


def _load_rlpd(run, task_cfg, checkpoint=None):
    return _HiFunActor(run, task_cfg, checkpoint)


LOADERS: dict[str, Callable[..., Any]] = {"rsl-ppo": _load_rsl, "rsl-distill": _load_rsl,
                                          "sb3-ppo": _load_sb3_ppo, "fcn-q": _load_fcn_q,
                                          "rlpd": _load_rlpd}  # fmt: skip
"""Learner family → ``loader(run, task_cfg, checkpoint=None)`` returning an actor with
``task_config``, ``checkpoint_info``, ``num_actions``, ``obs_groups``, ``obs_dims``,
``reset()`` and ``act(dict of 1-D float32 arrays) -> array [A]``."""


def _learner_family(run) -> str:
    from dexrl import registry

    return run.meta.get("learner") or registry.get(run.task).learner


def load_folder(path: str | Path, name: str | None = None, checkpoint=None) -> PretrainedPolicy:
    """A :class:`PretrainedPolicy` from any run-like folder (a shipped one or a run folder)."""
    from dexrl.runs.lifecycle import Run

    run = Run.open(path)
    family = _learner_family(run)
    if family not in LOADERS:
        raise NotImplementedError(
            f"no pretrained loader for learner '{family}' (of '{path}'); loaders: "
            f"{', '.join(LOADERS)}"
        )
    actor = LOADERS[family](run, eval_task_config(run.cfg.task), checkpoint)
    return PretrainedPolicy(name or str(path), run, actor)


def load(name: str, root: str | Path | None = None) -> PretrainedPolicy:
    """The shipped policy ``name`` (:func:`names`), ready to act; unknown names raise KeyError."""
    return load_folder(folder(name, root), name)


__all__ = [
    "ROOT",
    "EVAL_FIELDS",
    "LOADERS",
    "PretrainedPolicy",
    "card",
    "check_name",
    "eval_task_config",
    "folder",
    "load",
    "load_folder",
    "names",
    "open_target",
]


PRETRAINED_PREFIX = "pretrained:"


def open_target(target):
    """A run folder, or a shipped policy ``pretrained:NAME`` (its outputs then go to
    ``runs/pretrained/NAME``): (run, folder for outputs). The verbs take either."""
    from dexrl.runs.lifecycle import Run

    t = str(target)
    if t.startswith(PRETRAINED_PREFIX):
        name = t[len(PRETRAINED_PREFIX) :]
        run = Run.open(folder(name))
        return run, Path("runs") / "pretrained" / name.replace("/", "-")
    run = Run.open(t)
    return run, run.dir
