"""Visual Dexterity's task: the D'Claw-like hands, the per-world objects and randomisation, the
reward terms c1…c7, the ends, and the CLI end to end (docs/tasks/visual-dexterity.md)."""

import copy
import json
import math
from dataclasses import replace

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch

import dexrl  # noqa: F401  (registers the envs)
from dexrl import registry
from dexrl.envs.core import EndReason
from dexrl.models import dclaw, hands
from dexrl.models import objects as objects_mod
from dexrl.tasks.rotations import quat_angle
from dexrl.tasks.visual_reorient import PRESETS, REWARD_TERMS, VisualReorientConfig


@pytest.fixture(scope="module")
def env():
    e = registry.make_env("visual-reorient", 6, "three-finger", seed=0, nthread=1,
                          preset_name="paper")  # fmt: skip
    yield e
    e.close()


def test_dclaw_hands_have_the_reference_gains():
    for name, n in (("three-finger", 3), ("four-finger", 4)):
        h = hands.get(name)
        assert h.doa == h.dof == 3 * n and len(h.fingers) == n
        m = h.mjspec().compile()
        assert m.nu == 3 * n
        np.testing.assert_allclose(m.actuator_gainprm[:3, 0], dclaw.KP)
        np.testing.assert_allclose(m.actuator_biasprm[:3, 1], -np.array(dclaw.KP))
        np.testing.assert_allclose(m.dof_damping[:3], dclaw.DAMPING)
        np.testing.assert_allclose(m.actuator_forcerange[:, 1], dclaw.EFFORT)


def test_soft_fingertips_get_the_compliant_contact():
    from dexrl.models.visual_scene import VisualSceneConfig, visual_scene

    cfg = VisualSceneConfig(soft_tips=True)
    h = hands.get("three-finger")
    rigid = visual_scene(h, VisualSceneConfig()).compile()
    soft = visual_scene(h, cfg).compile()
    for f in h.fingers:
        g = soft.geom(f"{f}_tip_geom")
        np.testing.assert_allclose(g.solref, cfg.soft_solref)
        np.testing.assert_allclose(g.solimp[:3], cfg.soft_solimp)
        assert not np.allclose(rigid.geom(f"{f}_tip_geom").solref, cfg.soft_solref)
    assert np.allclose(soft.geom("f0_link1_geom").solref, rigid.geom("f0_link1_geom").solref)


def test_fingers_reach_the_object_on_the_table():
    """Curling the fingers from the reset posture brings fingertips onto the objects lying on
    the table, whatever their shape and pose (a reach test of the hand height)."""
    for hand in ("three-finger", "four-finger"):
        e = registry.make_env("visual-reorient", 16, hand, seed=3, nthread=1,
                              preset_name="cpu")  # fmt: skip
        a = torch.zeros((16, e.num_actions))
        a[:, 1::3] = a[:, 2::3] = 0.1
        best = torch.zeros(16)
        for _ in range(12):
            _, _, _, _, ex = e.step(a)
            best = torch.maximum(best, ex["metrics"]["tips_touching"])
        assert int((best > 0).sum()) >= 13 and e.unstable_resets == 0
        e.close()


def _rollout(nthread, seed=0, steps=10):
    e = registry.make_env("visual-reorient", 6, "three-finger", seed=seed, nthread=nthread,
                          preset_name="paper")  # fmt: skip
    g = torch.Generator().manual_seed(1)
    seq = []
    for _ in range(steps):
        a = torch.rand((6, e.num_actions), generator=g) * 2 - 1
        o, r, term, trunc, ex = e.step(a)
        assert torch.isfinite(o["policy"]).all() and torch.isfinite(r).all()
        seq.append(o["policy"].clone())
    assert set(o) == {"policy", "critic", "teacher"}
    assert set(ex["reward_terms"]) == set(REWARD_TERMS)
    e.close()
    return torch.stack(seq)


def test_smoke_shapes_finite_deterministic():
    a = _rollout(1)
    assert torch.equal(a, _rollout(2))  # same seed, same trajectory at any thread count
    assert not torch.equal(a, _rollout(1, seed=1))


def test_each_world_holds_its_own_shape_and_parameters(env):
    env.reset()
    task, sim = env.task, env.sim
    shapes = objects_mod.objects("all")
    train = {i for i, s in enumerate(shapes) if s.split == "train"}
    assert set(task.shape.tolist()) <= train and len(set(task.shape.tolist())) > 1
    did = sim.model_field("geom_dataid")
    rbound = sim.model_field("geom_rbound")
    table = task.table_np
    scales = list(task.cfg.scene.object_scales)
    assert scales == [0.95, 1.0, 1.05]  # the paper preset's scale randomisation
    which = (task.scale[:, None] - torch.tensor(scales)).abs().argmin(-1)
    torch.testing.assert_close(task.scale, torch.tensor(scales)[which])
    assert len(set(which.tolist())) > 1
    for w in range(env.num_envs):
        k = int(which[w])
        s = int(task.shape[w]) * len(scales) + k  # the variant: this shape at this scale
        assert int(task.variant[w]) == s
        np.testing.assert_array_equal(did[w, task.obj_geoms_np].numpy(), table["geom_dataid"][s])
        nominal_rb = table["geom_rbound"][s - k + 1]
        np.testing.assert_allclose(rbound[w, task.obj_geoms_np].numpy(), nominal_rb * scales[k],
                                   rtol=1e-6)  # fmt: skip
        used = table["geom_used"][s]
        assert (sim.model_field("geom_contype")[w, task.obj_geoms_np].numpy() > 0).tolist() == (
            used.tolist()
        )
        nominal = table["body_mass"][s]
        assert nominal == pytest.approx(table["body_mass"][s - k + 1] * scales[k] ** 3)
        m = float(sim.model_field("body_mass")[w, task.obj_body])
        assert 0.3 * nominal - 1e-9 <= m <= 1.8 * nominal + 1e-9
        assert m == pytest.approx(float(task.mass[w]), rel=1e-6)
    kp = sim.model_field("actuator_gainprm")[:, :, 0].numpy()
    assert np.all((kp >= 0.8 * 2.77 - 1e-6) & (kp <= 1.2 * 3.56 + 1e-6))
    assert len(np.unique(kp[:, 0])) == env.num_envs  # randomised per world
    np.testing.assert_allclose(sim.model_field("actuator_biasprm")[:, :, 1].numpy(), -kp)
    # the object rests on the table after the drop-in, whatever its shape
    for _ in range(8):
        env.step(torch.zeros((6, env.num_actions)))
    z = env.state().obj_pos[:, 2]
    assert bool((z > 0.005).all() and (z < 0.06).all())


