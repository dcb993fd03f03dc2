import math
from dataclasses import replace

import pytest
import torch

from dexrl.envs.core import EndReason
from dexrl.envs.reorient import ReorientVecEnv
from dexrl.models import hands
from dexrl.tasks import rotations
from dexrl.tasks.reorient import ReorientConfig, target_position


def _axis_angle(axis, angle):
    axis = torch.tensor(axis, dtype=torch.float64)
    axis = axis / axis.norm()
    return torch.cat([torch.tensor([math.cos(angle / 2)]), math.sin(angle / 2) * axis])


@pytest.mark.parametrize("angle", [0.0, 0.1, 0.4, 1.0, 2.5, math.pi])
def test_quat_angle_known_values(angle):
    a = _axis_angle([1, 2, 3], 0.7)
    b = rotations.quat_mul(_axis_angle([0, 0, 1], angle), a)
    assert rotations.quat_angle(b, a).item() == pytest.approx(angle, abs=1e-6)
    # q and −q are the same orientation (the erratum's missing absolute value)
    assert rotations.quat_angle(-b, a).item() == pytest.approx(angle, abs=1e-6)


def test_quat_angle_never_exceeds_pi_and_random_quats_are_unit():
    g = torch.Generator().manual_seed(0)
    q1, q2 = rotations.random_quat(1000, g), rotations.random_quat(1000, g)
    assert torch.allclose(q1.norm(dim=-1), torch.ones(1000, dtype=q1.dtype))
    ang = rotations.quat_angle(q1, q2)
    assert (ang >= 0).all() and (ang <= math.pi + 1e-9).all()
    # uniform on SO(3): the mean angle between random orientations is π/2 + 2/π
    assert ang.mean().item() == pytest.approx(math.pi / 2 + 2 / math.pi, abs=0.05)


def test_quat_rotate():
    q = _axis_angle([0, 0, 1], math.pi / 2)
    v = rotations.quat_rotate(q, torch.tensor([1.0, 0, 0], dtype=torch.float64))
    assert torch.allclose(v, torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), atol=1e-9)


def test_target_position_rule_by_hand():
    h = hands.get("shadow-like")
    b = h.finger_bases
    # Σ DoA_f x_f / Σ DoA_f with the palm DoA at x = 0
    x = (
        5 * b["thumb"][0]
        + 3 * b["index"][0]
        + 3 * b["middle"][0]
        + 3 * b["ring"][0]
        + 3 * b["little"][0]
        + 1 * 0.0
    ) / 18
    # over the distal palm: a quarter cube side short of the mean knuckle line, a quarter side
    # above resting on the palm
    y = (b["index"][1] + b["middle"][1] + b["ring"][1] + b["little"][1]) / 4 - 0.01
    assert target_position(h) == pytest.approx((x, y, 0.03))
    assert 0.02 < y < 0.04
    # SVH puts 6 of its 9 DoA in thumb, index and middle: further toward the thumb (+x)
    s = hands.get("svh-like").finger_bases
    x_svh = (
        2 * s["thumb"][0] + 2 * s["index"][0] + 2 * s["middle"][0] + s["ring"][0] + s["little"][0]
    ) / 9
    assert target_position(hands.get("svh-like"))[0] == pytest.approx(x_svh)
    assert x_svh > x > 0


def _env(**cfg):
    return ReorientVecEnv(4, "shadow-like", ReorientConfig(**cfg), seed=0, nthread=1)


def _state(env, pos, quat):
    st = env.state()
    st.obj_pos = torch.tensor(pos, dtype=torch.float32).expand(4, 3).clone()
    st.obj_quat = torch.tensor(quat, dtype=torch.float32).expand(4, 4).clone()
    return st


