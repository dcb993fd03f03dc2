"""dexrl/RotateZ-v0: smoke, the reward maths by hand, ends, Gymnasium, the CLI end to end."""

import json
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import dexrl  # noqa: F401  (registers the Gymnasium ids)
from dexrl import registry
from dexrl.envs.core import EndReason
from dexrl.tasks.rotate_z import PRESETS, RotateZConfig, yaw_step, yaw_tilt_quat
from dexrl.tasks.rotations import quat_mul, quat_rotate


def _env(n=4, hand="shadow-like", preset="cpu", seed=0, nthread=1, **kw):
    return registry.make_env("rotate-z", n, hand, preset_name=preset, seed=seed,
                             nthread=nthread, **kw)  # fmt: skip


def _yaw(angle, n=4):
    z = torch.zeros(n)
    a = torch.full((n,), float(angle))
    return yaw_tilt_quat(a, z, z)


def _rollout(hand, seed=0, nthread=1, steps=15, n=3):
    env = _env(n, hand, seed=seed, nthread=nthread)
    g = torch.Generator().manual_seed(7)
    obs_seq, rew_seq = [], []
    for _ in range(steps):
        obs, r, _, _, _ = env.step(torch.rand((n, env.num_actions), generator=g) * 2 - 1)
        obs_seq.append(obs["critic"].clone())
        rew_seq.append(r.clone())
    return env, torch.stack(obs_seq), torch.stack(rew_seq)


@pytest.mark.parametrize("hand", ["shadow-like", "svh-like"])
def test_smoke_shapes_finite_deterministic(hand):
    env, obs, rew = _rollout(hand)
    o = env.get_observations()
    assert obs.shape[:2] == (15, 3) and rew.shape == (15, 3)
    assert o["policy"].shape[0] == 3 and o["policy"].shape[1] < o["critic"].shape[1]
    assert torch.isfinite(obs).all() and torch.isfinite(rew).all()
    assert set(env.task.weights) == {"rotate", "linvel", "drift", "wobble", "action", "drop"}
    _, obs2, rew2 = _rollout(hand, nthread=2)  # same seed, any thread count
    assert torch.equal(obs, obs2) and torch.equal(rew, rew2)
    _, obs3, _ = _rollout(hand, seed=1)
    assert not torch.equal(obs, obs3)


def test_presets_and_config_checks():
    paper, cpu = PRESETS["paper"], PRESETS["cpu"]
    assert (paper.scene.control_hz, paper.scene.substeps, paper.action_mode) == (
        30.0,
        8,
        "absolute",
    )
    assert (cpu.scene.control_hz, cpu.scene.substeps, cpu.action_mode) == (20.0, 5, "relative")
    assert cpu.relative_step == pytest.approx(1 / 24)
    assert paper.reset_posture == cpu.reset_posture == "grasp"
    assert paper.max_episode_steps == cpu.max_episode_steps == 400 and paper.omega_max == 1.0
    with pytest.raises(ValueError, match="exactly the terms"):
        RotateZConfig(weights={"rotate": 1.0})
    with pytest.raises(ValueError, match="omega_max"):
        RotateZConfig(omega_max=0.0)
    env = _env(1)
    assert env.control_dt == pytest.approx(0.05) and env.max_episode_length == 400


def test_reset_yaw_tilt_and_marker_hidden():
    env = _env(64, preset="paper")
    st = env.task.read(env.sim)
    up = quat_rotate(st.obj_quat, torch.tensor([0.0, 0.0, 1.0]).expand(64, 3))
    tilt = torch.acos(up[:, 2].clamp(-1, 1))
    assert (tilt <= env.task.cfg.max_tilt + 1e-4).all() and tilt.max() > 0.02
    yaw = 2 * torch.atan2(st.obj_quat[:, 3], st.obj_quat[:, 0])
    assert yaw.std() > 1.0  # spread over the circle, not one orientation
    assert torch.equal(env.task.rotation, torch.zeros(64))
    assert torch.allclose(env.task.start_xyz, st.obj_pos, atol=1e-5)
    target = env.model.body("target").id
    geoms = np.nonzero(env.model.geom_bodyid == target)[0]
    assert (env.model.geom_rgba[geoms, 3] == 0).all()


