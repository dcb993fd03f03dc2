"""Pen spinning (docs/tasks/pen-spin.md): task maths, contact sensors, Gymnasium envs, gaits,
and the CLI end to end (train → resume → eval → plot → play → export)."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import types
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch

import dexrl  # noqa: F401 - registers the Gymnasium ids
from dexrl import registry
from dexrl.eval import pen_spin as ev
from dexrl.tasks import pen_spin as task
from dexrl.tasks.rotations import quat_angle, quat_mul

ENV_ID = "dexrl/PenSpin-v0"
HAND = "shadow-like"


def _menagerie() -> bool:
    from dexrl.models import menagerie

    return menagerie.available("shadow_hand")


HANDS = [
    HAND,
    pytest.param("shadow_hand", marks=pytest.mark.skipif(
        not _menagerie(), reason="Menagerie shadow_hand not available (set MENAGERIE_ROOT)")),
]  # fmt: skip


def _env(n: int = 1, hand: str = HAND, **kw):
    return registry.make_env("pen-spin", n, hand, nthread=1, **kw)


@pytest.fixture(scope="module")
def env():
    e = _env(1, init_noise=0.0)
    yield e
    e.close()


# ------------------------------------------------------------------------------- maths
def test_phase_and_touch_accuracy():
    steps = torch.tensor([0, 199, 200, 999])
    assert task.phase_of(steps, 1000).tolist() == [0, 0, 1, 4]
    contacts = np.zeros((4, 5, 3), bool)
    contacts[0, task.FINGERS.index("index"), 0] = True  # index → start in phase 0: expected
    contacts[1, task.FINGERS.index("little"), 2] = True  # little in phase 0: not expected
    contacts[2, task.FINGERS.index("thumb"), 1] = True  # thumb → middle in phase 1: expected
    contacts[3, task.FINGERS.index("thumb"), 2] = True  # thumb → end in phase 1: not expected
    assert task.touch_accuracy(contacts, np.array([0, 0, 1, 1])) == pytest.approx(0.5)
    assert task.touch_accuracy(np.zeros((3, 5, 3), bool), np.zeros(3, int)) == 0.0
    # the phase table: each phase expects its finger on its sites, with its bonus
    for p, (finger, sites) in enumerate(task.PHASES):
        for s, bonus in sites.items():
            assert task.BONUS[p, task.FINGERS.index(finger), task.PEN_SITES.index(s)] == bonus
    assert task.EXPECTED.sum() == sum(len(s) for _, s in task.PHASES)


def test_axis_rotation_step():
    q0 = torch.tensor([[math.sqrt(0.5), 0, math.sqrt(0.5), 0]], dtype=torch.float64)
    for angle in (0.3, -1.0, 2.5):
        twist = torch.tensor(
            [[math.cos(angle / 2), 0, 0, math.sin(angle / 2)]], dtype=torch.float64
        )
        q1 = quat_mul(q0, twist)
        assert float(task.axis_rotation_step(q0, q1)[0]) == pytest.approx(angle)
        assert float(task.axis_rotation_step(q0, -q1)[0]) == pytest.approx(angle)  # q ≡ −q
    swing = torch.tensor([[math.cos(0.2), math.sin(0.2), 0, 0]], dtype=torch.float64)
    assert float(task.axis_rotation_step(q0, quat_mul(q0, swing))[0]) == pytest.approx(0.0)
    np.testing.assert_allclose(task.pen_axis(q0)[0].numpy(), [1, 0, 0], atol=1e-12)


def test_reward_terms_hand_computed():
    cfg = task.PenSpinConfig()
    dt = 0.02
    d_theta = torch.tensor([0.02, -0.01])  # ω = 1 rad/s (the target speed), then −0.5 rad/s
    # world 0: 1.5 cm from its start (0.5 cm past the drift margin), upright within 0.1 rad;
    # world 1: 4 cm below its start (dropped), tipped by 0.5 rad
    offset = torch.tensor([[0.0, 0.015, 0.0], [0.0, 0.0, -0.04]])
    tilt = torch.tensor([0.1, 0.5])
    contacts = torch.zeros((2, 5, 3), dtype=torch.bool)
    contacts[0, task.FINGERS.index("thumb"), task.PEN_SITES.index("start")] = True
    contacts[0, task.FINGERS.index("thumb"), task.PEN_SITES.index("middle")] = True
    contacts[1, task.FINGERS.index("index"), task.PEN_SITES.index("end")] = True  # not expected
    phase = torch.tensor([1, 0])  # thumb phase, index phase
    paid = torch.zeros((2, 5), dtype=torch.bool)
    rotation = torch.tensor([3.0, 0.5])
    t = task.reward_terms(d_theta, dt, offset, tilt, contacts, phase, paid, rotation, cfg)
    assert set(t) == set(task.REWARD_TERMS)
    t = {k: v.numpy() for k, v in t.items()}
    np.testing.assert_allclose(t["rotation"], [0.02, 0.0])  # world 1 is not held: no progress
    np.testing.assert_allclose(t["phase_thumb"], [15.0, 0.0])  # the thumb's best: the middle
    for name in ("phase_index", "phase_middle", "phase_ring", "phase_little"):
        np.testing.assert_allclose(t[name], [0.0, 0.0])
    np.testing.assert_allclose(t["smooth_spin"], [1.0, 0.0], rtol=1e-6)
    np.testing.assert_allclose(t["reverse"], [0.0, -0.5], rtol=1e-6)
    np.testing.assert_allclose(t["drop"], [0.0, -1.0])
    np.testing.assert_allclose(t["drift"], [-(0.015 - 0.01), -(0.04 - 0.01)], atol=1e-6)
    np.testing.assert_allclose(t["deviation"], [-0.1, -0.5], rtol=1e-6)
    np.testing.assert_allclose(t["success"], [1.0, 0.0])
    # a success needs the rotation forwards, the pen upright and held
    for rot, off, tl in ((-3.0, 0.0, 0.1), (3.0, 0.03, 0.1), (3.0, 0.0, 0.5), (2.8, 0.0, 0.0)):
        ok = task.succeeded(torch.tensor([rot]), torch.tensor([[off, 0.0, 0.0]]),
                            torch.tensor([tl]), cfg)  # fmt: skip
        assert not bool(ok[0]), (rot, off, tl)
    sparse_cfg = task.PenSpinConfig(sparse=True)  # the sparse baseline: success at 3.0 rad
    two_nine = (torch.tensor([2.95]), torch.zeros(1, 3), torch.zeros(1))
    assert bool(task.succeeded(*two_nine, cfg)[0]) and not task.succeeded(*two_nine, sparse_cfg)[0]
    # a drop: fallen by drop_height, or tipped past drop_tilt
    assert task.dropped(torch.tensor([[0.0, 0.0, -0.031]]), torch.zeros(1), cfg)[0]
    assert task.dropped(torch.zeros(1, 3), torch.tensor([0.71]), cfg)[0]
    assert not task.dropped(torch.tensor([[0.0, 0.0, -0.02]]), torch.tensor([0.6]), cfg)[0]
    tt = {k: torch.as_tensor(v) for k, v in t.items()}
    w = cfg.weights
    expect0 = (w["rotation"] * 0.02 + 15 + w["smooth_spin"] - w["drift"] * 0.005
               - w["deviation"] * 0.1 + w["success"])  # fmt: skip
    assert float(task.total_reward(tt, cfg)[0]) == pytest.approx(expect0, rel=1e-5)
    sparse = task.PenSpinConfig(sparse=True)
    np.testing.assert_allclose(task.total_reward(tt, sparse).numpy(), [100.0, 0.0])
    assert task.weights_of(sparse) == {k: (100.0 if k == "success" else 0.0) for k in w}
    notouch = task.weights_of(task.PenSpinConfig(touch=False))  # no touch in the reward either
    assert all(notouch[k] == 0 for k in task.PHASE_TERMS) and notouch["rotation"] == 20.0
    # paid once per phase: the same contact again pays nothing
    t2 = task.reward_terms(d_theta, dt, offset, tilt, contacts, phase, paid, rotation, cfg)
    np.testing.assert_allclose(t2["phase_thumb"].numpy(), [0.0, 0.0])
    for p, (finger, sites) in enumerate(task.PHASES):  # each phase's bonus, its column only
        c = torch.zeros((1, 5, 3), dtype=torch.bool)
        c[0, task.FINGERS.index(finger), task.PEN_SITES.index(next(iter(sites)))] = True
        b = task.phase_bonus(c, torch.tensor([p]), torch.zeros((1, 5), dtype=torch.bool))
        assert float(b[0, p]) == max(sites.values()) and float(b.sum()) == float(b[0, p])


def test_rotation_accumulated_per_world(env):
    """Three worlds twisted by different steps: each accumulates its own rotation past π; a
    reset of one world clears only its counters."""
    e = _env(3)
    t = e.task
    st = t.read(e.sim)
    q0 = t.prev_quat.double().clone()  # each world's pen as its reset drew it
    steps = torch.tensor([0.5, -0.2, 0.0], dtype=torch.float64)
    total = torch.zeros(3, dtype=torch.float64)
    for _ in range(8):
        total += steps
        twist = torch.stack((torch.cos(total / 2), 0 * total, 0 * total, torch.sin(total / 2)), -1)
        st.pen_quat = quat_mul(q0, twist).float()
        res = t.evaluate(st, e.generator)
    np.testing.assert_allclose(t.rotation.numpy(), [4.0, -1.6, 0.0], atol=1e-4)
    assert res.metrics["rotation"][0] > math.pi and bool(res.terms["success"][0] == 1)
    assert t.episode_steps.tolist() == [8, 8, 8]
    t.sample_reset(torch.tensor([1]), e.generator)
    np.testing.assert_allclose(t.rotation.numpy(), [4.0, 0.0, 0.0], atol=1e-4)
    assert t.episode_steps.tolist() == [8, 0, 8]
    e.close()


def test_the_default_start_slides_the_pen_along_its_axis_and_twists_it():
    """A reset slides the pen U(−1.5, 1.5) cm (the default ``init_noise``) along its own axis
    from the settled grasp, off it and nowhere else, and turns it about that axis."""
    assert task.PenSpinConfig().init_noise == 0.015
    e = _env(256)
    t = e.task
    r = t.sample_reset(torch.arange(256), torch.Generator().manual_seed(0))
    a = t.pen_qadr
    axis = task.pen_axis(t.start_qpos[a + 3 : a + 7][None])[0]
    d = r.qpos[:, a : a + 3] - t.start_qpos[a : a + 3]
    along = d @ axis
    np.testing.assert_allclose(d.numpy(), (along[:, None] * axis).numpy(), atol=1e-12)
    assert float(along.abs().max()) <= 0.015 and float(along.abs().max()) > 0.014
    assert float(along.min()) < -0.01 and float(along.max()) > 0.01
    q = r.qpos[:, a + 3 : a + 7]  # still upright: the same axis, turned about it
    np.testing.assert_allclose(task.pen_axis(q).numpy(), axis.expand(256, 3).numpy(), atol=1e-9)
    turn = quat_angle(t.start_qpos[a + 3 : a + 7].expand(256, 4), q)
    assert float(turn.max()) > 3.0 and float(turn.min()) < 0.1  # U(−π, π) about the axis
    e.close()


def test_plot_per_seed_draws_one_bar_per_training_run(tmp_path):
    from dexrl.eval import pen_spin_cli

    res = lambda s, r: {"success": (s, 0.1), "rotation": (r, 0.2)}  # noqa: E731
    per_run = {"full": {"full-s0": res(1.0, 2.9), "full-s1": res(0.8, 2.7)},
               "notouch": {"notouch-s0": res(0.0, 0.3)}}  # fmt: skip
    path = pen_spin_cli.plot_per_seed(per_run, {"random": res(0.0, -1.5)}, tmp_path / "p.png")
    import matplotlib.image

    h, w, _ = matplotlib.image.imread(path).shape
    assert w > h > 100


# ------------------------------------------------------------------------------- sensors
def _contact_list_matrix(m, d, hand, half_length):
    """The former per-contact reference: pen–fingertip contacts classed by their point."""
    out = np.zeros((5, 3), bool)
    pen_body, pen_geom = m.body(task.PEN_BODY).id, m.geom(task.PEN_GEOM).id
    tips = {int(m.site(hand.fingertips[f]).bodyid[0]): i for i, f in enumerate(task.FINGERS)}
    xpos, xmat = d.xpos[pen_body], d.xmat[pen_body].reshape(3, 3)
    for c in d.contact[: d.ncon]:
        other = c.geom2 if c.geom1 == pen_geom else (c.geom1 if c.geom2 == pen_geom else None)
        f = None if other is None else tips.get(int(m.geom_bodyid[other]))
        if f is not None:
            z = (xmat.T @ (c.pos - xpos))[2]
            out[f, 0 if z > half_length / 3 else (2 if z < -half_length / 3 else 1)] = True
    return out


def _sensor_matrix(t, d):
    """The task's matrix, read by PenSpinTask.read from a plain MjData's sensordata."""
    view = types.SimpleNamespace(**{k: torch.from_numpy(getattr(d, k).copy())[None]
                                    for k in ("qpos", "qvel", "sensordata")})  # fmt: skip
    return t.read(view).contacts[0].numpy()


@pytest.mark.parametrize("hand", HANDS)
def test_contact_sensors_match_contact_list(hand):
    """The contact-sensor matrix equals the per-contact one on rolled-out and on random states."""
    e = _env(1, hand)
    t, m = e.task, e.model
    d = mujoco.MjData(m)
    d.qpos[:] = t.start_qpos.numpy()
    mujoco.mj_forward(m, d)
    h = e.cfg.scene.pen_half_length
    gait = ev.baseline("scripted gait", e)
    hits, rng = 0, np.random.default_rng(0)
    for k in range(250):  # the scripted gait twirling the pen in the grasp
        a = gait(np.zeros((1, 1)), k)
        d.ctrl[:] = t.action_to_ctrl(torch.as_tensor(a))[0].numpy()
        mujoco.mj_step(m, d, nstep=t.substeps)
        ref = _contact_list_matrix(m, d, e.hand, h)
        hits += int(ref.any())
        np.testing.assert_array_equal(_sensor_matrix(t, d), ref, err_msg=f"step {k}")
    assert hits > 20
    lim = np.array([e.hand.joint_limits[j] for j in e.hand.joints])
    tips = [m.site(e.hand.fingertips[f]).id for f in task.FINGERS]
    seen = np.zeros((5, 3), int)
    for _ in range(300):  # the pen at random near a random fingertip, in a random hand pose
        d.qpos[:] = t.start_qpos.numpy()
        d.qpos[t.joint_qadr.numpy()] = rng.uniform(lim[:, 0], lim[:, 1])
        mujoco.mj_kinematics(m, d)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        axis = np.zeros(3)
        mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, 1.0]), q)
        off = rng.normal(size=3)
        off -= off.dot(axis) * axis
        off *= (e.cfg.scene.pen_radius + rng.uniform(-0.004, 0.004)) / np.linalg.norm(off)
        z = rng.uniform(-h - 0.005, h + 0.005)
        d.qpos[t.pen_qadr : t.pen_qadr + 7] = [
            *(d.site_xpos[rng.choice(tips)] - z * axis + off),
            *q,
        ]
        mujoco.mj_forward(m, d)
        ref = _contact_list_matrix(m, d, e.hand, h)
        seen += ref
        np.testing.assert_array_equal(_sensor_matrix(t, d), ref)
    assert (seen > 0).all(), seen  # every finger met every third
    e.close()


def test_touch_reads_nonzero_exactly_when_fingertip_presses(env):
    """A scripted contact: the flat hand, the pen's end third pressed into the index tip (set up
    in the palm frame: the pen upright is along palm x, like the fingers' row)."""
    s, t, m = env.sim, env.task, env.model
    env.reset()
    s.qpos[0, t.joint_qadr] = 0.0  # flat hand: fingertip capsules' tops at palm z = −3.5 mm
    s.forward()
    rot, origin = t.palm_rot.double().numpy(), t.palm_pos.double().numpy()
    tip = rot.T @ (s.site_xpos[0, m.site(env.hand.fingertips["index"]).id].numpy() - origin)
    r = env.cfg.scene.pen_radius
    # the pen reaches from just over the index towards the thumb side: only the index under it
    centre = np.array([tip[0] + 0.055, tip[1], -0.0035 + r - 0.002])
    names = task.TOUCH_NAMES
    for lift, expect in ((0.0, True), (0.05, False)):
        s.qpos[0, t.pen_qadr : t.pen_qadr + 3] = torch.as_tensor(
            origin + rot @ (centre + [0, 0, lift])
        )
        s.qpos[0, t.pen_qadr + 3 : t.pen_qadr + 7] = torch.tensor([1.0, 0, 0, 0])  # upright
        s.qvel[0] = 0
        s.forward()
        st = t.read(s)
        touch = st.touch[0].numpy()
        assert (touch[names.index("touch_index")] > 0) == expect, touch
        assert (touch[names.index("touch_pen_end")] > 0) == expect, touch
        for other in ("touch_thumb", "touch_middle", "touch_ring", "touch_little",
                      "touch_pen_start", "touch_pen_middle"):  # fmt: skip
            assert touch[names.index(other)] == 0, (other, touch)
        c = st.contacts[0].numpy()
        assert c[task.FINGERS.index("index"), 2] == expect and c.sum() == int(expect)
    env.reset()