def test_held_out_split_draws_only_held_out_shapes():
    e = registry.make_env("visual-reorient", 4, "three-finger", seed=0, nthread=1,
                          objects="held-out")  # fmt: skip
    shapes = objects_mod.objects("all")
    assert {shapes[i].split for i in e.task.shape.tolist()} == {"held-out"}
    e.close()
    with pytest.raises(ValueError, match="objects must be one of"):
        VisualReorientConfig(objects="test")


def test_reward_terms_by_hand(env):
    task = env.task
    st = task.read(env.sim)
    n = env.num_envs
    task.target_quat[:] = torch.tensor([1.0, 0, 0, 0])
    a = 0.3
    st.obj_quat = torch.tensor([math.cos(a / 2), math.sin(a / 2), 0, 0]).expand(n, 4).clone()
    st.obj_pos = torch.zeros((n, 3))
    st.obj_pos[:, 2] = 0.03
    st.obj_pos[1, 0] = 0.07  # beyond the push radius
    st.obj_pos[2, 0] = 0.2  # beyond the drop radius
    st.tip_pos = torch.zeros((n, 3, 3))
    st.tip_pos[:, :, 2] = 0.02
    st.tip_pos[3, 0, 2] = 0.05  # above the object's centre
    st.tip_pos[4, :, 0] = 0.1
    st.on_table = torch.tensor([1.0, 0, 0, 0, 0, 0])
    st.joint_vel = torch.zeros((n, 9))
    st.joint_vel[5, 0] = 2.0
    st.joint_pos = torch.zeros((n, 9))
    task.ctrl = torch.zeros((n, 9))
    task.ctrl[5, 0] = 0.1
    t, angle = task.reward_terms(st)
    assert angle.tolist() == pytest.approx([0.3] * n, abs=1e-5)
    assert t["success"].tolist() == [1.0] * n
    assert t["rot"].tolist() == pytest.approx([1 / 0.4] * n, rel=1e-4)
    d2 = 3 * 0.01**2
    assert t["fingertip"].tolist() == pytest.approx(
        [-d2, -(d2 + 3 * 0.07**2), -(d2 + 3 * 0.2**2), -(2 * 0.01**2 + 0.02**2),
         -(d2 + 3 * 0.1**2), -d2], rel=1e-4)  # fmt: skip
    kp = float(task.kp[5, 0])
    assert t["energy"].tolist() == pytest.approx([0, 0, 0, 0, 0, -2.0 * kp * 0.1], rel=1e-5)
    assert t["pushed"].tolist() == [0, -1, -1, 0, 0, 0]
    assert t["drop"].tolist() == [0, 0, -1, 0, 0, 0]
    assert t["tip_height"].tolist() == [0, 0, 0, -1, 0, 0]
    assert t["table"].tolist() == [-1, 0, 0, 0, 0, 0]


def test_success_draws_a_new_target_and_drop_ends_the_episode():
    env = registry.make_env("visual-reorient", 6, "three-finger", seed=0, nthread=1,
                            preset_name="cpu")  # fmt: skip
    for _ in range(10):  # the objects settle on the table
        env.step(torch.zeros((6, env.num_actions)))
    task = env.task
    obj = env.state().obj_quat.clone()
    task.target_quat[0] = obj[0]  # world 0 is at its target
    o = task.obj_qadr
    env.sim.qpos[2, o] = 0.5  # world 2 leaves the workspace
    env.sim.forward(torch.tensor([2]))
    old = task.target_quat.clone()
    _, _, term, trunc, ex = env.step(torch.zeros((6, env.num_actions)))
    assert ex["metrics"]["targets_reached"][0] == 1
    assert not torch.equal(task.target_quat[0], old[0]) and not term[0]
    assert term[2] and ex["end_reason"][2] == EndReason.DROP
    assert task.episode_steps[2] == 0  # reset
    env.close()


def test_external_forces_are_applied_and_decay():
    cfg = PRESETS["paper"]
    e = registry.make_env("visual-reorient", 64, "three-finger", cfg, seed=0, nthread=1)
    task = e.task
    f = task.xfrc()[task.obj_body]
    share = float((f[:, :3].norm(dim=-1) > 0).float().mean())
    assert 0.05 < share < 0.45  # ~0.2 of the worlds get a new force
    mag = f[:, :3].norm(dim=-1)
    on = mag > 0
    torch.testing.assert_close(mag[on], 15.0 * task.mass[on], rtol=1e-5, atol=1e-7)
    before = f.clone()
    f2 = task.xfrc()[task.obj_body]
    decay = 0.99 ** (task.control_dt / 0.08)
    decayed = torch.isclose(f2, before * decay, rtol=1e-5, atol=1e-9).all(-1)
    renewed = torch.isclose(f2[:, :3].norm(dim=-1), 15.0 * task.mass, rtol=1e-5)
    assert bool((decayed | renewed).all()) and bool(decayed[on].any())
    e.step(torch.zeros((64, e.num_actions)))
    assert torch.allclose(e.sim.xfrc_applied[:, task.obj_body].float(), task.force, atol=1e-6)
    e.close()
    cpu = registry.make_env("visual-reorient", 2, "three-finger", seed=0, nthread=1,
                            preset_name="cpu")  # fmt: skip
    assert cpu.task.xfrc() == {}
    cpu.close()


