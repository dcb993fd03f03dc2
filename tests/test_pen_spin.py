"""Pen spinning (SPEC.md §4): env checkers, touch sensors, reward terms, gait, CLI end to end."""

from __future__ import annotations

import json
import warnings

import mujoco
import numpy as np
import pytest

from dexrl.envs import pen_spin as envs
from dexrl.eval import pen_spin as ev
from dexrl.tasks import pen_spin as task


def _menagerie() -> bool:
    from dexrl.models import menagerie

    return menagerie.available("shadow_hand")


HANDS = [
    "shadow-like",
    pytest.param(
        "shadow_hand",
        marks=pytest.mark.skipif(
            not _menagerie(), reason="Menagerie shadow_hand not available (set MENAGERIE_ROOT)"
        ),
    ),
]


@pytest.fixture(scope="module")
def env():
    e = envs.PenSpinEnv(hand="shadow-like")
    yield e
    e.close()


@pytest.mark.parametrize("hand", HANDS)
def test_env_checkers(hand):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    e = envs.PenSpinEnv(hand=hand)
    assert e.observation_space.shape == (len(e.hand.joints) + 4 + 8,)
    assert e.action_space.shape == (7,)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check(e, skip_render_check=True)
        sb3_check(e, warn=False)
    assert envs.PenSpinEnv(hand=hand, touch=False).observation_space.shape == (
        len(e.hand.joints) + 4,
    )


def test_registration_and_render():
    import gymnasium as gym

    envs.register_pen_spin()
    envs.register_pen_spin()  # idempotent
    e = gym.make(envs.ENV_ID, hand="shadow-like", render_mode="rgb_array")
    e.reset(seed=0)
    assert isinstance(e.unwrapped.model, mujoco.MjModel)
    assert isinstance(e.unwrapped.data, mujoco.MjData)
    try:
        img = e.render()
    except Exception as exc:  # no GL context on this machine
        pytest.skip(f"offscreen rendering unavailable: {exc}")
    assert img.shape == (480, 640, 3) and img.std() > 0
    e.close()


def test_unknown_actuators_refused():
    with pytest.raises(ValueError, match=r"unknown actuator\(s\) \['A_NOPE'\].*A_FFJ3"):
        envs.PenSpinEnv(hand="shadow-like", actuators=["A_FFJ3", "A_NOPE"])
    e = envs.PenSpinEnv(hand="shadow-like", actuators=["A_FFJ3", "A_MFJ3"])
    assert e.action_space.shape == (2,)


def test_touch_reads_nonzero_exactly_when_fingertip_presses(env):
    """A scripted contact: the flat hand, the pen's end third pressed 1 mm into the index tip."""
    m, d = env.model, env.data
    env.reset(seed=0)
    d.qpos[env._qpos_adr] = 0.0  # flat hand: fingertip capsules' tops at z = −3.5 mm
    mujoco.mj_forward(m, d)
    tip = d.site_xpos[m.site(env.hand.fingertips["index"]).id].copy()
    qa, da = env._pen_qadr, env._pen_dadr
    r = env.cfg.scene.pen_radius
    # the pen reaches from just over the index towards the thumb side: only the index under it
    centre = np.array([tip[0] + 0.055, tip[1], -0.0035 + r - 0.001])
    names = task.TOUCH_NAMES
    for lift, expect in ((0.0, True), (0.05, False)):
        d.qpos[qa : qa + 3] = centre + np.array([0, 0, lift])
        d.qvel[da : da + 6] = 0
        mujoco.mj_forward(m, d)
        t = env.touch_values()
        assert (t[names.index("touch_index")] > 0) == expect, t
        assert (t[names.index("touch_pen_end")] > 0) == expect, t
        for other in ("touch_thumb", "touch_middle", "touch_ring", "touch_little"):
            assert t[names.index(other)] == 0, (other, t)
        for other in ("touch_pen_start", "touch_pen_middle"):
            assert t[names.index(other)] == 0, (other, t)
        assert env.contact_matrix()[task.FINGERS.index("index"), 2] == expect
        assert env.contact_matrix().sum() == int(expect)