# ------------------------------------------------------------------------------- gymnasium
@pytest.mark.parametrize("hand", HANDS)
def test_env_checkers(hand):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    e = gym.make(ENV_ID, hand=hand, nthread=1)
    n_j = len(e.unwrapped.batch_env.hand.joints)
    assert e.observation_space["policy"].shape == (n_j + 4 + 8,)
    assert e.action_space.shape == (7,)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gym_check(e.unwrapped, skip_render_check=True)
        sb3_check(e.unwrapped, warn=False)
    e.close()
    e = gym.make(ENV_ID, hand=hand, touch=False, sparse=True, nthread=1)
    assert e.observation_space["policy"].shape == (n_j + 4,)
    assert e.unwrapped.batch_env.task.weights["rotation"] == 0.0
    e.close()


def test_registration_and_render():
    e = gym.make(ENV_ID, hand=HAND, render_mode="rgb_array", nthread=1)
    e.reset(seed=0)
    assert isinstance(e.unwrapped.model, mujoco.MjModel)
    assert isinstance(e.unwrapped.data, mujoco.MjData)
    try:
        img = e.render()
    except Exception as exc:  # no GL context on this machine
        pytest.skip(f"offscreen rendering unavailable: {exc}")
    assert img.shape == (480, 640, 3) and img.std() > 0
    e.close()


