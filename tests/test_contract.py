"""The system contract, for every registered task: one smoke test each (shapes, no NaN,
determinism by seed, the env contract), and the config resolver's rules."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import torch

import dexrl  # noqa: F401  (registers the Gymnasium ids)
from dexrl import config as config_mod
from dexrl import registry
from dexrl.envs.core import END_REASONS, EndReason

HAND = "shadow-like"  # every task runs on the procedural Shadow geometry, except
TASK_HANDS = {"visual-reorient": "three-finger"}  # the D'Claw-like hands of Visual Dexterity
BATCH_TASKS = [n for n in registry.names() if registry.get(n).batch]


def _hand(task: str) -> str:
    return TASK_HANDS.get(task, HAND)


def _roll(task: str, seed: int, steps: int = 6, n: int = 3):
    env = registry.make_env(task, n, _hand(task), seed=seed, nthread=1)
    g = torch.Generator().manual_seed(7)
    out = []
    for _ in range(steps):
        a = torch.rand((n, env.num_actions), generator=g) * 2 - 1
        obs, reward, terminated, truncated, extras = env.step(a)
        out.append((obs, reward, terminated, truncated, extras))
    env.close()
    return env, out


@pytest.mark.parametrize("task", BATCH_TASKS)
def test_every_task_keeps_the_contract(task):
    env, out = _roll(task, seed=3)
    weights = env.task.weights
    for obs, reward, terminated, truncated, extras in out:
        assert {"policy", "critic"} <= set(obs)
        assert all(v.shape[0] == 3 and torch.isfinite(v).all() for v in obs.values())
        assert reward.shape == (3,) and torch.isfinite(reward).all()
        assert terminated.dtype == torch.bool and truncated.dtype == torch.bool
        assert not (terminated & truncated).any()
        assert torch.equal(extras["time_outs"], truncated)
        # the reward is the sum of the weighted terms, each named in the weights and logged
        terms = extras["reward_terms"]
        assert set(terms) == set(weights)
        assert torch.allclose(torch.stack(list(terms.values())).sum(0), reward, atol=1e-5)
        assert {f"reward/{k}" for k in terms} <= set(extras["log"])
        assert {f"metrics/{k}" for k in extras["metrics"]} <= set(extras["log"])
        assert all(v.ndim == 0 for v in extras["log"].values())  # no per-step host sync
        assert extras["end_reason"].dtype == torch.int8
        assert int(extras["end_reason"].max()) < len(END_REASONS)
        done = terminated | truncated
        if done.any():
            assert torch.equal(extras["final_mask"], done)
            assert (extras["end_reason"][done] != EndReason.RUNNING).all()
    # same seed, same trajectory; another seed, another one
    _, again = _roll(task, seed=3)
    _, other = _roll(task, seed=4)
    assert all(torch.equal(a[1], b[1]) for a, b in zip(out, again))
    assert not all(torch.equal(a[0]["critic"], b[0]["critic"]) for a, b in zip(out, other))


@pytest.mark.parametrize("task", BATCH_TASKS)
def test_every_task_has_gymnasium_env_and_vector_env(task):
    from gymnasium.utils.env_checker import check_env

    entry = registry.get(task)
    env = gym.make(entry.env_id, hand=_hand(task))
    check_env(env.unwrapped, skip_render_check=True)
    env.close()
    venv = gym.make_vec(entry.env_id, num_envs=4, vectorization_mode="vector_entry_point",
                        hand=_hand(task))  # fmt: skip
    obs, _ = venv.reset(seed=0)
    obs, reward, terminated, truncated, info = venv.step(venv.action_space.sample())
    assert obs["policy"].shape[0] == 4 and reward.shape == (4,) and "end_reason" in info
    venv.close()


def test_non_batched_tasks_are_refused_by_make_env_and_check_their_hands():
    non_batch = [n for n in registry.names() if not registry.get(n).batch]
    assert "grasp" in non_batch
    with pytest.raises(TypeError, match=r"gymnasium.make\('dexrl/Grasp-v0'"):
        registry.make_env("grasp", 1)
    registry.check_hand("grasp", "two-finger")
    with pytest.raises(KeyError, match="unknown hand 'shadow-like' for task 'grasp'; valid: three"):
        registry.check_hand("grasp", "shadow-like")
    assert "dexrl/Grasp-v0" in gym.registry


def test_registry_refuses_unknown_names():
    with pytest.raises(KeyError, match="valid tasks: reorient"):
        registry.get("juggling")
    with pytest.raises(KeyError, match="valid presets"):
        registry.preset("reorient", "gpu")
    with pytest.raises(TypeError, match="unknown --set key"):
        registry.make_env("reorient", 1, HAND, no_such_setting=1)


@dataclasses.dataclass(frozen=True)
class _Inner:
    rate: float = 1.0
    sizes: tuple[int, ...] = (8,)


@dataclasses.dataclass(frozen=True)
class _Outer:
    inner: _Inner = dataclasses.field(default_factory=_Inner)
    weights: dict[str, float] = dataclasses.field(default_factory=lambda: {"a": 1.0, "b": 2.0})
    rate: float = 3.0
    name: str | None = None
    flag: bool = False


def test_config_resolver():
    cfg = config_mod.apply_sets(
        _Outer(), ["inner.rate=0.5", "sizes=4,2", "weights.b=0", "flag=yes", "name=none"]
    )
    assert cfg.inner.rate == 0.5 and cfg.inner.sizes == (4, 2) and cfg.rate == 3.0
    assert cfg.weights == {"a": 1.0, "b": 0.0} and cfg.flag is True and cfg.name is None
    with pytest.raises(config_mod.ConfigError, match="unknown --set key 'xrate'; valid keys"):
        config_mod.apply_sets(_Outer(), ["xrate=1"])
    with pytest.raises(config_mod.ConfigError, match="bad value for inner.rate"):
        config_mod.apply_sets(_Outer(), ["inner.rate=fast"])
    with pytest.raises(config_mod.ConfigError, match="key=value"):
        config_mod.apply_sets(_Outer(), ["rate"])
    # a resolved config round-trips through JSON-ready dicts
    assert config_mod.from_dict(_Outer, config_mod.to_dict(cfg)) == cfg
    with pytest.raises(config_mod.ConfigError, match="no field"):
        config_mod.from_dict(_Outer, {"nope": 1})


def test_config_resolver_ambiguity():
    # "rate" is a full path (the outer field) and wins; a suffix matching two paths is refused
    assert config_mod.resolve_key(_Outer(), "rate") == "rate"

    @dataclasses.dataclass(frozen=True)
    class Two:
        x: _Inner = dataclasses.field(default_factory=_Inner)
        y: _Inner = dataclasses.field(default_factory=_Inner)

    with pytest.raises(config_mod.ConfigError, match="ambiguous: x.rate, y.rate"):
        config_mod.apply_sets(Two(), ["rate=2"])
    assert config_mod.apply_sets(Two(), ["y.rate=2"]).y.rate == 2.0


def test_config_settings_that_depend_on_each_other_come_in_any_order():
    """Every ``--set`` is applied before any check: a setting whose check needs another
    (``depth_fit`` needs ``obs=depth-points`` and ``depth_segment``) may come first; a key
    given twice keeps its last value; a bad combination is still refused, naming the items."""
    from dexrl.tasks.visual_reorient import VisualReorientConfig

    sets = ["depth_fit=true", "depth_segment=true", "obs=depth-points"]
    cfg = config_mod.apply_sets(VisualReorientConfig(), sets)
    assert cfg.depth_fit and cfg.depth_segment and cfg.obs == "depth-points"
    # keyword overrides (``registry.make_env``'s) go the same way
    kw = config_mod.override(VisualReorientConfig(), depth_fit=True, depth_segment=True,
                             obs="depth-points")  # fmt: skip
    assert kw == cfg
    assert config_mod.apply_sets(cfg, ["depth_points=64", "depth_points=96"]).depth_points == 96
    with pytest.raises(config_mod.ConfigError, match=r"bad --set depth_fit=true: .*needs"):
        config_mod.apply_sets(VisualReorientConfig(), ["depth_fit=true"])
    cfg = config_mod.apply_sets(_Outer(), ["weights.a=0", "inner.rate=2", "weights.b=5"])
    assert cfg.weights == {"a": 0.0, "b": 5.0} and cfg.inner.rate == 2.0


def test_gymnasium_reset_seed_repeats_the_first_observation():
    env = gym.make("dexrl/RotateZ-v0", hand=HAND)
    o1, _ = env.reset(seed=11)
    o2, _ = env.reset(seed=11)
    np.testing.assert_array_equal(o1["critic"], o2["critic"])