def test_reward_terms_by_hand():
    env = _env()
    t = env.task
    t.target_quat[:] = torch.tensor([1.0, 0, 0, 0])
    tp = t.target_pos
    q = _axis_angle([1, 0, 0], 1.0).float()
    st = _state(env, (tp + torch.tensor([0.03, 0.0, 0.04])).tolist(), q.tolist())
    terms, _ = t.reward_terms(st)
    w = t.weights
    assert w["dist"] * terms["dist"][0].item() == pytest.approx(-10 * 0.05, rel=1e-5)
    assert terms["rot"][0].item() == pytest.approx(1 / (1.0 + 0.1), rel=1e-5)
    assert terms["success"][0].item() == 0
    # within 0.4 rad: success (+250), and reaching it draws a new target
    q = _axis_angle([0, 1, 0], 0.3).float()
    st = _state(env, tp.tolist(), q.tolist())
    t.steps_on_target[:] = 10
    res = t.evaluate(st, env.generator)
    term = res.terminated
    assert t.weights["success"] * res.terms["success"][0].item() == 250.0
    assert res.terms["rot"][0].item() == pytest.approx(1 / 0.4, rel=1e-4)
    assert (t.steps_on_target == 0).all() and (t.consecutive_successes == 1).all()
    assert not torch.allclose(t.target_quat[0], torch.tensor([1.0, 0, 0, 0]))
    assert not term.any()


def test_progress_term_is_the_decrease_of_the_angle_and_ignores_new_targets():
    env = _env(weights=dict(ReorientConfig().weights, progress=10.0))
    t = env.task
    t.target_quat[:] = torch.tensor([1.0, 0, 0, 0])
    t.remember_angle(
        _state(env, t.target_pos.tolist(), _axis_angle([1, 0, 0], 1.5).tolist()).obj_quat
    )
    res = t.evaluate(
        _state(env, t.target_pos.tolist(), _axis_angle([1, 0, 0], 1.2).tolist()), env.generator
    )
    assert res.terms["progress"][0].item() == pytest.approx(0.3, abs=1e-5)
    # turning away costs; reaching a target draws a new one, and the next step pays only the
    # change measured against the new target (never the jump to it)
    res = t.evaluate(
        _state(env, t.target_pos.tolist(), _axis_angle([1, 0, 0], 0.3).tolist()), env.generator
    )
    assert res.terms["progress"][0].item() == pytest.approx(0.9, abs=1e-5)
    assert (t.consecutive_successes == 1).all()
    res = t.evaluate(
        _state(env, t.target_pos.tolist(), _axis_angle([1, 0, 0], 0.3).tolist()), env.generator
    )
    assert res.terms["progress"].abs().max().item() < 1e-5
    # a stored config from before the term loads with the term off
    old = {k: v for k, v in ReorientConfig().weights.items() if k != "progress"}
    assert _env(weights=old).task.weights["progress"] == 0.0
    with pytest.raises(ValueError, match="exactly the terms"):
        ReorientConfig(weights={**old, "spin": 1.0})


def test_drop_and_timeout_terminate_with_penalties():
    env = _env()
    t = env.task
    t.target_quat[:] = torch.tensor([0.0, 1.0, 0, 0])  # 180° away: no success
    low = (t.start_z[0] - 0.11).item()
    st = _state(env, [0.0, 0.0, low], [1.0, 0, 0, 0])
    res = t.evaluate(st, env.generator)
    assert res.terminated.all() and (res.reason == EndReason.DROP).all()
    assert t.weights["drop"] * res.terms["drop"][0].item() == -50.0
    assert res.terms["timeout"][0].item() == 0.0  # a drop is not also a timeout
    env = _env(steps_per_target=3)
    t = env.task
    t.target_quat[:] = torch.tensor([0.0, 1.0, 0, 0])
    st = _state(env, [0.0, 0.0, 0.03], [1.0, 0, 0, 0])
    for i in range(3):
        res = t.evaluate(st, env.generator)
        assert res.terminated.all() == (i == 2)
    assert (res.reason == EndReason.TIMEOUT).all()
    assert t.weights["timeout"] * res.terms["timeout"][0].item() == -25.0