def test_done_action_ends_the_episode():
    e = registry.make_env("visual-reorient", 2, "three-finger", seed=0, nthread=1,
                          done_action=True)  # fmt: skip
    assert e.num_actions == 10
    a = torch.zeros((2, 10))
    a[1, 9] = 1.0
    _, _, term, _, ex = e.step(a)
    assert term.tolist() == [False, True] and ex["end_reason"][1] == EndReason.FINISHED
    # declared far from its target (the targets start > 0.4 rad away): a failed target, so
    # that the curriculum's share of targets reached counts it
    m = ex["final_metrics"]
    assert m["angle_to_target"][1] > e.task.cfg.success_tolerance
    assert m["targets_failed"].tolist() == [0.0, 1.0] and m["targets_reached"][1] == 0
    e.close()


def test_done_hold_keeps_the_declaring_hand_still():
    e = registry.make_env("visual-reorient", 2, "three-finger", seed=0, nthread=1,
                          done_action=True, done_hold=True)  # fmt: skip
    task = e.task
    ctrl, target = task.ctrl.clone(), task.target.clone()
    a = torch.full((2, 10), 0.5)
    a[:, 9] = torch.tensor([-1.0, 1.0])  # world 1 declares done
    task.action_to_ctrl(a)
    assert not torch.allclose(task.ctrl[0], ctrl[0]) and not torch.allclose(
        task.target[0], target[0]
    )
    torch.testing.assert_close(task.ctrl[1], ctrl[1])
    torch.testing.assert_close(task.target[1], target[1])
    e.close()
    with pytest.raises(ValueError, match="done_hold=True needs done_action"):
        registry.make_env("visual-reorient", 2, "three-finger", seed=0, nthread=1,
                          done_hold=True)  # fmt: skip


def test_air_setting_withdraws_the_support():
    e = registry.make_env("visual-reorient", 8, "four-finger", seed=0, nthread=1,
                          setting="air", preset_name="cpu")  # fmt: skip
    task, sup = e.task, e.task.support_mocap
    # the support's top is at the object's lowest point: it starts resting, not falling
    top = e.sim.mocap_pos[:, sup, 2].float()
    torch.testing.assert_close(top, task.cfg.air_start_height + task.lowest)
    for _ in range(task.cfg.support_steps):
        e.step(torch.zeros((8, e.num_actions)))
    late = task.episode_steps >= task.cfg.support_steps
    assert bool(late.any())
    z = e.sim.mocap_pos[:, sup, 2]
    assert bool((z[late] < -0.5).all() and (z[~late] > -0.5).all())
    e.close()


def test_air_success_needs_the_hand_to_hold_the_object():
    # a target at the object's own orientation is reached at once where the hold rule is off;
    # with it, not while the support holds the object, nor while it falls from straight
    # fingers after the support is withdrawn
    n = 6
    reached = {}
    for rule in ("off", "speed", "tips"):
        kw = {"off": dict(air_hold_speed=0.0), "speed": {},
              "tips": dict(air_hold_speed=0.0, air_hold_tips=2)}[rule]  # fmt: skip
        e = registry.make_env("visual-reorient", n, "four-finger", seed=0, nthread=1,
                              setting="air", preset_name="cpu", **kw)  # fmt: skip
        zero = torch.zeros((n, e.num_actions))
        counts = []
        for k in (0, e.task.cfg.support_steps + 1):
            e.reset()
            for _ in range(k):
                e.step(zero)
            past = e.task.episode_steps >= e.task.cfg.support_steps
            assert bool(past.any()) == (k > 0)  # some worlds' objects are falling now
            e.task.target_quat[:] = e.state().obj_quat
            _, _, _, _, ex = e.step(zero)
            counts.append(int(ex["metrics"]["targets_reached"].sum()))
        reached[rule] = counts
        e.close()
    # (a world that already fell and restarted may have turned more than 0.4 rad in a step)
    assert reached["off"][0] == n and reached["off"][1] >= n // 2
    assert reached["speed"] == [0, 0] and reached["tips"] == [0, 0]
    for bad in (dict(air_hold_tips=-1), dict(air_hold_speed=-0.1)):
        with pytest.raises(ValueError, match="air_hold"):
            VisualReorientConfig(**bad)


def test_success_hold_steps_count_a_target_only_after_it_is_held():
    # the target set to the object's own orientation on the table: reached at once with the
    # rule off; with 3 steps, first at the third step within the tolerance (a resting object
    # stays there under zero actions), and a new target resets the count
    n = 4
    first = {}
    for hold in (1, 3):
        e = registry.make_env("visual-reorient", n, "three-finger", seed=0, nthread=1,
                              preset_name="cpu", success_hold_steps=hold)  # fmt: skip
        zero = torch.zeros((n, e.num_actions))
        e.reset()
        for _ in range(5):  # settle
            e.step(zero)
        k, reached = 0, torch.zeros(n, dtype=torch.bool)
        while not reached.any() and k < 5:
            k += 1
            e.task.target_quat[:] = e.state().obj_quat  # kept at the (resting) object's
            _, _, _, _, ex = e.step(zero)
            reached = ex["metrics"]["targets_reached"] > 0
        assert bool(reached.all())  # every world, at the same step
        first[hold] = k
        if hold > 1:  # it counted up to the hold, and the new targets restart it
            assert int(e.task.steps_within.sum()) == 0
        e.close()
    assert first == {1: 1, 3: 3}
    with pytest.raises(ValueError, match="success_hold_steps must be >= 1, got 0"):
        VisualReorientConfig(success_hold_steps=0)


def test_eval_summary_dwell_is_over_the_episodes_that_reached_the_tolerance():
    from dexrl.eval.visual_reorient_cli import summarise

    ep = {k: np.zeros(3) for k in ("success", "time_to_success", "targets", "final_angle",
                                   "end_reason", "episode_steps", "closest_angle")}  # fmt: skip
    ep.update(reached_any=np.array([1.0, 0.0, 1.0]), dwell=np.array([2.0, 0.0, 4.0]))
    assert summarise(ep)["dwell"] == 3.0
    ep["reached_any"][:] = 0
    assert math.isnan(summarise(ep)["dwell"])


