"""HiFun: the FR3 + Sharpa Wave scene, the coordination env, the demonstrator, the DMP warm
start and the RLPD learner's loop (the algorithm itself: tests/test_rlpd_core.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dexrl.models import menagerie_files

needs_menagerie = pytest.mark.skipif(
    not all(menagerie_files.available(n) for n in ("franka_fr3", "sharpa_wave")),
    reason="needs the Menagerie FR3 and Sharpa Wave (set MENAGERIE_ROOT)",
)


def _episode(env, policy, seed):
    obs, info = env.reset(seed=seed)
    rows = []
    for _ in range(env.cfg.max_steps):
        obs, r, term, trunc, info = env.step(policy(env))
        rows.append((r, info))
        if term or trunc:
            break
    return rows


def test_config_and_env_arguments_are_checked():
    from dexrl.tasks import hifun as hf

    with pytest.raises(ValueError, match="perturbation"):
        hf.HiFunConfig(perturb=("earthquake",))
    with pytest.raises(ValueError, match="tau"):
        hf.HiFunConfig(tau=1.5)
    with pytest.raises(ValueError, match="whole number"):
        hf.HiFunConfig(control_hz=7.0)
    from dexrl.envs.hifun import HiFunEnv

    with pytest.raises(ValueError, match="unknown HiFun task 'juggle'"):
        HiFunEnv("juggle")
    with pytest.raises(ValueError, match="unknown hand 'shadow_hand'"):
        HiFunEnv("unscrew", hand="shadow_hand")


def test_rotation_vector_maps_invert():
    from dexrl.tasks.hifun import so3_exp, so3_log

    w = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(so3_log(so3_exp(w)), w, atol=1e-9)
    r = so3_exp(w)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)


@needs_menagerie
@pytest.mark.parametrize("task", ["trigger-press", "unscrew", "slot-retrieve"])
def test_demonstrator_succeeds_and_the_arm_alone_does_not(task):
    """The scripted human does each task with the shipped reference skill (kinesthetic
    replay), with R_task 1 on the terminal step; with the skill never activated the same arm
    motion leaves the part short of its threshold."""
    from dexrl.envs.hifun import HiFunEnv
    from dexrl.tasks import hifun as hf

    env = HiFunEnv(task)
    for seed in (0, 1):
        rows = _episode(env, hf.demonstrator, seed)
        r, info = rows[-1]
        assert info["success"] and r == 1.0 and info["reward_task"] == 1.0
        assert sum(x[0] for x in rows[:-1]) == 0.0  # the task reward is terminal
        assert info["activation_error"] < 0.01
        # r_mod: the penalty on every activated step before the success, the bonus on it
        mods = [x[1]["reward_mod"] for x in rows]
        assert mods[-1] == env.cfg.mod_bonus
        assert all(m in (0.0, -env.cfg.mod_penalty) for m in mods[:-1])
        assert any(m < 0 for m in mods)

    def arm_only(e):
        a = hf.demonstrator(e, hf.DemoConfig())
        a[6] = 0.0
        return a

    rows = _episode(env, arm_only, 0)
    assert not rows[-1][1]["success"] and len(rows) == env.cfg.max_steps
    assert all(x[1]["reward_mod"] == 0.0 for x in rows)
    env.close()


@needs_menagerie
def test_actions_move_the_grip_site_and_bad_actions_are_refused():
    from dexrl.envs.hifun import OBS_DIM, HiFunEnv

    env = HiFunEnv("trigger-press")
    obs, info = env.reset(seed=3)
    assert obs.shape == (OBS_DIM,) and np.isfinite(obs).all()
    p0 = env.grip_pos()
    for _ in range(3):
        env.step(np.array([0, 0, 1.0, 0, 0, 0, 0]))
    for _ in range(3):  # the position servos catch up
        env.step(np.zeros(7))
    dz = env.grip_pos()[2] - p0[2]
    assert dz == pytest.approx(0.03, abs=0.004)  # 3 steps × 1 cm
    with pytest.raises(ValueError, match="7 finite numbers"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="7 finite numbers"):
        env.step(np.array([0, 0, np.nan, 0, 0, 0, 0]))
    env.close()


@needs_menagerie
def test_perturbations_move_and_tighten_the_fixture():
    from dexrl.envs.hifun import HiFunEnv

    env = HiFunEnv("unscrew", perturb="displace,tighten")
    env.reset(seed=0)
    assert env.model.dof_frictionloss[env.part_dadr] == pytest.approx(
        env.part_friction * env.cfg.tighten_factor
    )
    start = env.data.mocap_pos[env.fixture_mocap].copy()
    for _ in range(16):
        _, _, _, _, info = env.step(np.zeros(7))
    assert info["perturbed"]
    moved = np.linalg.norm(env.data.mocap_pos[env.fixture_mocap] - start)
    assert moved == pytest.approx(env.cfg.displace, abs=1e-9)
    env.close()


@needs_menagerie
def test_the_shipped_reference_is_what_the_recorder_makes():
    """``dexrl/tasks/hifun_reference/<task>.json`` is the measured hand trajectory of the
    scripted demonstration (``python -m dexrl.tasks.hifun_record TASK`` rewrites it)."""
    from dexrl.tasks import hifun as hf
    from dexrl.tasks.hifun_record import record

    for task in ("trigger-press", "slot-retrieve"):
        shipped = hf.load_reference(task)
        fresh = record(task)
        assert shipped.joints == fresh.joints and len(shipped.joints) == 22
        np.testing.assert_allclose(shipped.theta, fresh.theta, atol=2e-5)
        np.testing.assert_allclose(shipped.force_max, fresh.force_max, atol=2e-4)


@needs_menagerie
def test_dmp_rollouts_reproduce_the_demonstration_from_new_starts():
    from dexrl.envs.hifun import HiFunEnv
    from dexrl.learners import rlpd
    from dexrl.learners.rlpd_core import ReplayBuffer

    env = HiFunEnv("trigger-press")
    demo = rlpd.record_demo(env, seed=0)
    assert demo["poses"].shape[1] == 7 and len(demo["alpha"]) == len(demo["poses"]) - 1
    buf = ReplayBuffer(env.observation_space.shape[0], 7, 2, 2000)
    out = rlpd.dmp_rollouts(env, demo, 3, 500, buf, multi_head=True)
    assert out["dmp_success"] >= 2 / 3
    batch = buf.sample(16, np.random.default_rng(0))
    assert batch["action"].abs().max() <= 1.0 and batch["rewards"].shape == (16, 2)
    # the "w/ Human" warm start: whole demonstrator episodes from the same starts
    buf = ReplayBuffer(env.observation_space.shape[0], 7, 2, 2000)
    out = rlpd.demonstration_rollouts(env, 2, 500, buf, multi_head=True)
    assert out["demo_success"] == 1.0 and len(buf) > 20
    alpha = buf.sample(len(buf), np.random.default_rng(0))["action"][:, 6]
    assert set(np.unique(alpha.numpy()).round(3)) <= {-1.0, 1.0}  # the demonstrator's α ∈ {0, 1}
    env.close()


def test_table_rows_name_the_ablation():
    from types import SimpleNamespace

    from dexrl.eval.hifun_cli import row_name
    from dexrl.learners import rlpd
    from dexrl.learners.rlpd_core import RLPDConfig

    def name(**kw):
        return row_name(SimpleNamespace(cfg=SimpleNamespace(learner=rlpd.Config(**kw)), name="r"))

    assert name() == "HiFun (ours): RLPD coordination, multi-head, kinesthetic-replay skill (r)"
    assert "warm start from demonstrations" in name(warm_start="demonstrations")
    assert "no interventions" in name(interventions=False)
    assert "uniform intervention weights" in name(
        agent=RLPDConfig(intervention_weighting="uniform"))  # fmt: skip
    assert "single-head" in name(multi_head=False)


def test_learner_config_is_checked():
    from dexrl.learners import rlpd

    with pytest.raises(ValueError, match="unknown HiFun task"):
        rlpd.Config(task="juggle")
    with pytest.raises(ValueError, match="total_steps"):
        rlpd.Config(total_steps=0)
    with pytest.raises(ValueError, match="warm_start must be one of"):
        rlpd.Config(warm_start="human")
    cfg = rlpd.Config(multi_head=False)
    assert cfg.agent_config().heads == ("task",)
    assert rlpd.rewards_of({"reward_task": 1.0, "reward_mod": -0.02}, False).tolist() == [
        pytest.approx(0.98)
    ]
    a = np.array([0.1, 0, 0, 0, 0, 0, 0.25], dtype=np.float32)
    np.testing.assert_allclose(rlpd.to_env(rlpd.to_agent(a)), a, atol=1e-6)


@needs_menagerie
def test_train_resume_eval_and_export_from_the_cli(tmp_path):
    from dexrl import cli
    from dexrl.runs.lifecycle import Run

    root = str(tmp_path)
    tiny = ["--set", "dmp_rollouts=2", "--set", "pretrain_steps=5", "--set", "eval_episodes=1",
            "--set", "eval_every=1000", "--set", "agent.num_critics=2",
            "--set", "agent.hidden_dims=[32,32]", "--set", "agent.batch_size=16",
            "--set", "agent.utd_ratio=1"]  # fmt: skip
    args = ["train", "hifun", "--task", "slot-retrieve", "--seed", "3", "--threads", "1",
            "--run-dir", root, "--name", "t", "--timesteps", "6", "--quiet", *tiny]  # fmt: skip
    assert cli.main(args) == 0
    run = Run.open(tmp_path / "hifun" / "t")
    assert run.cfg.learner.task == "slot-retrieve"
    ck = run.load_checkpoint()
    assert ck["steps"] == 6 and ck["warm"]
    assert (run.dir / "checkpoints" / "buffers.npz").is_file()
    assert cli.main(["train", "hifun", "--resume", str(run.dir), "--timesteps", "9",
                     "--quiet"]) == 0  # fmt: skip
    assert run.load_checkpoint()["steps"] == 9
    assert cli.main(["eval", str(run.dir), "--trials", "1", "--perturb-trials", "0"]) == 0
    assert (run.dir / "eval" / "hifun_table.md").is_file()
    assert cli.main(["export", str(run.dir)]) == 0
    assert (run.dir / "export" / "hifun_actor.pt").is_file()
    assert cli.main(["train", "hifun", "--hand", "shadow_hand", "--run-dir", root]) == 2


@needs_menagerie
def test_hand_skill_env_rewards_tracking_force_and_success():
    """Kinesthetic replay (δθ = 0) does the nominal chuck; the reward is the seed's (a
    tracking cost on the measured angles, the clipped force, the success bonus)."""
    from dexrl.envs.hifun import HandSkillEnv
    from dexrl.tasks import hifun as hf

    env = HandSkillEnv("unscrew", skill_cfg=hf.SkillConfig(tighten=(1.0, 1.0)))
    obs, _ = env.reset(seed=1)
    assert obs.shape == env.observation_space.shape and env.coord.skill_step == 0
    rewards = []
    for _ in range(env.skill_cfg.max_steps):
        obs, r, term, trunc, info = env.step(np.zeros(22))
        rewards.append(r)
        if term or trunc:
            break
    assert term and info["success"]
    assert rewards[-1] > env.skill_cfg.success_bonus - 1.0  # the bonus on the last step
    assert info["force"] > 0 and info["track_error"] >= 0
    with pytest.raises(ValueError, match="22 finite numbers"):
        env.step(np.zeros(7))
    env.close()


@needs_menagerie
def test_skill_stage_trains_and_a_coordination_run_uses_the_frozen_skill(tmp_path):
    from dexrl import cli
    from dexrl.learners import rlpd
    from dexrl.runs.lifecycle import Run

    root = str(tmp_path)
    small = ["--set", "eval_episodes=1", "--set", "eval_every=1000", "--threads", "1",
             "--run-dir", root, "--quiet"]  # fmt: skip
    assert cli.main(["train", "hifun", "--task", "unscrew", "--stage", "skill", "--name", "s",
                     "--timesteps", "5", "--set", "skill_demos=1",
                     "--set", "skill_agent.hidden_dims=[32,32]", *small]) == 0  # fmt: skip
    skill_run = tmp_path / "hifun" / "s"
    assert Run.open(skill_run).load_checkpoint()["steps"] == 5
    with pytest.raises(ValueError, match="skill run"):
        rlpd.load_actor(Run.open(skill_run))
    assert cli.main(["train", "hifun", "--task", "unscrew", "--name", "c", "--timesteps", "2",
                     "--set", f"skill_run={skill_run}", "--set", "dmp_rollouts=1",
                     "--set", "pretrain_steps=1", "--set", "agent.hidden_dims=[32,32]",
                     *small]) == 0  # fmt: skip
    run = Run.open(tmp_path / "hifun" / "c")
    assert run.load_checkpoint()["skill"]["from"] == str(skill_run)
    env = rlpd.make_env(run)
    assert env.skill.__class__.__name__ == "ResidualSkill"
    env.close()


@needs_menagerie
def test_flat_baseline_env_demonstrator_and_training(tmp_path):
    """The flat env takes [Δx, 22 hand targets]; the flat demonstrator does the task in it;
    a tiny flat run trains (one critic head) and evaluates beside the reference rows."""
    from dexrl import cli
    from dexrl.envs.hifun import FlatHiFunEnv
    from dexrl.runs.lifecycle import Run
    from dexrl.tasks import hifun as hf

    env = FlatHiFunEnv("slot-retrieve")
    assert env.action_space.shape == (28,)
    demo = hf.FlatDemonstrator()
    env.reset(seed=2)
    for _ in range(env.cfg.max_steps):
        _, r, term, trunc, info = env.step(demo(env))
        if term or trunc:
            break
    assert term and info["success"] and math.isnan(info["activation_error"])
    with pytest.raises(ValueError, match="28 finite numbers"):
        env.step(np.zeros(7))
    env.close()
    root = str(tmp_path)
    assert cli.main(["train", "hifun", "--task", "slot-retrieve", "--name", "f", "--seed", "1",
                     "--set", "flat=true", "--set", "dmp_rollouts=1", "--set", "pretrain_steps=2",
                     "--set", "eval_episodes=1", "--set", "agent.hidden_dims=[32,32]",
                     "--timesteps", "3", "--threads", "1", "--run-dir", root, "--quiet"]) == 0  # fmt: skip
    run = Run.open(tmp_path / "hifun" / "f")
    assert run.load_checkpoint()["agent"]["act_dim"] == 28
    # the BC baseline: demonstrations and BC only, no online phase
    assert cli.main(["train", "hifun", "--task", "slot-retrieve", "--name", "bc", "--seed", "1",
                     "--set", "flat=true", "--set", "bc_demos=2", "--set", "bc_steps=5",
                     "--set", "eval_episodes=1", "--set", "agent.hidden_dims=[32,32]",
                     "--threads", "1", "--run-dir", root, "--quiet"]) == 0  # fmt: skip
    bc = Run.open(tmp_path / "hifun" / "bc")
    assert bc.load_checkpoint()["bc_demos"] == 2
    assert cli.main(["eval", str(run.dir), "--rows", str(bc.dir), "--trials", "1",
                     "--perturb-trials", "0"]) == 0  # fmt: skip
    table = (run.dir / "eval" / "hifun_table.md").read_text()
    assert "flat RLPD" in table and "BC on 2 scripted" in table
    assert "scripted demonstrator" in table
