"""The one task registry: name → scene and task, config and presets, Gymnasium id, learner.

Adding a task is one :class:`TaskEntry` here (see docs/architecture.md); the CLI, Gymnasium
registration (``import dexrl``), the run lifecycle and ``dexrl.pretrained`` all read it.
References are ``"module:attribute"`` strings, imported only when used, so that
``import dexrl`` stays light.
"""

from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class TaskEntry:
    name: str
    """CLI name (``dexrl train NAME``)."""
    env_id: str
    """Gymnasium id."""
    task: str
    """The task class (``module:Class``); its ``scene`` builds the MjSpec."""
    config: str
    """The task's config dataclass (``module:Class``)."""
    presets: str
    """``module:DICT`` of named task configs (``paper`` is the published setting)."""
    learner: str
    """Learner family (:data:`dexrl.learners.LEARNERS`) that trains it."""
    evaluation: str
    """Module with ``eval_main``, ``plot_main`` and ``play_main`` of the task (``dexrl.eval``)."""
    default_hand: str = "shadow-like"
    """Hand name, or ``module:function`` returning one."""
    description: str = ""
    batch: bool = True
    """A :class:`~dexrl.envs.core.BatchEnv` task (``task`` is its task class). False: ``task``
    is a Gymnasium env class of its own (one step is a whole scripted motion of one world,
    such as a grasp attempt), built by its learner; ``hands`` then lists its hands."""
    hands: str = ""
    """``module:ATTR``, the hand (gripper) names a non-batch task accepts."""
    learner_presets: str = ""
    """``module:DICT``, {learner family: {preset name: {field: value}}}: this task's changes to
    a learner's preset of that name (a learner's presets are shared by every task it trains;
    a task whose recipe needs, say, another network names the difference here)."""


TASKS: dict[str, TaskEntry] = {}


def register(entry: TaskEntry, *, overwrite: bool = False) -> None:
    if entry.name in TASKS and not overwrite:
        raise KeyError(f"task '{entry.name}' is registered already")
    TASKS[entry.name] = entry


register(
    TaskEntry(
        name="reorient",
        env_id="dexrl/Reorient-v0",
        task="dexrl.tasks.reorient:ReorientTask",
        config="dexrl.tasks.reorient:ReorientConfig",
        presets="dexrl.tasks.reorient:PRESETS",
        learner_presets="dexrl.tasks.reorient:LEARNER_PRESETS",
        learner="rsl-ppo",
        evaluation="dexrl.eval.reorient_cli",
        description="in-hand cube reorientation to SO(3) targets (docs/tasks/reorient.md)",
    )
)
register(
    TaskEntry(
        name="pen-spin",
        env_id="dexrl/PenSpin-v0",
        task="dexrl.tasks.pen_spin:PenSpinTask",
        config="dexrl.tasks.pen_spin:PenSpinConfig",
        presets="dexrl.tasks.pen_spin:PRESETS",
        learner="sb3-ppo",
        evaluation="dexrl.eval.pen_spin_cli",
        default_hand="dexrl.tasks.pen_spin:default_hand",
        description="Shadow Hand pen spinning with touch and phase rewards (docs/tasks/pen-spin.md)",
    )
)
register(
    TaskEntry(
        name="grasp",
        env_id="dexrl/Grasp-v0",
        task="dexrl.envs.grasp:GraspEnv",
        config="dexrl.envs.grasp:GraspConfig",
        presets="dexrl.envs.grasp:PRESETS",
        learner="fcn-q",
        evaluation="dexrl.eval.grasp_cli",
        default_hand="three-finger",
        description="UR5e grasping from height maps, three-finger hand or 2F-85 (docs/tasks/grasp.md)",
        batch=False,
        hands="dexrl.models.grasp_scene:GRIPPERS",
    )
)
register(
    TaskEntry(
        name="hifun",
        env_id="dexrl/HiFun-v0",
        task="dexrl.envs.hifun:HiFunEnv",
        config="dexrl.tasks.hifun:HiFunConfig",
        presets="dexrl.tasks.hifun:PRESETS",
        learner="rlpd",
        evaluation="dexrl.eval.hifun_cli",
        default_hand="sharpa_wave",
        description="FR3 + Sharpa Wave functional manipulation: residual hand skills coordinated by RLPD (docs/tasks/hifun.md)",
        batch=False,
        hands="dexrl.envs.hifun:HANDS",
    )
)
register(
    TaskEntry(
        name="rotate-z",
        env_id="dexrl/RotateZ-v0",
        task="dexrl.tasks.rotate_z:RotateZTask",
        config="dexrl.tasks.rotate_z:RotateZConfig",
        presets="dexrl.tasks.rotate_z:PRESETS",
        learner="rsl-ppo",
        evaluation="dexrl.eval.rotate_z_cli",
        description="continuous in-hand cube rotation about the palm normal (docs/tasks/rotate-z.md)",
    )
)
register(
    TaskEntry(
        name="visual-reorient",
        env_id="dexrl/VisualReorient-v0",
        task="dexrl.tasks.visual_reorient:VisualReorientTask",
        config="dexrl.tasks.visual_reorient:VisualReorientConfig",
        presets="dexrl.tasks.visual_reorient:PRESETS",
        learner="rsl-ppo",
        evaluation="dexrl.eval.visual_reorient_cli",
        default_hand="three-finger",
        description="Visual Dexterity: a downward-facing 3- or 4-finger hand reorients many objects (docs/tasks/visual-dexterity.md)",
    )
)