def test_eval_records_each_episodes_first_target_angle():
    # targets drawn at U(max(tol + 0.05, θ/2), θ) from the reset orientation: every first
    # target's angle lies in that range, read at the reset, not after the policy moved
    from dexrl.envs.adapters import RslVecEnv
    from dexrl.eval.visual_reorient_cli import run_episodes, summarise

    class Zero:
        def __call__(self, obs):
            return torch.zeros(env.num_envs, env.num_actions)

        def reset(self, done):
            pass

    cfg = VisualReorientConfig(target_max_angle=0.8, max_episode_steps=5)
    env = RslVecEnv(registry.make_env("visual-reorient", 4, "three-finger", cfg, seed=3,
                                      nthread=1))  # fmt: skip
    try:
        ep = run_episodes(env, Zero(), 8)
    finally:
        env.close()
    a = ep["first_target_angle"]
    assert len(a) == 8 and np.all((a >= 0.45 - 1e-4) & (a <= 0.8 + 1e-4))
    assert len(set(np.round(a, 6))) == 8  # each episode its own target
    bands = summarise(ep)["first_target_by_angle"]
    assert [b["episodes"] for b in bands] == [8, 0, 0]


def test_gym_make_and_info():
    env = gym.make("dexrl/VisualReorient-v0", hand="three-finger", objects="held-out")
    obs, info = env.reset(seed=0)
    assert {"object_quat", "target_quat", "success", "declared_done"} <= set(info)
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert np.isfinite(r) and info["object_quat"].shape == (4,)
    env.close()


def test_render_shows_the_world_shape(env):
    img = env.render(1, width=64, height=48, camera="depth")
    assert img.shape == (48, 64, 3) and img.std() > 0
    m = env.sim.get_model(1)
    assert (
        m.geom_dataid[env.task.obj_geoms_np[0]]
        == env.task.table_np["geom_dataid"][int(env.task.variant[1]), 0]
    )
    assert isinstance(m, mujoco.MjModel)


def test_cli_train_eval_plot(tmp_path):
    from dexrl.cli import main

    rc = main(["train", "visual-reorient", "--run-dir", str(tmp_path), "--name", "t",
               "--iterations", "2", "--quiet", "--threads", "1", "--set", "num_envs=4",
               "--set", "num_steps_per_env=6", "--set", "rnn_type=none",
               "--set", "actor_hidden_dims=(16,)", "--set", "critic_hidden_dims=(16,)",
               "--set", "num_mini_batches=2", "--set", "num_learning_epochs=1",
               "--set", "max_episode_steps=8"])  # fmt: skip
    assert rc == 0
    run = tmp_path / "visual-reorient" / "t"
    meta = json.loads((run / "run.json").read_text())
    assert meta["hand"] == "three-finger" and meta["learner"] == "rsl-ppo"
    ev = ["--episodes", "2", "--seeds", "42", "--num-envs", "2", "--threads", "1"]
    assert main(["eval", str(run), *ev]) == 0
    res = json.loads((run / "eval" / "trained.json").read_text())
    assert res["all"]["episodes"] == 2 and 0 <= res["all"]["success"] <= 1
    # reached at some moment, said done or not: never less often than success
    assert res["all"]["success"] <= res["all"]["reached_any"] <= 1
    assert 0 <= res["all"]["closest_angle"] <= math.pi
    d = res["all"]["dwell"]  # steps within the tolerance, over the episodes that got there
    assert (math.isnan(d) and res["all"]["reached_any"] == 0) or d >= 1
    assert "at some moment" in (run / "eval" / "trained.md").read_text()
    assert sum(b["episodes"] for b in res["all"]["first_target_by_angle"]) == 2
    assert "first target's angle" in (run / "eval" / "trained.md").read_text()
    assert res["split"] == "train"
    per = res["objects"]  # per object, pooled over the seeds
    assert isinstance(per, dict) and sum(r["episodes"] for r in per.values()) == 2
    assert set(per) <= {s.name for s in objects_mod.objects("train")}
    assert "Per object" in (run / "eval" / "trained.md").read_text()
    assert main(["eval", str(run), *ev, "--policy", "random", "--objects", "held-out"]) == 0
    assert (run / "eval" / "random-held-out.json").is_file()
    assert len(res["episodes"]["final_angle"]) == 2 and len(res["episodes"]["object"]) == 2
    assert main(["plot", str(run)]) == 0
    assert (run / "plots" / "violin_orientation_error.png").is_file()
    assert main(["train", "visual-reorient", "--run-dir", str(tmp_path), "--name", "bad",
                 "--set", "objects=test"]) == 2  # fmt: skip
    assert not (tmp_path / "visual-reorient" / "bad").exists()