def test_dist_weight_zero_is_the_ablation():
    w = dict(ReorientConfig().weights, dist=0.0)
    env = _env(weights=w)
    st = _state(env, [0.1, 0.1, 0.1], [1.0, 0, 0, 0])
    res = env.task.evaluate(st, env.generator)
    assert (res.terms["dist"] < 0).all() and env.task.weights["dist"] == 0.0
    # through the env: the weighted term is 0
    _, _, _, extras = env.step(torch.zeros(4, env.num_actions))
    assert (extras["reward_terms"]["dist"] == 0).all()


def test_reset_posture_rule():
    env = _env()
    t = env.task
    init = t.sample_reset(torch.arange(4), torch.Generator().manual_seed(1))
    q = init.qpos[:, : t.joint_lo.numel()]
    # q = κ·[q_min + ε(q_max − q_min)] with ε in [0, 1], κ = 0.2 (followers from drivers)
    lo = torch.maximum(0.2 * t.joint_lo, t.joint_lo)  # κ·q_min clipped to the range (erratum)
    hi = 0.2 * t.joint_hi
    assert (q >= lo - 1e-6).all() and (q <= hi + 1e-6).all()
    assert (q >= t.joint_lo - 1e-6).all()


def test_grasp_reset_and_relative_actions():
    env = _env(reset_posture="grasp", action_mode="relative")
    t = env.task
    init = t.sample_reset(torch.arange(4), torch.Generator().manual_seed(1))
    span = t.ctrl_hi - t.ctrl_lo
    assert (init.ctrl - t.grasp_ctrl).abs().le(0.1 * span + 1e-6).all()
    # the cube starts at the target position (± 0.01 m)
    pos = init.qpos[:, t.joint_lo.numel() : t.joint_lo.numel() + 3]
    assert (pos - t.target_pos).abs().max() <= 0.01 + 1e-6
    before = t.ctrl.clone()
    after = t.action_to_ctrl(torch.ones(4, t.num_actions))
    step = torch.minimum(before + 1 / 24, t.ctrl_hi) - before
    assert torch.allclose(after - before, step, atol=1e-6)


def test_policy_velocities_give_the_actor_the_critics_velocities():
    plain, fast = _env(), _env(policy_velocities=True)
    for env in (plain, fast):
        env.reset()
        for _ in range(3):  # let the cube and the fingers move
            env.step(torch.rand(4, env.num_actions) * 2 - 1)
    p, vp, c = plain.observe()["policy"], fast.observe()["policy"], fast.observe()["critic"]
    j = fast.task.joint_lo.numel()
    assert vp.shape[1] == p.shape[1] + j + 6
    # the added values are the critic's joint velocities and cube velocities, scaled alike
    st = fast.state()
    extra = vp[:, p.shape[1] :]
    assert torch.allclose(extra[:, :j], 0.1 * st.joint_vel)
    assert torch.allclose(extra[:, j : j + 3], st.obj_linvel)
    assert torch.allclose(extra[:, j + 3 :], 0.1 * st.obj_angvel)
    assert extra.abs().sum() > 0
    # the critic still holds the whole policy group and its own extras
    assert c.shape[1] - vp.shape[1] == plain.observe()["critic"].shape[1] - p.shape[1]


def test_the_target_is_shown_in_the_cubes_hemisphere():
    """q and −q are one orientation: the observation is the same for either sign of the target
    or of the cube, and the relative quaternion's w is ≥ 0 (what training's turned targets
    show the actor), also for the protocol's uniform targets."""
    env = _env()
    env.reset()
    for _ in range(3):
        env.step(torch.rand(4, env.num_actions) * 2 - 1)
    t = env.task
    obs = env.observe()
    t.target_quat = -t.target_quat
    flipped = env.observe()
    for g in ("policy", "critic"):
        torch.testing.assert_close(flipped[g], obs[g])
    st = env.state()
    st.obj_quat = -st.obj_quat
    j, f = t.joint_lo.numel(), t.num_fingers
    rel = slice(j + 3 * f + 3, j + 3 * f + 7)  # after joints, fingertips and the offset
    torch.testing.assert_close(t.observe(st)["policy"][:, rel], obs["policy"][:, rel])
    assert (obs["policy"][:, rel][:, 0] >= 0).all()
    # the task's own target (rewards, success, info) keeps its sign
    torch.testing.assert_close(t.info(env.state())["target_quat"], t.target_quat)


