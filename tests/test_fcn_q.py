"""The FCN grasp Q-learner: rotation equivariance, targets, replay, learning, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dexrl.learners import fcn_q as fq
from dexrl.models import menagerie_files

needs_menagerie = pytest.mark.skipif(
    not all(
        menagerie_files.available(n)
        for n in ("universal_robots_ur5e", "shadow_dexee", "robotiq_2f85")
    ),  # fmt: skip
    reason="needs the Menagerie UR5e, DEX-EE and 2F-85 (set MENAGERIE_ROOT)",
)
S = 224


def _scene(rows=slice(60, 90), cols=slice(120, 180), size=S):
    h = torch.zeros(1, size, size)
    h[0, rows, cols] = 0.05
    c = torch.zeros(1, size, size, 3, dtype=torch.uint8)
    c[0, rows, cols, 0] = 200
    return c, h


def test_q_maps_turn_with_the_scene():
    """A scene turned 90° counter-clockwise (seen from above; image rows point to −y) has the
    Q-maps of the original turned with it and shifted by 4 rotations (4 × 22.5° = 90°): the
    rotation index k means the same world yaw k · 22.5° as the env's."""
    torch.manual_seed(0)
    net = fq.GraspFCN("small", 16).eval()
    c, h = _scene()
    with torch.no_grad():
        q = net(c, h)[0]
        q2 = net(torch.rot90(c, 1, (1, 2)), torch.rot90(h, 1, (1, 2)))[0]
    assert q.shape == (16, S, S)
    for k in (0, 3, 9):
        a, b = torch.rot90(q[k], 1, (0, 1)).flatten(), q2[(k + 4) % 16].flatten()
        assert torch.corrcoef(torch.stack((a, b)))[0, 1] > 0.99
    # and one rotation's map from q_at is the same as from the full forward
    one = net.q_at(c, h, torch.tensor([5]))[0]
    assert torch.allclose(one, q[5], atol=1e-5)


def test_double_dqn_targets_and_terminal_steps():
    cfg = fq.PRESETS["cpu"]
    learner = fq.Learner(cfg)
    c, h = _scene()
    c2, h2 = torch.cat((c, c)), torch.cat((h, h))
    with torch.no_grad():
        q_online = learner.net(c2, h2)
        rot, row, col = fq.greedy(q_online[0])
        expected = learner.target.q_at(c, h, torch.tensor([rot]))[0, row, col]
    y = learner.targets(c2, h2, [1.0, 0.0], [True, False], q_online)
    assert y[0] == pytest.approx(1.0)  # terminal: no bootstrap
    assert y[1] == pytest.approx(cfg.gamma * float(expected), rel=1e-4)


def test_replay_priorities_and_random_object_actions():
    rep = fq.Replay(3, S, alpha=1.0)
    obs = {"color": np.zeros((S, S, 3), np.uint8), "depth": np.zeros((S, S), np.float32)}
    for i in range(4):
        rep.add(obs, (i, 1, 2), float(i % 2), obs, False)
    assert rep.n == 3 and rep.i == 1 and rep.action[0].tolist() == [3, 1, 2]
    rep.update(np.array([0, 1, 2]), np.array([0.0, 0.0, 5.0]))
    picks = rep.sample(200, np.random.default_rng(0))
    assert (picks == 2).mean() > 0.95
    height = np.zeros((S, S), np.float32)
    height[10:12, 20:23] = 0.04
    rng = np.random.default_rng(1)
    for _ in range(20):
        rot, r, c = fq.random_object_action(height, rng, 0.01)
        assert 0 <= rot < 16 and 10 <= r < 12 and 20 <= c < 23


def test_bad_learner_settings_are_refused():
    with pytest.raises(ValueError, match="trunk must be 'small' or 'densenet121'"):
        fq.Config(trunk="resnet")
    with pytest.raises(ValueError, match="unknown scenario 'pile'"):
        fq.Config(scenario="pile")
    with pytest.raises(ValueError, match="epsilon must be in"):
        fq.Config(epsilon=1.5)


def test_the_network_learns_where_grasps_succeed():
    """Q-learning on a synthetic bandit (reward 1 only for grasps on the block, γ = 0): after
    some steps the greedy grasp lands on the block (a 64-cell map: the network is fully
    convolutional)."""
    torch.manual_seed(0)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small convolutions: more threads only contend
    cfg = fq.Config(trunk="small", optimizer="adam", learning_rate=1e-3, gamma=0.0)
    learner = fq.Learner(cfg)
    n = 64
    c, h = _scene(slice(40, 52), slice(8, 22), size=n)
    rng = np.random.default_rng(0)
    on_block = lambda r, col: 40 <= r < 52 and 8 <= col < 22  # noqa: E731
    for _ in range(120):
        acts = np.stack([(rng.integers(16), rng.integers(n), rng.integers(n)) for _ in range(2)]
                        + [(rng.integers(16), rng.integers(40, 52), rng.integers(8, 22))])  # fmt: skip
        y = torch.tensor([float(on_block(a[1], a[2])) for a in acts])
        learner.train_step(c.repeat(3, 1, 1, 1), h.repeat(3, 1, 1), acts, y)
    torch.set_num_threads(threads)
    rot, r, col = fq.Actor(learner.net).act({"color": c[0].numpy(), "depth": h[0].numpy()})
    assert on_block(r, col), (r, col)


@needs_menagerie
def test_train_resume_eval_and_export_from_the_cli(tmp_path):
    from dexrl import cli
    from dexrl.runs.common import read_metrics

    root = str(tmp_path)
    args = ["train", "grasp", "--gripper", "two-finger", "--scenario", "cube",
            "--timesteps", "10", "--run-dir", root, "--name", "g", "--quiet", "--threads", "1"]  # fmt: skip
    assert cli.main(args) == 0
    run = tmp_path / "grasp" / "g"
    assert read_metrics(run)[-1]["attempts"] == 10
    meta = json.loads((run / "run.json").read_text())
    assert meta["hand"] == "two-finger" and meta["config"]["learner"]["scenario"] == "cube"
    assert list((run / "tb").rglob("events.out.tfevents*"))
    assert cli.main(["train", "grasp", "--resume", str(run), "--timesteps", "20", "--quiet"]) == 0
    rows = read_metrics(run)
    assert rows[-1]["attempts"] == 20 and len(rows) == 2
    assert cli.main(["eval", str(run), "--trials", "2", "--scenarios", "cube"]) == 0
    assert "random grasps on object pixels" in (run / "eval" / "table1.md").read_text()
    assert cli.main(["export", str(run)]) == 0
    net = torch.jit.load(str(run / "export" / "grasp_fcn.pt"))
    q = net(torch.zeros(1, S, S, 3, dtype=torch.uint8), torch.zeros(1, S, S))
    assert q.shape == (1, 16, S, S)
    assert cli.main(["train", "grasp", "--hand", "shadow_hand", "--run-dir", root]) == 2
    # shipped, it loads and acts on the env's observation
    from dexrl import pretrained
    from dexrl.pretrained.ship import ship

    dest = ship(run, "test/grasp-tiny", "# tiny\n", root=tmp_path / "pkg")
    policy = pretrained.load_folder(dest, "test/grasp-tiny")
    assert policy.task == "grasp" and policy.hand == "two-finger"
    obs = {"color": np.zeros((S, S, 3), np.uint8), "depth": np.zeros((S, S), np.float32)}
    action = policy.act(obs)
    assert action.dtype == np.int64 and action.shape == (3,) and 0 <= action[0] < 16
    with pytest.raises(ValueError, match="observation dict"):
        policy.act(np.zeros(3))