def test_synthetic_points_move_with_the_bodies_in_the_base_frame():
    from dexrl.tasks.visual_points import SOURCE_GOAL, SOURCE_HAND, SOURCE_OBJECT

    e = registry.make_env("visual-reorient", 3, "three-finger", seed=0, nthread=1,
                          obs="synthetic-points", points_noise=0.0, preset_name="cpu")  # fmt: skip
    task = e.task
    obs = e.get_observations()
    k, h = task.cfg.points_object, task.cfg.points_hand
    pts = obs["points"].view(3, h + 2 * k, 4)
    assert pts[0, :h, 3].eq(SOURCE_HAND).all() and pts[0, h : h + k, 3].eq(SOURCE_OBJECT).all()
    assert pts[0, h + k :, 3].eq(SOURCE_GOAL).all()
    st = e.state()
    H = task.cfg.scene.hand_height
    # the base frame: the hand upside down, H above the table (x, y, z) → (x, −y, H − z)
    centre = torch.stack((st.obj_pos[:, 0], -st.obj_pos[:, 1], H - st.obj_pos[:, 2]), -1)
    d = (pts[:, h : h + k, :3] - centre[:, None]).norm(dim=-1)
    radius = torch.tensor([s.radius for s in objects_mod.objects("all")])[task.shape]
    assert bool((d <= radius[:, None] + 1e-4).all())  # on the object
    tips = st.tip_pos
    tips_b = torch.stack((tips[..., 0], -tips[..., 1], H - tips[..., 2]), -1)
    near = (pts[:, None, :h, :3] - tips_b[:, :, None]).norm(dim=-1).amin(-1)
    assert bool((near < 0.0115).all())  # every fingertip sphere carries points
    # the goal cloud is the object's, moved to the goal position, when the target is the
    # object's orientation
    task.target_quat[:] = st.obj_quat
    pts = task.observe(st)["points"].view(3, h + 2 * k, 4)
    goal, obj = pts[:, h + k :, :3], pts[:, h : h + k, :3]
    torch.testing.assert_close(goal - goal.mean(1, keepdim=True), obj - obj.mean(1, keepdim=True),
                               atol=1e-5, rtol=0)  # fmt: skip
    assert obs["student"].shape == (3, 27)
    # the diagnostic group: the student's senses, then the object's pose and the target
    sp = obs["student_pose"]
    torch.testing.assert_close(sp[:, :27], obs["student"])
    torch.testing.assert_close(sp[:, 27:30], st.obj_pos)
    torch.testing.assert_close(sp[:, 30:34], st.obj_quat)
    # the other diagnostic: the senses and the pose label only (position, rotation to goal)
    sr = obs["student_relpose"]
    assert sr.shape == (3, 27 + 9)
    torch.testing.assert_close(sr[:, :27], obs["student"])
    torch.testing.assert_close(sr[:, 27:], obs["pose_label"])
    # the student's senses with the joint velocities and the target's clock, after a few
    # steps (the fingers move, the clock runs)
    for _ in range(3):
        obs, *_ = e.step(torch.rand(3, e.num_actions) * 2 - 1)
    st = e.state()
    sv, j = obs["student_vel"], st.joint_pos.shape[1]
    assert sv.shape == (3, 27 + j + 1)
    torch.testing.assert_close(sv[:, :27], obs["student"])
    assert st.joint_vel.abs().sum() > 0
    torch.testing.assert_close(sv[:, 27 : 27 + j], 0.1 * st.joint_vel)
    left = 1.0 - task.steps_on_target.float() / task.cfg.steps_per_target
    assert (left < 1).any()
    torch.testing.assert_close(sv[:, -1], left)
    e.close()


def test_synthetic_object_points_follow_the_world_scale():
    from dexrl.tasks.rotations import quat_conj, quat_rotate

    e = registry.make_env("visual-reorient", 4, "three-finger", seed=1, nthread=1,
                          obs="synthetic-points", points_noise=0.0, preset_name="paper")  # fmt: skip
    task = e.task
    assert len(set(task.scale.tolist())) > 1
    st = e.state()
    k, h = task.cfg.points_object, task.cfg.points_hand
    pts = task.observe(st)["points"].view(4, h + 2 * k, 4)[:, h : h + k, :3]
    H = task.cfg.scene.hand_height
    world = torch.stack((pts[..., 0], -pts[..., 1], H - pts[..., 2]), -1)
    q = quat_conj(st.obj_quat)[:, None].expand(-1, k, -1)
    local = quat_rotate(q, world - st.obj_pos[:, None])
    expect = task.clouds.object_local[task.shape] * task.scale[:, None, None]
    torch.testing.assert_close(local, expect, atol=2e-5, rtol=0)
    e.close()


def test_point_cloud_student_distils_from_a_teacher(tmp_path, capsys):
    """Stage 1 end to end on a tiny budget: a state teacher, then a PointNet + GRU student on
    the synthetic clouds by rsl_rl's DAgger, then the student evaluated and resumed."""
    from dexrl.cli import main

    common = ["--run-dir", str(tmp_path), "--quiet", "--threads", "1", "--iterations", "2",
              "--set", "max_episode_steps=8"]  # fmt: skip
    assert main(["train", "visual-reorient", "--name", "teacher", *common,
                 "--set", "num_envs=4", "--set", "num_steps_per_env=6", "--set", "rnn_type=none",
                 "--set", "actor_hidden_dims=(16,)", "--set", "critic_hidden_dims=(16,)",
                 "--set", "num_mini_batches=2", "--set", "num_learning_epochs=1"]) == 0  # fmt: skip
    teacher = tmp_path / "visual-reorient" / "teacher"
    student = ["train", "visual-reorient", "--name", "student", *common, "--learner",
               "rsl-distill", "--set", f"teacher={teacher}", "--set", "obs=synthetic-points",
               "--set", "point_group=points", "--set", "student_obs_group=student",
               "--set", "rnn_type=gru", "--set", "rnn_hidden_dim=16", "--set", "hidden_dims=(16,)",
               "--set", "point_features=(8,16)", "--set", "points_hand=16",
               "--set", "points_object=16", "--set", "num_envs=4",
               "--set", "num_steps_per_env=6", "--set", "gradient_length=3"]  # fmt: skip
    assert main(student) == 0
    run = tmp_path / "visual-reorient" / "student"
    rows = (run / "metrics.csv").read_text().splitlines()
    assert len(rows) == 3 and "loss_behavior" in rows[0]
    assert main(["train", "visual-reorient", "--resume", str(run), "--iterations", "1",
                 "--quiet", "--threads", "1"]) == 0  # fmt: skip
    ev = ["--episodes", "2", "--seeds", "42", "--num-envs", "2", "--threads", "1"]
    assert main(["eval", str(run), *ev]) == 0
    res = json.loads((run / "eval" / "trained.json").read_text())["all"]
    assert res["episodes"] == 2 and res["success"] <= res["reached_any"]
    # stage 2: rendered depth clouds, fine-tuned from the stage-1 student
    stage2 = ["obs=depth-points" if a == "obs=synthetic-points" else a for a in student]
    stage2[stage2.index("--name") + 1] = "stage2"
    stage2 += ["--set", "depth_points=16", "--set", "depth_width=16",
               "--set", f"init_student={run}"]  # fmt: skip
    assert main(stage2) == 0
    from dexrl.runs.lifecycle import Run

    # a missing or foreign init_student is refused before any folder is made
    bad = [x if x != f"init_student={run}" else f"init_student={tmp_path}/nope" for x in stage2]
    bad[bad.index("--name") + 1] = "bad"
    assert main(bad) == 2 and not (tmp_path / "visual-reorient" / "bad").exists()
    # a student in another setting than its teacher's: refused, naming both, no folder made
    air = [*student, "--set", "setting=air"]
    air[air.index("--name") + 1] = "air"
    assert main(air) == 2 and not (tmp_path / "visual-reorient" / "air").exists()
    assert "is a run of setting 'table', not 'air'" in capsys.readouterr().err
    a = Run.open(run).load_checkpoint()["student_state_dict"]
    b = Run.open(tmp_path / "visual-reorient" / "stage2").load_checkpoint()["student_state_dict"]
    assert a.keys() == b.keys() and not all(torch.equal(a[k], b[k]) for k in a)