def test_bad_config_is_refused():
    with pytest.raises(ValueError, match="weights"):
        ReorientConfig(weights=dict(ReorientConfig().weights, dist=-10))
    with pytest.raises(ValueError, match="weights must name"):
        ReorientConfig(weights={"dist": 1.0})
    with pytest.raises(ValueError, match="action_mode"):
        ReorientConfig(action_mode="torque")
    with pytest.raises(ValueError, match="action_ema"):
        ReorientConfig(action_ema=0)


def test_target_curriculum_draws_near_targets_and_widens():
    env = ReorientVecEnv(
        64, "svh-like", ReorientConfig(target_max_angle=0.8, curriculum_step=0.2), nthread=1
    )
    t = env.task
    g = torch.Generator().manual_seed(0)
    cur = rotations.random_quat(64, g, dtype=torch.float32)
    ang = rotations.quat_angle(t.sample_targets(cur, g), cur)
    assert (ang >= 0.45 - 1e-4).all() and (ang <= 0.8 + 1e-4).all()
    few = {"metrics/targets_reached": 0.01, "metrics/targets_failed": 0.09}
    assert t.curriculum(few)["target_max_angle"] == pytest.approx(0.8)  # unchanged
    many = {"metrics/targets_reached": 0.09, "metrics/targets_failed": 0.01}
    out = t.curriculum(many)
    assert out["target_max_angle"] == pytest.approx(1.0) and out["targets_reached"] == 0.9
    assert t.state_dict() == {"target_max_angle": pytest.approx(1.0), "curriculum_hist": []}
    t.target_max_angle = math.pi  # the protocol: uniform on SO(3)
    ang = rotations.quat_angle(t.sample_targets(cur, g), cur)
    assert ang.mean().item() == pytest.approx(math.pi / 2 + 2 / math.pi, abs=0.25)


def test_curriculum_window_pools_iterations_and_resumes():
    cfg = ReorientConfig(target_max_angle=0.8, curriculum_step=0.1, curriculum_threshold=0.3,
                         curriculum_window=3)  # fmt: skip
    t = ReorientVecEnv(4, "svh-like", cfg, nthread=1).task
    lucky = {"metrics/targets_reached": 0.5, "metrics/targets_failed": 0.5}
    poor = {"metrics/targets_reached": 0.1, "metrics/targets_failed": 0.9}
    # one lucky iteration among poor ones does not widen the range (it would with window 1)
    for stats in (poor, lucky, poor):
        out = t.curriculum(stats)
    assert out["target_max_angle"] == pytest.approx(0.8)
    assert out["targets_reached_window"] == pytest.approx(0.7 / 3)
    state = t.state_dict()
    fresh = ReorientVecEnv(4, "svh-like", cfg, nthread=1).task
    fresh.load_state_dict(state)  # a resumed run keeps its pool
    for task in (t, fresh):
        out = task.curriculum(lucky)  # (0.5 + 0.1 + 0.5) / 3 > 0.3: widened, the pool restarts
        assert out["target_max_angle"] == pytest.approx(0.9)
        assert task.state_dict()["curriculum_hist"] == []
        assert task.curriculum(lucky)["target_max_angle"] == pytest.approx(0.9)  # a new pool