def test_axis_rotation_step():
    q0 = np.array([[np.sqrt(0.5), 0, np.sqrt(0.5), 0]])  # the pen's start orientation
    for angle in (0.3, -1.0, 2.5):
        twist = np.array([[np.cos(angle / 2), 0, 0, np.sin(angle / 2)]])  # about body z
        q1 = task.quat_mul(q0, twist)
        assert task.axis_rotation_step(q0, q1)[0] == pytest.approx(angle)
    # a swing (about body x) is no rotation about the axis
    swing = np.array([[np.cos(0.2), np.sin(0.2), 0, 0]])
    assert task.axis_rotation_step(q0, task.quat_mul(q0, swing))[0] == pytest.approx(0.0)
    np.testing.assert_allclose(task.pen_axis(q0)[0], [1, 0, 0], atol=1e-12)


def test_reward_terms_hand_computed():
    cfg = task.PenSpinConfig()
    dt = 0.02
    d_theta = np.array([0.02, -0.01])  # ω = 1 rad/s (the target speed), then −0.5 rad/s
    pen_pos = np.array([[0.0, 0.07, 0.0], [0.08, 0.06, -0.05]])  # 7 cm; 10 cm and dropped
    contacts = np.zeros((2, 5, 3), bool)
    contacts[0, task.FINGERS.index("thumb"), task.PEN_SITES.index("start")] = True
    contacts[0, task.FINGERS.index("thumb"), task.PEN_SITES.index("middle")] = True
    contacts[1, task.FINGERS.index("index"), task.PEN_SITES.index("end")] = True  # not expected
    phase = np.array([1, 0])  # thumb phase, index phase
    paid = np.zeros((2, 5), bool)
    rotation = np.array([3.0, 0.5])
    t = task.reward_terms(d_theta, dt, pen_pos, contacts, phase, paid, rotation, cfg)
    assert set(t) == set(task.REWARD_TERMS)
    np.testing.assert_allclose(t["rotation"], [0.02, -0.01])
    np.testing.assert_allclose(t["phase_thumb"], [15.0, 0.0])  # the thumb's best: the middle
    for name in ("phase_index", "phase_middle", "phase_ring", "phase_little"):
        np.testing.assert_allclose(t[name], [0.0, 0.0])
    np.testing.assert_allclose(t["smooth_spin"], [1.0, np.exp(-(1.5**2))])
    np.testing.assert_allclose(t["reverse"], [0.0, -0.5])
    np.testing.assert_allclose(t["drop"], [0.0, -1.0])
    np.testing.assert_allclose(t["drift"], [-(0.07 - 0.06), -(0.1 - 0.06)], atol=1e-12)
    np.testing.assert_allclose(t["success"], [1.0, 0.0])
    w = cfg.weights
    expect0 = w["rotation"] * 0.02 + 15 + w["smooth_spin"] - w["drift"] * 0.01 + w["success"]
    assert task.total_reward(t, cfg)[0] == pytest.approx(expect0)
    sparse = task.PenSpinConfig(sparse=True)
    np.testing.assert_allclose(task.total_reward(t, sparse), [100.0, 0.0])
    # paid once per phase: the same contact again pays nothing
    t2 = task.reward_terms(d_theta, dt, pen_pos, contacts, phase, paid, rotation, cfg)
    np.testing.assert_allclose(t2["phase_thumb"], [0.0, 0.0])
    # other phases' bonuses
    for p, (finger, sites) in enumerate(task.PHASES):
        c = np.zeros((1, 5, 3), bool)
        c[0, task.FINGERS.index(finger), task.PEN_SITES.index(next(iter(sites)))] = True
        b = task.phase_bonus(c, np.array([p]), np.zeros((1, 5), bool))
        assert b[0, p] == max(sites.values()) and b.sum() == b[0, p]


