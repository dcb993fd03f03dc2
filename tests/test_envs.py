import gymnasium as gym
import numpy as np
import pytest
import torch

import dexrl  # noqa: F401  (registers the envs)
from dexrl.envs.core import EndReason
from dexrl.envs.reorient import ReorientVecEnv
from dexrl.models import menagerie

HANDS = ["shadow-like", "bice-like", "svh-like"]
needs_menagerie = pytest.mark.skipif(
    not menagerie.available("shadow_hand"),
    reason="Menagerie shadow_hand not found: set MENAGERIE_ROOT to a Menagerie checkout",
)


def _rollout(hand, steps=20, nthread=1, seed=0, n=3):
    env = ReorientVecEnv(n, hand, seed=seed, nthread=nthread)
    g = torch.Generator().manual_seed(123)
    obs_seq, rew_seq = [], []
    for _ in range(steps):
        a = torch.rand((n, env.num_actions), generator=g) * 2 - 1
        obs, r, d, ex = env.step(a)
        obs_seq.append(obs["critic"].clone())
        rew_seq.append(r.clone())
    return env, torch.stack(obs_seq), torch.stack(rew_seq)


@pytest.mark.parametrize("hand", HANDS + [pytest.param("shadow_hand", marks=needs_menagerie)])
def test_smoke_shapes_finite_deterministic(hand):
    env, obs, rew = _rollout(hand)
    assert obs.shape[:2] == (20, 3) and rew.shape == (20, 3)
    assert torch.isfinite(obs).all() and torch.isfinite(rew).all()
    o = env.get_observations()
    assert o["policy"].shape[1] < o["critic"].shape[1]
    # same seed, same trajectory, whatever the thread count
    _, obs2, rew2 = _rollout(hand, nthread=2)
    assert torch.equal(obs, obs2) and torch.equal(rew, rew2)
    _, obs3, _ = _rollout(hand, seed=1)
    assert not torch.equal(obs, obs3)


def test_autoreset_only_ended_rows():
    env = ReorientVecEnv(4, "shadow-like", seed=0, nthread=1)
    env.task.episode_steps[:] = 0
    env.step(torch.zeros(4, env.num_actions))
    # force a drop in world 2 only
    o = env.task.obj_qadr
    env.sim.qpos[2, o + 2] = -1.0
    env.sim.forward(torch.tensor([2]))
    _, _, done, ex = env.step(torch.zeros(4, env.num_actions))
    assert done.tolist() == [False, False, True, False]
    assert ex["end_reason"][2] == EndReason.DROP and ex["terminated"][2]
    assert not ex["time_outs"][2]
    assert env.task.episode_steps.tolist() == [2, 2, 0, 2]
    assert ex["final_obs"]["critic"].shape == (4, env.get_observations()["critic"].shape[1])


def test_unstable_world_is_reset_and_counted():
    env = ReorientVecEnv(3, "shadow-like", seed=0, nthread=1)
    env.sim.qvel[1, :] = float("nan")
    obs, r, done, ex = env.step(torch.zeros(3, env.num_actions))
    assert env.unstable_resets == 1 and done[1] and ex["time_outs"][1]
    assert torch.isfinite(obs["critic"]).all() and torch.isfinite(r).all()
    assert torch.isfinite(env.sim.qvel).all()


@pytest.mark.parametrize(
    "kwargs,err,match",
    [
        (dict(num_envs=0), ValueError, "num_envs must be an integer >= 1"),
        (dict(num_envs=2, hand="nope"), KeyError, "valid hands"),
    ],
)
def test_bad_construction(kwargs, err, match):
    with pytest.raises(err, match=match):
        ReorientVecEnv(**kwargs)


def test_bad_actions():
    env = ReorientVecEnv(2, "svh-like", seed=0, nthread=1)
    with pytest.raises(ValueError, match=r"shape \(2, 9\)"):
        env.step(torch.zeros(2, 5))
    a = torch.zeros(2, 9)
    a[1, 3] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        env.step(a)


def test_gymnasium_single_env_checkers():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("dexrl/Reorient-v0", hand="svh-like")
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=False)
    assert env.unwrapped.model.nu == 9
    assert env.unwrapped.data.qpos.shape == (env.unwrapped.model.nq,)
    obs, info = env.reset(seed=5)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    for k in (
        "reward/dist",
        "reward/rot",
        "reward/success",
        "reward/drop",
        "reward/timeout",
        "angle_to_target",
        "object_pos",
        "object_quat",
        "target_pos",
        "target_quat",
        "consecutive_successes",
        "end_reason",
    ):
        assert k in info, k
    total = sum(info[f"reward/{k}"] for k in ("dist", "rot", "success", "drop", "timeout"))
    assert r == pytest.approx(total, rel=1e-5)


def test_gymnasium_data_is_live():
    # as in Gymnasium's MuJoCo envs: a reference held before step sees the new state
    env = gym.make("dexrl/Reorient-v0", hand="shadow-like")
    env.reset(seed=1)
    data = env.unwrapped.data
    before = data.qpos.copy()
    env.step(env.action_space.sample())
    assert env.unwrapped.data is data and not np.array_equal(before, data.qpos)
    sim = env.unwrapped.batch_env.sim
    np.testing.assert_array_equal(data.qpos, sim.qpos[0].numpy())


def test_gymnasium_episode_end_reason():
    env = gym.make("dexrl/Reorient-v0", hand="shadow-like", steps_per_target=2)
    env.reset(seed=0)
    reasons = []
    for _ in range(2):
        *_, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
        reasons.append(info["end_reason"])
    assert term and reasons[-1] in ("timeout", "drop")


def test_gymnasium_reset_seed_is_deterministic():
    env = gym.make("dexrl/Reorient-v0", hand="bice-like")
    o1, _ = env.reset(seed=7)
    o2, _ = env.reset(seed=7)
    np.testing.assert_array_equal(o1["critic"], o2["critic"])


def test_make_vec():
    venv = gym.make_vec(
        "dexrl/Reorient-v0",
        num_envs=5,
        vectorization_mode="vector_entry_point",
        hand="bice-like",
        steps_per_target=3,
    )
    obs, info = venv.reset(seed=0)
    assert obs["policy"].shape == (5, venv.single_observation_space["policy"].shape[0])
    for _ in range(3):
        obs, r, term, trunc, info = venv.step(venv.action_space.sample())
    assert r.shape == (5,) and term.any()
    assert "final_obs" in info and info["_final_obs"].any()
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec("dexrl/Reorient-v0", num_envs=0, vectorization_mode="vector_entry_point")


def test_render_rgb_array():
    env = gym.make("dexrl/Reorient-v0", hand="svh-like", render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (480, 640, 3) and img.std() > 1


def test_sim_views_are_zero_copy():
    env = ReorientVecEnv(2, "shadow-like", seed=0, nthread=1)
    b = env.sim.batch
    for name in ("qpos", "qvel", "site_xpos", "xpos", "sensordata"):
        assert getattr(env.sim, name).data_ptr() == b.bind(name).ctypes.data, name
    # per-finger contact forces: one touch sensor per fingertip
    assert env.sim.sensordata.shape == (2, 5)