def test_curriculum_is_not_judged_until_the_clocks_settle_after_a_reset():
    cfg = ReorientConfig(target_max_angle=0.8, curriculum_step=0.1, steps_per_target=160)
    t = ReorientVecEnv(4, "svh-like", cfg, nthread=1).task
    lucky = {"metrics/targets_reached": 0.5, "metrics/targets_failed": 0.5}
    for since in (0, 64, 128):  # windows that start within 160 steps of the reset
        out = t.curriculum(lucky, since_reset=since)
        assert out["target_max_angle"] == pytest.approx(0.8) and out["targets_reached"] == 0.5
        assert math.isnan(out["targets_reached_window"])
    assert t.curriculum(lucky, since_reset=192)["target_max_angle"] == pytest.approx(0.9)
    assert t.curriculum(lucky)["target_max_angle"] == pytest.approx(1.0)  # no clock: judged


def test_keep_easy_target_sampling_keeps_near_targets_while_widening():
    cfg = ReorientConfig(target_max_angle=2.0, curriculum_step=0.1)
    env = ReorientVecEnv(256, "svh-like", cfg, nthread=1)
    easy = ReorientVecEnv(256, "svh-like", replace(cfg, target_sampling="keep-easy"), nthread=1)
    g = torch.Generator().manual_seed(1)
    cur = rotations.random_quat(256, g, dtype=torch.float32)
    upper = rotations.quat_angle(env.task.sample_targets(cur, g), cur)
    kept = rotations.quat_angle(easy.task.sample_targets(cur, g), cur)
    assert upper.min() >= 1.0 - 1e-4  # upper half: [θ_max/2, θ_max]
    assert kept.min() >= 0.45 - 1e-4 and kept.max() <= 2.0 + 1e-4
    assert 0.2 < (kept < 1.0).float().mean() < 0.5  # (1.0 − 0.45) / (2.0 − 0.45) ≈ 0.35
    with pytest.raises(ValueError, match="target_sampling"):
        ReorientConfig(target_sampling="hard-first")


def test_toward_quat_stops_on_the_geodesic_at_the_lookahead():
    g = torch.Generator().manual_seed(3)
    cur = rotations.random_quat(512, g, dtype=torch.float64)
    tgt = rotations.random_quat(512, g, dtype=torch.float64)
    way = rotations.toward_quat(cur, tgt, 0.8)
    full = rotations.quat_angle(tgt, cur)
    far = full > 0.8
    # a far target: the waypoint is 0.8 rad from the cube and the rest of the way to the target
    assert torch.allclose(
        rotations.quat_angle(way[far], cur[far]), torch.tensor(0.8, dtype=torch.float64)
    )
    rest = rotations.quat_angle(tgt[far], way[far])
    assert torch.allclose(rest, full[far] - 0.8, atol=1e-9)
    assert torch.equal(way[~far], tgt[~far])  # a near target is shown as it is
    # q and −q: the shorter way round either way
    assert torch.allclose(
        rotations.quat_angle(rotations.toward_quat(cur, -tgt, 0.8), way),
        torch.zeros(512, dtype=torch.float64),
        atol=1e-6,
    )


def test_target_lookahead_shows_the_actor_a_waypoint_and_the_critic_the_target():
    base = ReorientConfig(target_max_angle=math.pi)
    plain = ReorientVecEnv(8, "svh-like", base, seed=5, nthread=1)
    look = ReorientVecEnv(8, "svh-like", replace(base, target_lookahead=0.5), seed=5, nthread=1)
    a, b = plain.get_observations(), look.get_observations()
    assert torch.equal(a["critic"], b["critic"])  # the critic keeps the true target
    task = look.task
    st = task.read(look.sim)
    shown = rotations.toward_quat(st.obj_quat, task.target_quat, 0.5)
    far = rotations.quat_angle(st.obj_quat, task.target_quat) > 0.5
    assert far.any() and not torch.equal(a["policy"][far], b["policy"][far])
    assert torch.equal(a["policy"][~far], b["policy"][~far])
    # the actor's target slots hold the waypoint (4 values before the last action and ctrl)
    k = look.num_actions + task.ctrl.shape[1]
    assert torch.allclose(b["policy"][:, -k - 4 : -k], shown)
    with pytest.raises(ValueError, match="target_lookahead"):
        ReorientConfig(target_lookahead=0.0)