def _depth_points_in_world(e):
    """The camera's and the hand's points of ``e``'s first observation, in the world."""
    task = e.task
    n_cam, n_hand = task.cfg.depth_points, task.cfg.points_hand
    pts = e.get_observations()["points"].view(e.num_envs, -1, 4)
    assert pts.shape[1] == n_cam + n_hand + task.cfg.points_object
    H = task.cfg.scene.hand_height

    def world(p):  # base frame → world: (x, y, z) → (x, −y, H − z)
        return torch.stack((p[..., 0], -p[..., 1], H - p[..., 2]), -1)

    return world(pts[:, :n_cam, :3]), world(pts[:, n_cam : n_cam + n_hand, :3])


def test_depth_points_back_project_onto_the_scene():
    """Stage 2: every rendered depth point lies on something a camera can see: the table
    top, the object or the hand (near its forward-kinematics points), never on the target
    marker (a picture for videos); and each world's object is seen."""
    e = registry.make_env("visual-reorient", 2, "three-finger", seed=0, nthread=1,
                          obs="depth-points", depth_noise=0.0, depth_dropout=0.0,
                          preset_name="cpu")  # fmt: skip
    task = e.task
    cam, hand = _depth_points_in_world(e)
    st = e.state()
    radius = torch.tensor([s.radius for s in objects_mod.objects("all")])[task.shape][:, None]
    on_table = cam[..., 2].abs() < 2e-3
    on_obj = (cam - st.obj_pos[:, None]).norm(dim=-1) <= radius + 1e-3
    on_marker = (cam - task.target_pos).norm(dim=-1) <= radius + 1e-3
    # 128 hand points lie ~3 cm apart on the base plate, the hand's largest surface
    on_hand = (cam[:, :, None] - hand[:, None]).norm(dim=-1).amin(-1) < 0.035
    assert bool(on_obj.any(-1).all())  # the camera sees each world's object
    assert not bool(on_marker.any())
    assert bool((on_table | on_obj | on_hand).all())
    e.close()


@pytest.mark.parametrize("setting", ["table", "air"])
def test_segmented_depth_points_are_the_objects(setting):
    """``depth_segment``: the camera's points that remain lie on the object, none on the
    table, the support or the hand, with the default depth noise and dropout; and the
    renderer's own segmentation (geom ids per pixel) agrees that the object's pixels are
    kept and the rest dropped."""
    from dexrl.tasks.visual_points import off_known_geoms

    hand = "three-finger" if setting == "table" else "four-finger"
    e = registry.make_env("visual-reorient", 3, hand, seed=1, nthread=1, setting=setting,
                          obs="depth-points", depth_segment=True, depth_width=120,
                          camera_fovy=25.0, preset_name="cpu")  # fmt: skip
    task = e.task
    cam, _ = _depth_points_in_world(e)
    st = e.state()
    radius = torch.tensor([s.radius for s in objects_mod.objects("all")])[task.shape][:, None]
    seen = cam.abs().sum((1, 2)) > 0  # a world whose object is hidden gives zeros
    assert bool(seen.any())
    dist = (cam - st.obj_pos[:, None]).norm(dim=-1)
    assert bool((dist[seen] <= radius[seen] + 8e-3).all())  # 2 mm noise, 4σ
    # against the renderer's segmentation of world 0, noise-free
    dc = task.depth
    depth, pos, rot = dc.render_depth(task.sim, 0)
    seg = mujoco.Renderer(dc.model, height=dc.height, width=dc.width)
    seg.enable_segmentation_rendering()
    seg.update_scene(dc.data, camera=dc.cam, scene_option=dc.scene_option)
    ids = seg.render()[..., 0].reshape(-1)
    seg.close()
    z = torch.as_tensor(depth.reshape(-1))
    valid = (z < dc.max_depth).numpy()
    pts = dc._to_world(dc.rays * z[:, None], pos, rot).numpy()
    kept = valid & off_known_geoms(dc.model, dc.data, dc.known, pts, dc.segment_margin)
    is_obj = np.isin(ids, np.flatnonzero(dc.model.geom_bodyid == task.obj_body))
    assert not bool((kept & ~is_obj).any())  # nothing but the object is kept
    # the margin (8 mm) takes the object's points near a fingertip or its support
    assert (kept & is_obj).sum() >= 0.8 * (valid & is_obj).sum()
    e.close()