def test_phase_and_touch_accuracy():
    np.testing.assert_array_equal(task.phase_of(np.array([0, 199, 200, 999]), 1000), [0, 0, 1, 4])
    contacts = np.zeros((4, 5, 3), bool)
    contacts[0, task.FINGERS.index("index"), 0] = True  # index → start in phase 0: expected
    contacts[1, task.FINGERS.index("little"), 2] = True  # little in phase 0: not expected
    contacts[2, task.FINGERS.index("thumb"), 1] = True  # thumb → middle in phase 1: expected
    contacts[3, task.FINGERS.index("thumb"), 2] = True  # thumb → end in phase 1: not expected
    assert task.touch_accuracy(contacts, np.array([0, 0, 1, 1])) == pytest.approx(0.5)
    assert task.touch_accuracy(np.zeros((3, 5, 3), bool), np.zeros(3, int)) == 0.0


def test_info_has_terms(env):
    env.reset(seed=1)
    _, r, *_, info = env.step(np.zeros(7))
    for name in task.REWARD_TERMS:
        assert f"reward/{name}" in info
    assert set(info["touch"]) == set(task.TOUCH_NAMES)
    assert info["phase"] == 0 and "rotation" in info
    w = env.cfg.task.weights
    assert r == pytest.approx(sum(w[n] * info[f"reward/{n}"] for n in task.REWARD_TERMS))


def test_start_state_at_rest(env):
    """The settled start state: a zero action leaves the pen (nearly) where it is."""
    zero = ev.run_episode(env, ev.zero_policy(7), 0, max_steps=300)
    assert abs(zero["rotation"]) < 0.1, zero


def test_scripted_gait_rotates_more_than_zero(env):
    """The wave gait turns the pen forward; the phase-timed gait at least moves it."""
    steps = 400
    zero = ev.run_episode(env, ev.zero_policy(7), 0, max_steps=steps)
    wave = ev.run_episode(env, ev.wave_gait(env.actuators, dt=env.dt), 0, max_steps=steps)
    assert wave["rotation"] > zero["rotation"] + 0.3, (wave, zero)
    assert wave["success"] == 1.0 and wave["length"] < steps, wave
    gait = ev.run_episode(env, ev.scripted_gait(env.actuators), 0, max_steps=steps)
    # from the settled start the phase-timed gait rolls the pen backwards (see the report)
    assert abs(gait["rotation"]) > abs(zero["rotation"]) + 0.3, (gait, zero)


def test_bad_set_key_refused():
    from dexrl.runs import pen_spin as runs

    with pytest.raises(SystemExit, match="unknown setting 'nstep'.*n_steps"):
        runs.parse_sets(["nstep=3"])
    ppo, env_over = runs.parse_sets(["n_steps=64", "scene.pen_radius=0.01", "task.weights.drop=3"])
    assert ppo.n_steps == 64 and env_over == {"scene.pen_radius": "0.01", "task.weights.drop": "3"}