def test_pose_term_and_ctrl_at_limit_follow_the_joint_targets():
    """weights.pose: 0 at the grasp posture, −(2·Δ/range)² averaged over the actuators away
    from it; ctrl_at_limit counts targets parked at a limit (what a stalled policy does)."""
    cfg = ReorientConfig(reset_posture="grasp", grasp_noise=0.0, action_mode="relative",
                         weights={**ReorientConfig().weights, "pose": 0.5})  # fmt: skip
    env = ReorientVecEnv(4, "shadow-like", cfg, seed=0, nthread=1)
    task = env.task
    terms, _ = task.reward_terms(task.read(env.sim))
    assert torch.allclose(terms["pose"], torch.zeros(4), atol=1e-6)
    assert not task.ctrl_at_limit().any()
    for _ in range(60):  # every target driven up by 1/24 of a radian per step: to the top
        _, _, _, extras = env.step(torch.ones(4, env.num_actions))
    assert task.ctrl_at_limit().float().mean() > 0.9
    want = -(2 * (task.ctrl - task.grasp_ctrl) / (task.ctrl_hi - task.ctrl_lo)).square().mean(-1)
    terms, _ = task.reward_terms(task.read(env.sim))
    torch.testing.assert_close(terms["pose"], want)
    assert (terms["pose"] < -0.3).all()
    assert "metrics/ctrl_at_limit" in extras["log"]
    with pytest.raises(ValueError):
        ReorientConfig(weights={**ReorientConfig().weights, "posture": 1.0})


def test_relative_leak_pulls_the_joint_targets_back_to_the_grasp():
    """relative_leak: ctrl ← ctrl + step·a − leak·(ctrl − grasp); with a = 0 each target's
    distance from the grasp posture shrinks by (1 − leak) per step, and at a = 1 it settles at
    step / leak above it (or at the limit, whichever is nearer)."""
    cfg = ReorientConfig(reset_posture="grasp", grasp_noise=0.0, action_mode="relative",
                         relative_leak=0.1)  # fmt: skip
    env = ReorientVecEnv(4, "shadow-like", cfg, seed=0, nthread=1)
    t = env.task
    t.ctrl = t.ctrl_lo.expand_as(t.ctrl).clone()  # every target parked at its lower limit
    dev0 = t.ctrl - t.grasp_ctrl
    t.action_to_ctrl(torch.zeros(4, t.num_actions))
    torch.testing.assert_close(t.ctrl - t.grasp_ctrl, 0.9 * dev0)
    for _ in range(200):
        t.action_to_ctrl(torch.ones(4, t.num_actions))
    want = torch.minimum(t.grasp_ctrl + cfg.relative_step / cfg.relative_leak, t.ctrl_hi)
    torch.testing.assert_close(t.ctrl, want.expand_as(t.ctrl), atol=1e-4, rtol=0)
    # the default is the pure integrator: nothing pulls a parked target back
    plain = ReorientVecEnv(4, "shadow-like", replace(cfg, relative_leak=0.0), seed=0, nthread=1)
    p = plain.task
    p.ctrl = p.ctrl_lo.expand_as(p.ctrl).clone()
    p.action_to_ctrl(torch.zeros(4, p.num_actions))
    torch.testing.assert_close(p.ctrl, p.ctrl_lo.expand_as(p.ctrl))
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="relative_leak"):
            ReorientConfig(relative_leak=bad)