def _tiny_point_student(tmp_path, iterations: int, *student_sets: str):
    """A tiny MLP teacher of visual-reorient and a tiny GRU point-cloud student of it, both
    trained by the CLI for ``iterations``; ``student_sets`` are the student's extra
    ``--set`` values. Returns the two run folders."""
    from dexrl.cli import main

    common = ["--run-dir", str(tmp_path), "--quiet", "--threads", "1", "--iterations",
              str(iterations), "--set", "max_episode_steps=8"]  # fmt: skip
    assert main(["train", "visual-reorient", "--name", "teacher", *common,
                 "--set", "num_mini_batches=1", "--set", "num_envs=2",
                 "--set", "num_steps_per_env=4", "--set", "rnn_type=none",
                 "--set", "actor_hidden_dims=(16,)", "--set", "critic_hidden_dims=(16,)",
                 "--set", "num_learning_epochs=1"]) == 0  # fmt: skip
    teacher = tmp_path / "visual-reorient" / "teacher"
    sets = [a for v in student_sets for a in ("--set", v)]
    assert main(["train", "visual-reorient", "--name", "student", *common, "--learner",
                 "rsl-distill", "--set", f"teacher={teacher}", "--set", "obs=synthetic-points",
                 "--set", "point_group=points", "--set", "student_obs_group=student",
                 "--set", "rnn_type=gru", "--set", "rnn_hidden_dim=8", "--set", "hidden_dims=(8,)",
                 "--set", "point_features=(8,)", "--set", "points_hand=8",
                 "--set", "points_object=8", "--set", "num_envs=2",
                 "--set", "num_steps_per_env=4", "--set", "gradient_length=2", *sets]) == 0  # fmt: skip
    return teacher, tmp_path / "visual-reorient" / "student"


def test_student_done_head_is_labelled_with_the_orientation_error(tmp_path):
    """With done_action, the teacher (wrapped) labels the student's last output with the env's
    tol − error; the student's env reads that output as its done action."""
    from dexrl.learners.point_student import MLPTeacherWithErrorLabel

    teacher, _ = _tiny_point_student(tmp_path, 1, "done_action=true", "done_label=true")
    from dexrl.learners import rsl_distill, rsl_ppo
    from dexrl.runs.lifecycle import Run

    run = Run.open(tmp_path / "visual-reorient" / "student")
    env = rsl_ppo.make_env(run, 2, 0, threads=1)
    alg = rsl_distill.make_distill(env, run.cfg.learner, Run.open(teacher).cfg.learner)
    assert isinstance(alg.teacher, MLPTeacherWithErrorLabel)
    obs = env.get_observations()
    labels = alg.teacher(obs)
    assert labels.shape == (2, 10)
    torch.testing.assert_close(labels[:, -1:], obs["aux"])
    st = env.task.read(env.sim)
    err = quat_angle(st.obj_quat, env.task.target_quat)
    torch.testing.assert_close(obs["aux"][:, 0], 0.4 - err)
    # done_label_clip: the same label, clipped; the actions are unchanged
    clipped = rsl_distill.make_distill(env, replace(run.cfg.learner, done_label_clip=0.05),
                                       Run.open(teacher).cfg.learner)  # fmt: skip
    clipped.teacher.load_state_dict(alg.teacher.state_dict())
    got = clipped.teacher(obs)
    torch.testing.assert_close(got[:, :-1], labels[:, :-1])
    torch.testing.assert_close(got[:, -1:], obs["aux"].clamp(-0.05, 0.05))
    assert (obs["aux"].abs() > 0.05).any()  # the clip acts on these states
    env.close()


def test_pose_label_is_the_position_and_the_rotation_against_the_goal():
    from dexrl.tasks.visual_reorient import POSE_LABEL_SCALE, pose_label

    pos = torch.tensor([[0.01, -0.02, 0.03], [0.0, 0.0, 0.05]])
    s = math.sqrt(0.5)
    rel = torch.tensor([[1.0, 0.0, 0.0, 0.0], [s, 0.0, 0.0, s]])  # identity; 90° about z
    lab = pose_label(pos, rel)
    torch.testing.assert_close(lab[:, :3], pos / POSE_LABEL_SCALE)
    torch.testing.assert_close(lab[0, 3:], torch.tensor([1.0, 0, 0, 0, 1, 0]))
    # 90° about z: x → y, y → −x
    torch.testing.assert_close(lab[1, 3:], torch.tensor([0.0, 1, 0, -1, 0, 0]), atol=1e-6, rtol=0)
    # the sign of the quaternion does not change the label (unlike the quaternion itself)
    torch.testing.assert_close(pose_label(pos, -rel), lab)


def test_student_pose_head_adds_its_loss_to_behaviour_cloning(tmp_path):
    """pose_weight > 0: a head on the point feature regresses the env's pose_label; its MSE
    joins the update's loss with that weight, its gradient reaches the point network, and the
    logged behaviour loss stays behaviour cloning alone."""
    import csv

    from dexrl.cli import main
    from dexrl.learners import rsl_distill, rsl_ppo
    from dexrl.runs.lifecycle import Run

    teacher, sdir = _tiny_point_student(tmp_path, 2, "pose_weight=2.0")
    rows = list(csv.DictReader(open(sdir / "metrics.csv")))
    assert all(float(r["loss_pose"]) > 0 and float(r["loss_behavior"]) > 0 for r in rows)
    run = Run.open(sdir)
    env = rsl_ppo.make_env(run, 2, 0, threads=1)
    alg = rsl_distill.make_distill(env, run.cfg.learner, Run.open(teacher).cfg.learner)
    rsl_distill.attach_pose_loss(alg, run.cfg.learner)
    obs = env.get_observations()
    assert obs["pose_label"].shape == (2, 9)
    student = alg.student
    actions, labels = student(obs), alg.teacher(obs)
    feat = student.encoder(obs["points"])
    want = (torch.nn.functional.mse_loss(actions, labels)
            + 2.0 * torch.nn.functional.mse_loss(student.pose_head(feat), obs["pose_label"]))  # fmt: skip
    loss = alg.loss_fn(actions, labels)
    torch.testing.assert_close(loss, want)
    loss.backward()
    assert student.pose_head[0].weight.grad.abs().sum() > 0
    assert student.encoder.mlp[0].weight.grad.abs().sum() > 0
    split = alg.loss_fn.split({"behavior": float(loss)})
    assert split["pose"] > 0
    torch.testing.assert_close(torch.tensor(split["behavior"]),
                               torch.nn.functional.mse_loss(actions, labels).detach())  # fmt: skip
    # the trained student loads for evaluation, its pose head with it
    model = rsl_distill.load_actor(run, env)
    assert hasattr(model, "pose_head")
    env.close()
    # exported (its pose head left out: it does not act), TorchScript and ONNX, each checked
    # against the model by the export itself
    assert main(["export", str(sdir), "--out", str(tmp_path / "exp")]) == 0
    assert (tmp_path / "exp" / "policy.pt").is_file()
    assert (tmp_path / "exp" / "policy.onnx").is_file()
    # a pose head needs a point network
    with pytest.raises(ValueError, match="pose_weight"):
        rsl_distill.Config(pose_weight=1.0)