def test_make_vec():
    cfg = dataclasses.replace(task.PRESETS["paper"], max_episode_steps=3)
    v = gym.make_vec(ENV_ID, num_envs=64, vectorization_mode="vector_entry_point", hand=HAND,
                     cfg=cfg)  # fmt: skip
    obs, info = v.reset(seed=0)
    assert obs["policy"].shape == (64, 34) and info["rotation"].shape == (64,)
    assert info["pen_quat"].shape == (64, 4) and info["contacts"].shape == (64, 5, 3)
    for _ in range(3):
        obs, rew, term, trunc, info = v.step(v.action_space.sample())
    assert rew.shape == (64,) and trunc.all() and not term.any()  # the 3-step time limit
    assert info["_final_obs"].all() and info["final_obs"]["policy"].shape == (64, 34)
    assert set(info["end_reason"]) == {"time_limit"} and (info["phase"] == 3).all()  # 2·5 // 3
    v.close()


def test_unknown_actuators_refused():
    with pytest.raises(ValueError, match=r"unknown actuator\(s\) \['A_NOPE'\].*A_FFJ3"):
        gym.make(ENV_ID, hand=HAND, actuators=["A_FFJ3", "A_NOPE"])
    e = gym.make(ENV_ID, hand=HAND, actuators="A_FFJ3,A_MFJ3")  # a string is split
    assert e.action_space.shape == (2,)
    e.close()