def test_cli_end_to_end(tmp_path):
    from dexrl import cli

    root = tmp_path / "runs"
    common = ["--set", "n_steps=128", "--set", "batch_size=64", "--set", "hand=shadow-like"]
    common += ["--set", "task.max_episode_steps=100", "--run-dir", str(root), "--quiet"]
    assert cli.main(["train", "pen-spin", "--timesteps", "256", "--name", "a", *common]) == 0
    run = root / "pen-spin" / "a"
    assert json.loads((run / "run.json").read_text())["task"] == "pen-spin"
    assert (run / "final.zip").is_file() and list((run / "tb").rglob("events.out.tfevents*"))
    assert "train/approx_kl" in (run / "metrics.csv").read_text()
    # resume continues the step count
    assert (
        cli.main(["train", "pen-spin", "--timesteps", "384", "--resume", str(run), "--quiet"]) == 0
    )
    assert (run / "ckpt_384.zip").is_file()
    args = ["--variant", "notouch", "--timesteps", "128", "--name", "b", *common]
    assert cli.main(["train", "pen-spin", *args]) == 0
    run_b = root / "pen-spin" / "b"
    ev_args = ["--episodes", "1", "--seeds", "0", "1", "2", "--max-steps", "20"]
    assert cli.main(["eval", str(run), "--rows", str(run_b), *ev_args]) == 0
    md = (run / "eval.md").read_text()
    for row in ("scripted gait", "scripted wave gait", "random", "PPO (full)", "PPO (no touch)"):
        assert row in md
    assert "±" in md and (run / "eval.csv").is_file()
    assert cli.main(["plot", str(run), str(run_b), "--max-steps", "30"]) == 0
    for png in ("training_curves.png", "touch_a.png", "contact_heatmap_b.png"):
        assert (run / png).stat().st_size > 0
    assert cli.main(["export", str(run)]) == 0
    import torch

    actor = torch.jit.load(str(run / "policy.pt"))
    assert actor(torch.zeros(1, 22 + 4 + 8)).shape == (1, 7)


def test_cpu_preset_normalize_saved_and_applied(tmp_path):
    """``--preset cpu``: VecNormalize statistics saved with each checkpoint, used on load."""
    from dexrl import cli
    from dexrl.runs import pen_spin as runs

    root = tmp_path / "runs"
    args = ["train", "pen-spin", "--preset", "cpu", "--timesteps", "128", "--name", "c"]
    args += ["--set", "n_steps=64", "--set", "batch_size=32", "--set", "hand=shadow-like"]
    args += ["--set", "task.max_episode_steps=50", "--run-dir", str(root), "--quiet"]
    assert cli.main(args) == 0
    run = root / "pen-spin" / "c"
    cfg = json.loads((run / "run.json").read_text())["config"]["ppo"]
    assert cfg["normalize"] and cfg["log_std_init"] == -1.0 and cfg["n_steps"] == 64
    assert (run / "final.vecnorm.pkl").is_file() and (run / "ckpt_128.vecnorm.pkl").is_file()
    assert json.loads((run / "run.json").read_text())["config"]["env"]["clock_hz"] == "1.0"
    env = envs.PenSpinEnv(hand="shadow-like", clock_hz=1.0)  # the cpu preset's clock
    obs, _ = env.reset(seed=0)
    norm = runs.load_obs_norm(run)
    assert not np.allclose(norm(obs), obs)  # real statistics, not the identity
    model = runs.load_model(run)
    expect = model.predict(norm(obs), deterministic=True)[0]
    np.testing.assert_allclose(runs.load_policy(run)(obs, 0), expect)
    assert cli.main(["export", str(run)]) == 0
    import torch

    actor = torch.jit.load(str(run / "policy.pt"))
    got = actor(torch.as_tensor(obs)[None])[0].detach().numpy()
    np.testing.assert_allclose(got, np.clip(expect, -1, 1), atol=1e-5)
    # resume picks the statistics up again
    assert (
        cli.main(["train", "pen-spin", "--timesteps", "192", "--resume", str(run), "--quiet"]) == 0
    )
    assert (run / "ckpt_192.vecnorm.pkl").is_file()


def test_clock_observation():
    """``clock_hz`` > 0 appends episode progress and sin/cos of the rhythm (not in SPEC)."""
    e = envs.PenSpinEnv(hand="shadow-like", clock_hz=1.0)
    n = len(e.hand.joints) + 4 + 8
    assert e.observation_space.shape == (n + 3,)
    obs, _ = e.reset(seed=0)
    np.testing.assert_allclose(obs[n:], [0.0, 0.0, 1.0], atol=1e-6)
    for _ in range(25):  # 25 steps × 0.02 s = 0.5 s: half a period
        obs, *_ = e.step(np.zeros(7))
    np.testing.assert_allclose(obs[n:], [25 / 1000, 0.0, -1.0], atol=1e-5)
    e.close()
