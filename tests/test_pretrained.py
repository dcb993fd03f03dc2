"""dexrl.pretrained: shipped policies (names, load, make_env/reset/act), `dexrl eval
pretrained:NAME`, and shipping a run into a package folder."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

import dexrl.pretrained as pretrained
from dexrl.pretrained import ship as ship_mod

TEST = "test/reorient-tiny"


@pytest.fixture(scope="module")
def policy():
    return pretrained.load(TEST)


@pytest.fixture(scope="module")
def env(policy):
    e = policy.make_env()
    yield e
    e.close()


def test_names_lists_the_test_policy():
    names = pretrained.names()
    assert TEST in names
    assert names == sorted(names)
    d = pretrained.folder(TEST)
    assert (d / "run.json").is_file() and (d / "checkpoints" / "latest.pt").is_file()
    total = sum(f.stat().st_size for f in d.rglob("*") if f.is_file())
    assert total < 200_000
    assert "mechanism test" in pretrained.card(TEST)


def test_unknown_name_lists_the_valid_ones():
    with pytest.raises(KeyError) as e:
        pretrained.folder("reorient/no-such-policy")
    assert TEST in e.value.args[0]
    with pytest.raises(KeyError):
        pretrained.load("../test")
    with pytest.raises(ValueError):
        pretrained.check_name("../x")
    assert pretrained.check_name("reorient/shadow-like") == "reorient/shadow-like"


def test_load_fields(policy):
    assert policy.name == TEST
    assert policy.task == "reorient" and policy.hand == "shadow-like"
    assert policy.learner == "rsl-ppo"
    assert policy.run.task == "reorient"
    assert policy.checkpoint_info["iteration"] == 2
    assert policy.obs_groups == ["policy"]
    # trained with a curriculum; evaluated on the protocol
    assert policy.run.cfg.task.curriculum_step > 0
    assert policy.task_config.curriculum_step == 0.0
    assert policy.task_config.target_max_angle == math.pi


def test_make_env_act_reset(policy, env):
    cfg = env.unwrapped.batch_env.cfg
    assert cfg.curriculum_step == 0.0 and cfg.target_max_angle == math.pi
    assert env.action_space.shape == (policy.action_dim,)
    obs, _ = env.reset(seed=1)
    policy.reset()
    a = policy.act(obs)
    assert a.dtype == np.float32 and a.shape == env.action_space.shape
    assert env.action_space.contains(a)
    policy.reset()
    assert np.array_equal(policy.act(obs), a)  # deterministic after reset
    policy.reset()
    assert np.array_equal(policy.act(obs["policy"]), a)  # the policy array alone
    policy.reset()
    for _ in range(20):
        obs, reward, terminated, truncated, _ = env.step(policy.act(obs))
        assert np.isfinite(reward)
        if terminated or truncated:
            obs, _ = env.reset()
            policy.reset()
    assert env.action_space.contains(policy.act(obs))


def test_act_refuses_bad_observations(policy):
    with pytest.raises(ValueError, match="one env"):
        policy.act(np.zeros((2, policy.obs_dims["policy"]), np.float32))
    with pytest.raises(ValueError, match="lacks"):
        policy.act({"critic": np.zeros(policy.obs_dims["critic"], np.float32)})


def test_make_env_overrides(policy):
    e = policy.make_env(weights__dist=0.0)
    try:
        assert e.unwrapped.batch_env.cfg.weights["dist"] == 0.0
        assert e.unwrapped.batch_env.cfg.target_max_angle == math.pi
    finally:
        e.close()
    with pytest.raises(ValueError, match="trained for hand"):
        policy.make_env(hand="some-other-hand")


def test_sb3_policy_loads_like_a_shipped_one(tmp_path):
    """A pen-spinning run (SB3) loads through the same API as a shipped policy."""
    from dexrl.cli import main

    rc = main(["train", "pen-spin", "--hand", "shadow-like", "--run-dir", str(tmp_path),
               "--name", "p", "--timesteps", "128", "--quiet", "--set", "n_steps=64",
               "--set", "batch_size=32", "--set", "n_epochs=1"])  # fmt: skip
    assert rc == 0
    policy = pretrained.load_folder(tmp_path / "pen-spin" / "p")
    env = policy.make_env()
    obs, _ = env.reset(seed=0)
    policy.reset()
    a = policy.act(obs)
    assert a.shape == env.action_space.shape and np.array_equal(a, policy.act(obs))
    env.step(a)
    env.close()


def test_cli_eval_pretrained(tmp_path, monkeypatch):
    from dexrl import cli

    monkeypatch.chdir(tmp_path)
    argv = ["eval", f"pretrained:{TEST}", "--episodes", "2", "--num-envs", "2", "--seeds", "1"]
    assert cli.main(argv) == 0
    assert (
        tmp_path / "runs" / "pretrained" / "test-reorient-tiny" / "eval" / "trained.csv"
    ).is_file()


def test_ship_round_trip(tmp_path, monkeypatch):
    src = pretrained.folder(TEST)  # a run-like folder serves as the run
    run_dir = tmp_path / "run"
    shutil.copytree(src, run_dir)
    (run_dir / "card.md").unlink()
    (run_dir / "metrics.csv").write_text("iteration,reward\n1,0.5\n")
    (run_dir / "tb").mkdir()  # not shipped
    root = tmp_path / "pkg"
    dest = ship_mod.ship(run_dir, "reorient/copy", "# copy\n\nA copy.", root=root)
    assert dest == root / "reorient" / "copy"
    assert pretrained.names(root) == ["reorient/copy"]
    shipped = sorted(p.relative_to(dest).as_posix() for p in dest.rglob("*") if p.is_file())
    assert shipped == ["card.md", "checkpoints/latest.pt", "metrics.csv", "run.json"]
    assert (dest / "checkpoints/latest.pt").read_bytes() == (
        src / "checkpoints/latest.pt"
    ).read_bytes()
    assert pretrained.card("reorient/copy", root).startswith("# copy")
    with pytest.raises(FileExistsError):
        ship_mod.ship(run_dir, "reorient/copy", "x", root=root)
    with pytest.raises(ValueError, match="inside"):
        ship_mod.ship(run_dir, "reorient/copy/deeper", "x", root=root, check=False)
    with pytest.raises(ValueError, match="contain"):
        ship_mod.ship(run_dir, "reorient", "x", root=root, check=False)
    monkeypatch.setattr(ship_mod, "MAX_BYTES", 1000)
    with pytest.raises(ValueError, match="limit"):
        ship_mod.ship(run_dir, "reorient/big", "x", root=root, check=False)
    monkeypatch.undo()
    # the command line: a stub card, --force replaces
    argv = [str(run_dir), "reorient/copy", "--root", str(root), "--force", "--no-check"]
    assert ship_mod.main(argv) == 0
    assert "TODO" in pretrained.card("reorient/copy", root)
    assert ship_mod.main([str(tmp_path / "nothing"), "reorient/x", "--root", str(root)]) == 2
    assert pretrained.names(root) == ["reorient/copy"]  # no staging folders left behind
    assert not [p for p in (root / "reorient").iterdir() if p.name.startswith(".")]
    p = pretrained.load("reorient/copy", root)
    p.reset()
    a = p.act({"policy": np.zeros(p.obs_dims["policy"], np.float32)})
    assert a.shape == (p.action_dim,) and np.all(np.abs(a) <= 1)


def _menagerie(*names):
    from dexrl.models import menagerie_files

    return pytest.mark.skipif(not all(menagerie_files.available(n) for n in names),
                              reason=f"needs the Menagerie {', '.join(names)} (MENAGERIE_ROOT)")  # fmt: skip


@_menagerie("shadow_hand")
def test_the_shipped_pen_spinning_policy_twirls_the_pen():
    policy = pretrained.load("pen-spin/shadow_hand")
    env = policy.make_env()
    obs, _ = env.reset(seed=123)
    policy.reset()
    for _ in range(400):
        obs, reward, terminated, truncated, info = env.step(policy.act(obs))
        if terminated or truncated:
            break
    env.close()
    assert info["is_success"] and info["rotation"] >= 2.9, info["rotation"]


@_menagerie("universal_robots_ur5e", "shadow_dexee")
def test_the_shipped_grasping_policy_picks_an_object():
    policy = pretrained.load("grasp/three-finger")
    assert policy.task == "grasp" and policy.hand == "three-finger"
    env = policy.make_env(scenario="large-sphere")
    obs, info = env.reset(seed=10_001)
    wins = 0
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(policy.act(obs))
        wins += int(reward)
        if terminated or truncated:
            break
    env.close()
    assert wins >= 2, info


def _hifun_episodes(policy, seeds) -> list[dict]:
    """The last ``info`` of one episode of a shipped HiFun policy per seed."""
    env = policy.make_env()
    out = []
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        for _ in range(env.unwrapped.cfg.max_steps):
            obs, reward, terminated, truncated, info = env.step(policy.act(obs))
            if terminated or truncated:
                break
        out.append(info)
    env.close()
    return out


@_menagerie("franka_fr3", "sharpa_wave")
def test_the_shipped_hifun_policy_presses_the_trigger():
    policy = pretrained.load("hifun/trigger-press")
    assert policy.task == "hifun" and policy.hand == "sharpa_wave" and policy.action_dim == 7
    infos = _hifun_episodes(policy, (10_000, 10_001))
    assert all(i["success"] for i in infos), infos


@_menagerie("franka_fr3", "sharpa_wave")
def test_the_shipped_hifun_policy_pulls_the_handle_out():
    (info,) = _hifun_episodes(pretrained.load("hifun/slot-retrieve"), (10_002,))
    assert info["success"] and info["part"] >= 0.12, info


@_menagerie("franka_fr3", "sharpa_wave")
def test_the_shipped_hifun_policy_turns_the_chuck():
    infos = _hifun_episodes(pretrained.load("hifun/unscrew"), (10_000, 10_001, 10_002))
    assert sum(i["success"] for i in infos) >= 2, infos


def test_the_shipped_rotate_z_policy_turns_the_cube():
    """pretrained:rotate-z/shadow-like turns the cube about +z well beyond random actions,
    over the same 100 steps of the same 8 worlds."""
    import torch

    from dexrl.eval import play
    from dexrl.learners import rsl_ppo

    run, _ = pretrained.open_target("pretrained:rotate-z/shadow-like")
    cfg = pretrained.eval_task_config(run.cfg.task)
    turned = {}
    for who in ("trained", "random"):
        env = rsl_ppo.make_env(run, 8, 42, threads=1, task_cfg=cfg)
        actor = play.make_actor(run, who, env, 42)
        obs, total = env.get_observations(), torch.zeros(8)
        with torch.inference_mode():
            for _ in range(100):
                obs, _, _, ex = env.step(actor(obs))
                total += ex["metrics"]["angvel_z"] * env.control_dt
        env.close()
        turned[who] = float(total.mean())
    assert turned["trained"] > 0.3 and turned["trained"] > 3 * max(turned["random"], 0.05)


def test_the_shipped_reorientation_policy_reaches_targets():
    """pretrained:reorient/shadow-like, on the protocol's config (uniform SO(3) targets, not
    the curriculum's), reaches far more consecutive targets than random actions in the same
    32 episodes of the same 32 worlds, counted by the protocol's own episode loop (1.88 per
    episode here, measured, against random's 0.00; 1.88 on the protocol's 3 × 100)."""
    from dexrl.eval import play
    from dexrl.eval import reorient as ev
    from dexrl.learners import rsl_ppo

    run, _ = pretrained.open_target("pretrained:reorient/shadow-like")
    cfg = pretrained.eval_task_config(run.cfg.task)
    assert cfg.target_max_angle == pytest.approx(math.pi)
    mean = {}
    for who in ("trained", "random"):
        env = rsl_ppo.make_env(run, 32, 42, threads=1, task_cfg=cfg)
        ep = ev.run_episodes(env, play.make_actor(run, who, env, 42), 32)
        env.close()
        mean[who] = float(np.mean(ep["consecutive_successes"]))
    assert mean["trained"] > 0.8 and mean["trained"] > 10 * max(mean["random"], 0.03)


@pytest.mark.parametrize("hand, setting", [("three-finger", "table"), ("four-finger", "air")])
def test_the_shipped_visual_student_acts_on_held_out_objects(hand, setting):
    """pretrained:visual-dexterity/<hand>-<setting>, a point-cloud student (rsl-distill),
    loads without its teacher and acts in the held-out-object env it was not trained on; its
    teacher ships beside it, trained in the same setting."""
    import numpy as np

    name = f"visual-dexterity/{hand}-{setting}"
    policy = pretrained.load(name)
    assert policy.learner == "rsl-distill" and policy.hand == hand
    assert policy.run.cfg.task.scene.setting == setting
    assert policy.obs_groups == ["points", "student"]
    env = policy.make_env(objects="held-out")
    try:
        obs, info = env.reset(seed=0)
        policy.reset()
        for _ in range(5):
            action = policy.act(obs)
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
    finally:
        env.close()
    assert action.shape == (policy.action_dim,)
    assert "declared_done" in info and np.isfinite(info["angle_to_target"])
    # it reads its point cloud: the same step with the object's points moved acts otherwise
    policy.reset()
    moved = dict(obs, points=obs["points"].copy())
    pts = moved["points"].reshape(-1, 4)
    pts[pts[:, 3].round() == 1, :3] += 0.02
    assert not np.allclose(policy.act(obs), (policy.reset(), policy.act(moved))[1])
    teacher = pretrained.load(f"{name}-teacher")
    assert teacher.learner == "rsl-ppo" and teacher.obs_groups == ["policy"]
    assert teacher.hand == hand and teacher.run.cfg.task.scene.setting == setting