def test_info_has_terms():
    e = gym.make(ENV_ID, hand=HAND, nthread=1)
    e.reset(seed=1)
    _, r, *_, info = e.step(np.zeros(7, np.float32))
    for name in task.REWARD_TERMS:
        assert f"reward/{name}" in info
    assert set(task.TOUCH_NAMES) <= set(info)
    assert info["phase"] == 0 and "rotation" in info and info["pen_pos"].shape == (3,)
    assert r == pytest.approx(sum(info[f"reward/{n}"] for n in task.REWARD_TERMS), rel=1e-5)
    e.close()


def test_clock_observation():
    """``clock_hz`` > 0 appends episode progress and sin/cos of the rhythm (not in the paper)."""
    e = _env(1, clock_hz=1.0)
    n = len(e.hand.joints) + 4 + 8
    obs = e.reset()["policy"][0].numpy()
    assert obs.shape == (n + 3,)
    np.testing.assert_allclose(obs[n:], [0.0, 0.0, 1.0], atol=1e-6)
    for _ in range(25):  # 25 steps × 0.02 s = 0.5 s: half a period
        obs = e.step(torch.zeros(1, 7))[0]["policy"][0].numpy()
    np.testing.assert_allclose(obs[n:], [25 / 1000, 0.0, -1.0], atol=1e-5)
    e.close()