def test_done_rule_and_slower_approach_act_on_the_estimate():
    """The rule's done action is ±1 by the estimate; the approach scales the clipped joint
    actions of the worlds whose estimate is within approach_angle, and no others; bad
    settings are refused by name before a run starts."""
    from dexrl.learners import rsl_distill
    from dexrl.learners.point_student import apply_done_rule

    def rot_z(a):
        c, s = math.cos(a), math.sin(a)
        return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    rel = torch.stack([rot_z(0.1), rot_z(0.5), rot_z(2.0)])
    out = torch.tensor([[3.0, -0.5, -1.0], [0.4, -2.0, 1.0], [3.0, 0.2, 1.0]])
    got = apply_done_rule(out, rel, "estimate", 0.3, approach_angle=0.6, approach_scale=0.5)
    want = torch.tensor([[0.5, -0.25, 1.0], [0.2, -0.5, -1.0], [3.0, 0.2, -1.0]])
    torch.testing.assert_close(got, want)
    # "learned" keeps the head's done entry; without approach_angle the joints are untouched
    got = apply_done_rule(out, rel, "learned", 0.3, approach_angle=0.6, approach_scale=0.5)
    torch.testing.assert_close(got[:, -1], out[:, -1])
    torch.testing.assert_close(apply_done_rule(out, rel, "learned", 0.3), out)
    with pytest.raises(ValueError, match="approach_scale"):
        rsl_distill.Config(approach_angle=0.5, approach_scale=0.0)
    with pytest.raises(ValueError, match="approach_angle=0.5 needs a point student"):
        rsl_distill.Config(approach_angle=0.5, approach_scale=0.5)


@pytest.mark.parametrize(
    "icp,rule", [(0, "learned"), (2, "learned"), (2, "estimate"), (2, "approach")]
)
def test_point_student_exports_to_torchscript_and_says_why_not_onnx(tmp_path, capsys, icp,
                                                                    rule):  # fmt: skip
    """A student with centred, per-source pooling and the principal-axes goal estimate (the
    shipped student's point network; refined by ICP with ``icp`` > 0): its TorchScript gives
    the model's actions step by step, its recurrent state kept inside and cleared by
    reset(); ONNX, which has no eigendecomposition, is refused with the reason and no file.
    The traced ICP slices the object's and the goal's points where the env puts them, not
    where the trace's zero input would. With ``done_rule=estimate`` the done action is ±1 by
    the encoder's own rotation estimate, in PyTorch and in the export alike, and with the
    slower approach ("approach") the export scales the same joint actions."""
    from dexrl.cli import main
    from dexrl.learners import rsl_distill, rsl_ppo
    from dexrl.learners.point_student import rotation_angle
    from dexrl.runs.lifecycle import Run

    done = ("done_action=true", "done_label=true", "done_rule=estimate", "done_angle=1.5")
    if rule == "approach":
        done += ("approach_angle=3.1", "approach_scale=0.5")
    _, sdir = _tiny_point_student(tmp_path, 1, "point_pooling=per-source",
                                  "point_centre_sources=true", "point_goal_rotation=true",
                                  f"point_goal_icp={icp}",
                                  *(done if rule != "learned" else ()))  # fmt: skip
    out = tmp_path / "exp"
    out.mkdir()
    (out / "policy.onnx").write_text("an earlier export")
    assert main(["export", str(sdir), "--out", str(out)]) == 0
    said = capsys.readouterr().out
    assert "no ONNX" in said and "point_goal_rotation" in said and "match PyTorch" in said
    assert not (out / "policy.onnx").exists()
    run = Run.open(sdir)
    env = rsl_ppo.make_env(run, 1, 3, threads=1)
    model = rsl_distill.load_actor(run, env)
    jit = torch.jit.load(str(out / "policy.pt"))
    obs = env.get_observations()
    if rule == "approach":  # the same student without the slower approach, in lockstep
        fast = copy.deepcopy(model)
        fast.approach_angle = 0.0
    for _ in range(4):
        with torch.inference_mode():
            ref = model(obs)
            got = jit(torch.cat([obs[g] for g in model.obs_groups], -1))
            unslowed = fast(obs) if rule == "approach" else None
        torch.testing.assert_close(got, ref)
        if rule != "learned":
            close = rotation_angle(model.encoder.last_goal_rotation) < 1.5
            torch.testing.assert_close(ref[:, -1], torch.where(close, 1.0, -1.0))
        if rule == "approach":  # every estimate is below 3.1 rad: every joint action is slowed
            torch.testing.assert_close(ref[:, :-1], unslowed[:, :-1].clamp(-1.0, 1.0) * 0.5)
            torch.testing.assert_close(ref[:, -1], unslowed[:, -1])
        obs, *_ = env.step(ref)
    # the same input twice: the kept state changes the second action; reset() clears it
    x = torch.cat([obs[g] for g in model.obs_groups], -1)
    jit.reset()
    first, second = jit(x), jit(x)
    assert not torch.allclose(first, second)
    jit.reset()
    torch.testing.assert_close(jit(x), first)
    env.close()