def names() -> list[str]:
    return list(TASKS)


def get(name: str) -> TaskEntry:
    """The entry of a task; unknown names raise, listing the valid ones."""
    if name not in TASKS:
        raise KeyError(f"unknown task '{name}'; valid tasks: {', '.join(TASKS)}")
    return TASKS[name]


def load(ref: str) -> Any:
    """Import ``module:attribute``."""
    module, _, attr = ref.partition(":")
    obj = importlib.import_module(module)
    return getattr(obj, attr) if attr else obj


def presets(name: str) -> dict[str, Any]:
    return load(get(name).presets)


def preset(name: str, preset_name: str) -> Any:
    """A task's named config; unknown names raise, listing the valid ones."""
    p = presets(name)
    if preset_name not in p:
        raise KeyError(f"unknown preset '{preset_name}' of {name}; valid presets: {', '.join(p)}")
    return p[preset_name]


def learner_preset_changes(name: str, family: str, preset_name: str) -> dict[str, Any]:
    """Task ``name``'s changes to learner ``family``'s preset ``preset_name`` ({} if none)."""
    ref = get(name).learner_presets
    return dict(load(ref).get(family, {}).get(preset_name, {})) if ref else {}


def default_hand(name: str) -> str:
    h = get(name).default_hand
    return load(h)() if ":" in h else h


def check_hand(name: str, hand: str) -> None:
    """Refuse a hand task ``name`` cannot use (naming the valid ones) before any work."""
    entry = get(name)
    if entry.batch:
        from dexrl.models import hands

        hands.get(hand)
        return
    valid = list(load(entry.hands))
    if hand not in valid:
        raise KeyError(f"unknown hand '{hand}' for task '{name}'; valid: {', '.join(valid)}")


def make_env(
    name: str,
    num_envs: int = 1,
    hand: str | None = None,
    cfg: Any = None,
    *,
    preset_name: str = "paper",
    seed: int = 0,
    nthread: int = 0,
    backend: str = "cpu",
    device: str = "cpu",
    **overrides: Any,
):
    """The :class:`~dexrl.envs.core.BatchEnv` of task ``name``: ``cfg`` (default: the preset)
    with keyword ``overrides`` by field path or unique suffix (``weights__dist=0`` or
    ``control_hz=20``); unknown keys and hands are refused, listing the valid ones."""
    from dexrl import config as config_mod
    from dexrl.envs.core import BatchEnv
    from dexrl.models import hands

    entry = get(name)
    if not entry.batch:
        raise TypeError(f"task '{name}' is not a batched task: make it with "
                        f"gymnasium.make('{entry.env_id}', ...)")  # fmt: skip
    cfg = preset(name, preset_name) if cfg is None else cfg
    try:
        cfg = config_mod.override(cfg, **overrides)
    except config_mod.ConfigError as e:
        raise TypeError(str(e)) from e
    spec = hands.get(hand or default_hand(name))
    return BatchEnv(
        load(entry.task), spec, cfg, num_envs, seed=seed, nthread=nthread, backend=backend,
        device=device,
    )  # fmt: skip


def _gym_env(name: str, hand: str | None = None, render_mode: str | None = None, **kw):
    from dexrl.envs.adapters import GymEnv

    return GymEnv(lambda n: make_env(name, n, hand, **kw), render_mode=render_mode)


def _gym_vector_env(name: str, num_envs: int = 16, hand: str | None = None, **kw):
    from dexrl.envs.adapters import GymVectorEnv

    return GymVectorEnv(lambda n: make_env(name, n, hand, **kw), num_envs)


def register_gym() -> None:
    """Register every task's Gymnasium id (idempotent; ``import dexrl`` calls it)."""
    import gymnasium as gym

    for entry in TASKS.values():
        if not entry.batch and entry.env_id not in gym.registry:
            gym.register(id=entry.env_id, entry_point=entry.task)
    for entry in TASKS.values():
        if entry.batch and entry.env_id not in gym.registry:
            gym.register(
                id=entry.env_id,
                entry_point=functools.partial(_gym_env, entry.name),
                vector_entry_point=functools.partial(_gym_vector_env, entry.name),
                max_episode_steps=None,  # every task truncates itself
            )