# ------------------------------------------------------------------------------- gaits
@pytest.mark.parametrize("hand", HANDS)
def test_start_grasp_holds_and_gaits(hand):
    """The settled grasp: the pen upright in the hand; a zero action holds it in place for
    400 steps; the searched open-loop gait twirls it forwards, still held; uniform random
    actions lose it (a drop) well before the time limit, without a success."""
    e = _env(4, hand, init_noise=0.0)
    t = e.task
    q = t.start_qpos[t.pen_qadr + 3 : t.pen_qadr + 7][None].float()
    assert float(task.tilt_of(task.pen_axis(q))[0]) < 0.1  # upright within 6°
    zero = ev.run_episodes(e, ev.zero_policy(7), 0, max_steps=400)
    assert all(abs(z["rotation"]) < 0.3 and z["length"] == 400 for z in zero), zero
    gait = ev.run_episodes(e, ev.baseline("searched gait", e), 0, max_steps=400)
    assert all(g["rotation"] > 0.7 and g["length"] == 400 for g in gait), gait
    rnd = ev.run_episodes(e, ev.baseline("random", e, seed=0), 0, max_steps=400)
    assert all(r["length"] < 300 and r["success"] == 0 for r in rnd), rnd
    e.close()


# ------------------------------------------------------------------------------- CLI
def test_bad_set_key_refused():
    from dexrl import config
    from dexrl.runs import lifecycle

    with pytest.raises(config.ConfigError, match="unknown --set key 'nstep'.*learner.n_steps"):
        lifecycle.resolve_config("pen-spin", "cpu", ["nstep=3"])
    cfg = lifecycle.resolve_config("pen-spin", "cpu", ["n_steps=64", "scene.pen_radius=0.01",
                                                       "weights.drop=3", "actuators=A_FFJ3,A_MFJ3"])  # fmt: skip
    assert cfg.learner.n_steps == 64 and cfg.task.scene.pen_radius == 0.01
    assert cfg.task.weights["drop"] == 3 and cfg.task.actuators == ("A_FFJ3", "A_MFJ3")
    assert cfg.task.clock_hz == 0.5 and cfg.learner.normalize  # the cpu presets (trial PS7)
    assert cfg.learner.n_envs == 8 and cfg.task.weights["rotation"] == 50.0