def test_rotate_is_clipped_world_omega_z_and_other_terms_by_hand():
    env = _env(4)
    task = env.task
    st = task.read(env.sim)
    st.obj_quat = _yaw(0.3)
    st.obj_angvel = torch.tensor([[0, 0, 0.5], [0, 0, 3.0], [0, 0, -2.0], [0.3, -0.4, 0.7]])
    st.obj_linvel = torch.tensor([[0.0, 0, 0], [0.3, 0.4, 0], [0, 0, 0], [0, 0, 0]])
    st.obj_pos = task.start_xyz + torch.tensor(
        [[0.0, 0, 0], [0.01, 0, 0], [0.03, 0.04, 0], [0, 0, -0.11]]
    )
    task.last_action = torch.zeros(4, task.num_actions)
    task.last_action[1, :2] = torch.tensor([0.5, -1.0])
    t = task.reward_terms(st)
    # a yaw about z leaves ω_z of a body-frame angular velocity unchanged
    assert t["rotate"].tolist() == pytest.approx([0.5, 1.0, -1.0, 0.7])
    assert t["wobble"].tolist() == pytest.approx([0, 0, 0, -0.5], abs=1e-6)
    assert t["linvel"].tolist() == pytest.approx([0, -0.5, 0, 0], abs=1e-6)
    assert t["drift"].tolist() == pytest.approx([0, 0, -0.03, -0.09], abs=1e-6)
    assert t["action"].tolist() == pytest.approx([0, -1.25, 0, 0])
    assert t["drop"].tolist() == [0, 0, 0, -1]
    # tilted 90° about x: the body's y axis points along world z, so body ω_y is world ω_z
    a = math.pi / 2
    st.obj_quat = torch.tensor([math.cos(a / 2), math.sin(a / 2), 0, 0]).expand(4, 4).clone()
    st.obj_angvel = torch.tensor([[0, 0.8, 0], [0, 0, 0.8], [0, 5.0, 0], [0, -0.2, 0]])
    t = task.reward_terms(st)
    assert t["rotate"].tolist() == pytest.approx([0.8, 0, 1.0, -0.2], abs=1e-6)
    assert t["wobble"].tolist() == pytest.approx([0, -0.8, 0, 0], abs=1e-6)


def test_rotation_accumulates_across_the_pi_wrap():
    assert yaw_step(_yaw(-3.0, 1), _yaw(3.0, 1)).item() == pytest.approx(2 * math.pi - 6.0)
    assert yaw_step(_yaw(3.0, 1), _yaw(-3.0, 1)).item() == pytest.approx(6.0 - 2 * math.pi)
    # a turn about world z of a tilted cube counts in full
    z = torch.zeros(1)
    tilt = yaw_tilt_quat(z, z + 0.2, z + 1.0)
    assert yaw_step(quat_mul(_yaw(0.4, 1), tilt), tilt).item() == pytest.approx(0.4, abs=1e-5)
    env = _env(4)
    task = env.task
    st = task.read(env.sim)
    task.prev_quat = _yaw(2.8)
    task.rotation[:] = 0
    for yaw in (3.1, -3.0, -2.5):  # +0.3, +(2π − 6.1), +0.5: through ±π without a jump
        st.obj_quat = _yaw(yaw)
        res = task.evaluate(st, env.generator)
    expect = 0.3 + (2 * math.pi - 6.1) + 0.5
    assert res.metrics["rotation"].tolist() == pytest.approx([expect] * 4, abs=1e-5)
    assert task.info(st)["rotation"].tolist() == pytest.approx([expect] * 4, abs=1e-5)


def test_rotation_matches_integrated_omega_z():
    # sampled every physics step (240 Hz × 1), Σ ω_z·dt of the world-frame ω is the rotation
    env = _env(2, preset="paper", control_hz=240.0, substeps=1)
    g = torch.Generator().manual_seed(3)
    integral = torch.zeros(2)
    for t in range(120):
        if t % 8 == 0:
            a = torch.rand((2, env.num_actions), generator=g) * 2 - 1
        _, _, done, _, ex = env.step(a)
        assert not done.any()
        integral += ex["metrics"]["angvel_z"] * env.control_dt
    rot = ex["metrics"]["rotation"]
    assert rot.abs().min() > 0.02
    assert torch.allclose(rot, integral, atol=1e-3)