def test_relative_margin_keeps_the_joint_targets_near_the_joints():
    """relative_margin: every joint target stays within the margin of its joint's position as
    last read, also while the policy pushes every finger into the cube for many steps; without
    it the targets of blocked joints run far past their joints (the squeeze)."""
    m = 0.2
    cfg = ReorientConfig(reset_posture="grasp", grasp_noise=0.0, action_mode="relative",
                         relative_margin=m)  # fmt: skip
    env = ReorientVecEnv(4, "shadow-like", cfg, seed=0, nthread=1)
    plain = ReorientVecEnv(4, "shadow-like", replace(cfg, relative_margin=0.0), seed=0, nthread=1)
    env.reset()
    plain.reset()
    for _ in range(40):
        q_before = env.task.act_pos.clone()
        env.step(torch.ones(4, env.num_actions))
        assert (env.task.ctrl - q_before <= m + 1e-5).all()
        plain.step(torch.ones(4, plain.num_actions))
    t, p = env.task, plain.task
    q = t.read(env.sim).joint_pos[:, t.act_joint]
    qp = p.read(plain.sim).joint_pos[:, p.act_joint]
    assert ((t.ctrl - q).abs() <= m + 0.05).all()  # the joints moved a little since
    assert (p.ctrl - qp).abs().max() > 2 * m  # blocked joints, targets at the limit
    assert not p.cfg.relative_margin and p.act_pos is None  # off: nothing cached
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="relative_margin"):
            ReorientConfig(relative_margin=bad)


def test_reset_cache_records_held_states_and_resets_worlds_from_them():
    """reset_cache_size: worlds that have held the cube for reset_cache_min_steps are recorded
    (one world in 64 per step); once a quarter full, resets start from recorded states (joint
    and cube positions and velocities, joint targets) with a new target from the cached cube;
    evaluation configs turn it off."""
    from dexrl.pretrained import eval_task_config

    cfg = ReorientConfig(reset_posture="grasp", action_mode="relative", reset_cache_size=32,
                         reset_cache_prob=1.0, reset_cache_min_steps=3)  # fmt: skip
    env = ReorientVecEnv(64, "shadow-like", cfg, seed=0, nthread=1)
    t, cache = env.task, env.task.reset_cache
    assert t.cache_per_step == 1
    zero = torch.zeros(64, env.num_actions)
    for _ in range(2):
        env.step(zero)
    assert cache.count == 0  # nobody has held the cube for 3 steps yet
    env.step(zero)
    st = env.state()
    j = t.joint_lo.numel()
    row = cache.rows[0]
    match = (st.joint_pos - row[:j]).abs().amax(-1) < 1e-6
    assert cache.count == 1 and match.sum() == 1
    w = int(match.nonzero()[0, 0])
    torch.testing.assert_close(row[2 * j : 2 * j + 7], torch.cat((st.obj_pos[w], st.obj_quat[w])))
    torch.testing.assert_close(row[2 * j + 13 :], t.ctrl[w])
    for _ in range(7):
        env.step(zero)
    assert cache.count == 8  # a quarter of 32: resets now come from the cache
    ids = torch.arange(4)
    env.reset_rows(ids)
    st = env.state()
    cached = cache.rows[: cache.count]
    for i in ids.tolist():
        hit = (cached[:, :j] - st.joint_pos[i]).abs().amax(-1) < 1e-5
        assert hit.any(), "a reset row is not a cached state"
        r = cached[hit][0]
        torch.testing.assert_close(t.ctrl[i], r[2 * j + 13 :])
        torch.testing.assert_close(st.obj_angvel[i], r[2 * j + 10 : 2 * j + 13])
        assert t.episode_steps[i] == 0 and t.start_z[i] == t.start_pos[2]
    assert t.cached_start[:4].all() and not t.cached_start[4:].any()
    # the protocol's config has no cache
    assert eval_task_config(cfg).reset_cache_size == 0
    assert (
        ReorientVecEnv(4, "shadow-like", eval_task_config(cfg), nthread=1).task.reset_cache is None
    )
    for bad in ({"reset_cache_size": -1}, {"reset_cache_prob": 1.5}):
        with pytest.raises(ValueError, match="reset_cache"):
            ReorientConfig(**bad)