def test_cli_end_to_end(tmp_path, capsys):
    from dexrl import cli
    from dexrl.learners import sb3_ppo
    from dexrl.runs.lifecycle import Run

    root = tmp_path / "runs"
    common = ["--preset", "cpu", "--hand", HAND, "--set", "n_envs=1", "--set", "n_steps=128",
              "--set", "batch_size=64",
              "--set", "max_episode_steps=100", "--set", "n_epochs=2", "--run-dir", str(root),
              "--quiet"]  # fmt: skip
    assert cli.main(["train", "pen-spin", "--timesteps", "256", "--name", "a", *common]) == 0
    run = root / "pen-spin" / "a"
    meta = json.loads((run / "run.json").read_text())
    assert meta["task"] == "pen-spin" and meta["learner"] == "sb3-ppo" and meta["hand"] == HAND
    conf = meta["config"]
    assert conf["learner"]["normalize"] and conf["learner"]["n_steps"] == 128
    assert conf["task"]["clock_hz"] == 0.5 and conf["task"]["touch"] is True
    ck = torch.load(run / "checkpoints" / "latest.pt", weights_only=True)
    assert ck["timesteps"] == 256 and ck["vecnormalize"]["obs_rms"]["mean"].shape == (37,)
    assert (run / "checkpoints" / "model_256.pt").is_file()
    assert list((run / "tb").rglob("events.out.tfevents*"))
    text = (run / "metrics.csv").read_text()
    assert "train/approx_kl" in text and "rollout/reward/rotation" in text
    # resume continues the step count and the normalisation statistics
    assert (
        cli.main(["train", "pen-spin", "--timesteps", "384", "--resume", str(run), "--quiet"]) == 0
    )
    ck2 = torch.load(run / "checkpoints" / "latest.pt", weights_only=True)
    assert ck2["timesteps"] == 384 and (run / "checkpoints" / "model_384.pt").is_file()
    assert ck2["vecnormalize"]["obs_rms"]["count"] > ck["vecnormalize"]["obs_rms"]["count"]
    args = ["--variant", "notouch", "--timesteps", "128", "--name", "b", *common]
    assert cli.main(["train", "pen-spin", *args]) == 0
    run_b = root / "pen-spin" / "b"
    assert json.loads((run_b / "run.json").read_text())["config"]["task"]["touch"] is False
    # the policy sees its training's observation scaling, in eval and in export alike
    actor = sb3_ppo.load_actor(Run.open(run))
    e = _env(1, clock_hz=1.0)
    obs = e.reset()["policy"].numpy()
    e.close()
    assert not np.allclose(actor.normalize(obs), obs)
    expect = actor.model.predict(actor.normalize(obs), deterministic=True)[0]
    np.testing.assert_allclose(actor(obs, 0), expect)
    ev_args = ["--episodes", "2", "--seeds", "0", "1", "2", "--max-steps", "20"]
    assert cli.main(["eval", str(run), "--rows", str(run_b), *ev_args]) == 0
    md = (run / "eval" / "eval.md").read_text()
    for row in ("scripted gait", "random", "PPO (full)", "PPO (no touch)"):
        assert row in md
    assert "±" in md and (run / "eval" / "eval.csv").is_file()
    # --set changes every row's task alike (here: 5-step episodes), in a table of its own
    assert cli.main(["eval", str(run), "--rows", str(run_b), *ev_args,
                     "--set", "max_episode_steps=5", "--set", "init_noise=0.01"]) == 0  # fmt: skip
    out = run / "eval" / "set-max_episode_steps-5_init_noise-0.01" / "eval.csv"
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) >= 5 and all(float(r["length_mean"]) <= 5 for r in rows), rows
    assert (run / "eval" / "eval.md").read_text() == md  # the protocol's table is untouched
    capsys.readouterr()
    assert cli.main(["eval", str(run), *ev_args, "--set", "touch=false"]) == 2
    assert "cannot change at evaluation" in capsys.readouterr().err
    assert cli.main(["plot", str(run), str(run_b), "--max-steps", "30"]) == 0
    for png in ("training_curves.png", "touch_a.png", "contact_heatmap_b.png"):
        assert (run / "plots" / png).stat().st_size > 0
    capsys.readouterr()
    assert cli.main(["play", str(run), "--max-steps", "10"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["length"] == 10
    assert cli.main(["export", str(run)]) == 0
    exported = torch.jit.load(str(run / "export" / "policy.pt"))
    got = exported(torch.as_tensor(obs)).detach().numpy()
    np.testing.assert_allclose(got, np.clip(expect, -1, 1), atol=1e-5)


def test_learn_std_false_keeps_the_exploration_std(tmp_path):
    from dexrl import cli
    from dexrl.learners import sb3_ppo
    from dexrl.runs.lifecycle import Run

    root = tmp_path / "runs"
    common = ["--preset", "cpu", "--hand", HAND, "--set", "n_envs=1", "--set", "n_steps=128",
              "--set", "batch_size=64", "--set", "max_episode_steps=100", "--set", "n_epochs=2",
              "--set", "ent_coef=0.5", "--run-dir", str(root), "--quiet"]  # fmt: skip

    def log_std(name):
        model = sb3_ppo.load_model(Run.open(root / "pen-spin" / name))[0]
        return model.policy.log_std.detach().clone()

    for name, learn in (("fixed", "false"), ("learned", "true")):
        args = ["--timesteps", "256", "--name", name, "--set", f"learn_std={learn}", *common]
        assert cli.main(["train", "pen-spin", *args]) == 0
    init = torch.full_like(log_std("fixed"), -2.3)
    torch.testing.assert_close(log_std("fixed"), init)  # four updates, then the same
    assert (log_std("learned") > init).all()  # a large entropy bonus raises a learned std
    # a resumed run keeps it frozen (requires_grad is not in SB3's zip)
    run = str(root / "pen-spin" / "fixed")
    assert cli.main(["train", "pen-spin", "--resume", run, "--timesteps", "384", "--quiet"]) == 0
    torch.testing.assert_close(log_std("fixed"), init)


def test_rsl_ppo_run_trains_and_evaluates_with_a_fixed_std(tmp_path, capsys):
    """The other learner on the same env: an rsl-ppo run keeps its std at init_std with
    learn_std=false, and dexrl eval / plot / play take it as a row of its own."""
    from dexrl import cli
    from dexrl.eval import pen_spin as ev
    from dexrl.eval import pen_spin_cli
    from dexrl.runs.lifecycle import Run

    root = tmp_path / "runs"
    args = ["--learner", "rsl-ppo", "--preset", "cpu", "--hand", HAND, "--set", "num_envs=4",
            "--set", "num_steps_per_env=8", "--set", "rnn_type=none", "--set",
            "actor_hidden_dims=16,16", "--set", "critic_hidden_dims=16", "--set", "init_std=0.1",
            "--set", "learn_std=false", "--set", "entropy_coef=0.5", "--set", "num_mini_batches=2",
            "--set", "max_episode_steps=50", "--run-dir", str(root), "--quiet"]  # fmt: skip
    assert cli.main(["train", "pen-spin", "--iterations", "3", "--name", "r", *args]) == 0
    run = Run.open(root / "pen-spin" / "r")
    assert run.learner == "rsl-ppo" and run.cfg.learner.learn_std is False
    env = pen_spin_cli.make_env(run, 2)
    policy = pen_spin_cli.trained_policy(run, env)
    std = policy.actor.model.distribution.log_std_param.exp()  # the house uses std_type "log"
    torch.testing.assert_close(std.detach(), torch.full_like(std, 0.1))  # 3 updates, then 0.1
    obs = env.reset()["policy"].numpy()
    a0, a1 = policy(obs, 0), policy(obs, 1)
    np.testing.assert_allclose(a0, a1)  # mean actions: the same observation, the same action
    assert a0.shape == (2, env.num_actions)
    sampled = pen_spin_cli.RslPolicy(policy.actor.model, deterministic=False)
    assert not np.allclose(sampled(obs, 1), a0)
    env.close()
    assert pen_spin_cli.row_name(run) == "PPO (full), rsl-ppo"
    res = pen_spin_cli.evaluate_run(run, ev.EvalConfig(seeds=(0,), episodes=2, max_steps=10))
    assert res["length"][0] == 10
    ev_args = ["--episodes", "1", "--seeds", "0", "--max-steps", "10"]
    assert cli.main(["eval", str(run.dir), *ev_args]) == 0
    assert "PPO (full), rsl-ppo" in (run.dir / "eval" / "eval.md").read_text()
    assert cli.main(["plot", str(run.dir), "--max-steps", "10"]) == 0
    assert (run.dir / "plots" / "training_curves.png").stat().st_size > 0
    capsys.readouterr()
    assert cli.main(["play", str(run.dir), "--max-steps", "10"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["length"] == 10


def test_pen_mass_scale_draws_each_worlds_pen_mass_at_reset():
    """pen_mass_scale re-draws the pen's mass per world and episode in the model MuJoCo
    steps; a heavier pen presses harder on the fingers (touch), which is how a policy can
    tell."""
    from dexrl.tasks.pen_spin import PEN_BODY, PenSpinConfig

    with pytest.raises(ValueError, match="pen_mass_scale"):
        PenSpinConfig(pen_mass_scale=(2.0, 1.0))
    env = _env(4, pen_mass_scale=(1.0, 3.0))
    env.seed(0)
    env.reset()
    task, b = env.task, env.sim.name2id(mujoco.mjtObj.mjOBJ_BODY, PEN_BODY)
    nominal = float(env.sim.model.body_mass[b])
    per_world = np.array([env.sim.get_model(i).body_mass[b] for i in range(4)])
    np.testing.assert_allclose(per_world, task.pen_mass.numpy(), rtol=1e-6)
    assert (per_world >= nominal).all() and (per_world <= 3 * nominal).all()
    assert per_world.std() > 0.05 * nominal  # drawn per world
    env.close()
    touch = {}
    for scale in (1.0, 3.0):  # the same start, a zero action: the heavier pen weighs more
        e = _env(1, pen_mass_scale=(scale, scale))
        e.seed(0)
        e.reset()
        for _ in range(25):
            e.step(torch.zeros(1, e.num_actions))
        touch[scale] = float(e.task.last_state.touch[0].sum())
        e.close()
    assert touch[3.0] > touch[1.0], touch


def test_pen_quat_noise_turns_the_policys_pen_pose_only():
    """pen_quat_noise turns the policy's pen quaternion by a fresh random rotation per world
    and step (angle ~ N(0, σ)); the critic gets the true one; the noise off leaves it exact;
    a negative value is refused."""
    from dexrl.tasks.pen_spin import PenSpinConfig
    from dexrl.tasks.rotations import quat_angle, quat_conj, quat_mul

    with pytest.raises(ValueError, match="pen_quat_noise"):
        PenSpinConfig(pen_quat_noise=-0.1)
    probe = _env(1)
    nj = len(probe.hand.joints)
    probe.close()
    for sigma in (0.0, 0.5):
        e = _env(512, pen_quat_noise=sigma)
        e.seed(0)
        obs = e.reset()
        true = e.state().pen_quat
        seen = obs["policy"][:, nj : nj + 4]
        err = quat_angle(seen, true)
        np.testing.assert_allclose(seen.norm(dim=-1).numpy(), 1.0, atol=1e-5)
        if sigma == 0:
            assert float(err.max()) < 1e-4
            assert obs["critic"].shape[1] == obs["policy"].shape[1] + 11
        else:  # E|N(0, σ)| = σ·√(2/π) ≈ 0.40
            assert abs(float(err.mean()) - sigma * math.sqrt(2 / math.pi)) < 0.05
            np.testing.assert_allclose(obs["critic"][:, -4:].numpy(), true.numpy(), atol=1e-6)
            # a fresh draw every step: the noise's turn (seen ⊗ true⁻¹) is not the reset's
            again = e.step(torch.zeros(512, e.num_actions))[0]["policy"][:, nj : nj + 4]
            turn0 = quat_mul(seen, quat_conj(true))
            turn1 = quat_mul(again, quat_conj(e.state().pen_quat))
            assert float(quat_angle(turn0, turn1).median()) > 0.2
        e.close()