def test_finite_difference_omega():
    env = _env(3, omega_source="finite_difference")  # cpu: Δt = 0.05 s
    task = env.task
    st = task.read(env.sim)
    st.obj_angvel = torch.zeros(3, 3)  # ignored by this source
    task.prev_quat = _yaw(3.13, 3)
    st.obj_quat = torch.cat((_yaw(-3.13, 1), _yaw(3.03, 1), _yaw(-2.0, 1)))
    expect = [(2 * math.pi - 6.26) / 0.05, -1.0, 1.0]  # 0.46 rad/s across ±π; −2; clipped
    assert task.reward_terms(st)["rotate"].tolist() == pytest.approx(expect, abs=1e-3)


def test_drop_terminates_and_time_limit_truncates():
    env = _env(4)
    env.step(torch.zeros(4, env.num_actions))
    o = env.task.obj_qadr
    env.sim.qpos[2, o + 2] = -1.0  # world 2 falls
    env.sim.forward(torch.tensor([2]))
    env.task.episode_steps[3] = 399  # world 3 reaches the limit this step
    _, _, term, trunc, ex = env.step(torch.zeros(4, env.num_actions))
    assert term.tolist() == [False, False, True, False]
    assert trunc.tolist() == [False, False, False, True]
    assert ex["end_reason"][2] == EndReason.DROP and ex["end_reason"][3] == EndReason.TIME_LIMIT
    assert ex["reward_terms"]["drop"][2] == pytest.approx(-50.0)
    assert env.task.episode_steps.tolist() == [2, 2, 0, 0]
    assert ex["final_metrics"]["episode_steps"].tolist() == [2, 2, 2, 400]
    assert env.task.rotation[2:].tolist() == [0.0, 0.0]
    env.task.desynchronise(env.generator)
    assert env.task.episode_steps.max() < 400 and len(set(env.task.episode_steps.tolist())) > 1


def test_gymnasium_check_env_and_make_vec():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("dexrl/RotateZ-v0", hand="bice-like")
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=3)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    for k in ("object_pos", "object_quat", "rotation", "angvel_z", "reward/rotate"):
        assert k in info
    assert info["object_quat"].shape == (4,)
    venv = gym.make_vec("dexrl/RotateZ-v0", num_envs=4, vectorization_mode="vector_entry_point",
                        hand="bice-like", max_episode_steps=2)  # fmt: skip
    obs, info = venv.reset(seed=0)
    assert obs["policy"].shape == (4, venv.single_observation_space["policy"].shape[0])
    for _ in range(2):
        obs, r, term, trunc, info = venv.step(venv.action_space.sample())
    assert r.shape == (4,) and trunc.all() and info["_final_obs"].all()


def test_cli_train_eval_plot_play(tmp_path, capsys):
    from dexrl.cli import main

    rc = main(["train", "rotate-z", "--run-dir", str(tmp_path), "--name", "t", "--iterations",
               "2", "--quiet", "--threads", "1", "--set", "num_envs=4", "--set",
               "num_steps_per_env=6", "--set", "rnn_hidden_dim=8", "--set",
               "actor_hidden_dims=(16,)", "--set", "critic_hidden_dims=(16,)", "--set",
               "num_mini_batches=2", "--set", "num_learning_epochs=1",
               "--set", "max_episode_steps=8"])  # fmt: skip
    assert rc == 0
    run = tmp_path / "rotate-z" / "t"
    meta = json.loads((run / "run.json").read_text())
    assert meta["preset"] == "cpu" and meta["learner"] == "rsl-ppo"
    ev = ["--episodes", "2", "--seeds", "42", "--num-envs", "2", "--threads", "1"]
    for pol in ("trained", "zero"):
        assert main(["eval", str(run), *ev, "--policy", pol]) == 0
        res = json.loads((run / "eval" / f"{pol}.json").read_text())["all"]
        assert res["episodes"] == 2 and res["episode_steps"] <= 8
        assert math.isfinite(res["rotation"]) and math.isfinite(res["angvel_z"])
        assert (run / "eval" / f"{pol}.csv").is_file() and (run / "eval" / f"{pol}.md").is_file()
    assert main(["eval", str(run), "--seeds", "x"]) == 2
    assert main(["plot", str(run)]) == 0
    assert (run / "plots" / "curve_final_rotation.png").is_file()
    assert not (run / "plots" / "curve_targets_reached.png").exists()
    out = tmp_path / "p.gif"
    assert main(["play", str(run), "--steps", "3", "--width", "64", "--height", "48",
                 "--out", str(out)]) == 0  # fmt: skip
    assert out.is_file()
    assert "rotation" in capsys.readouterr().out
