"""The reorientation CLI end to end on a tiny budget: train → resume → eval → plot → export."""

from __future__ import annotations

import csv
import json
import math

import pytest
import torch

from dexrl.cli import main

TINY = [
    "--set", "num_envs=4",
    "--set", "num_steps_per_env=6",
    "--set", "rnn_hidden_dim=8",
    "--set", "actor_hidden_dims=(16,)",
    "--set", "critic_hidden_dims=(16,)",
    "--set", "num_mini_batches=2",
    "--set", "num_learning_epochs=1",
    "--set", "save_interval=2",
    "--threads", "1",
]  # fmt: skip


def _rows(run):
    with (run / "metrics.csv").open() as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    rc = main(["train", "reorient", "--run-dir", str(root), "--name", "t", "--iterations", "2",
               "--seed", "3", "--quiet", *TINY])  # fmt: skip
    assert rc == 0
    return root / "reorient" / "t"


def test_run_folder(run):
    meta = json.loads((run / "run.json").read_text())
    assert meta["task"] == "reorient" and meta["hand"] == "shadow-like" and meta["seed"] == 3
    assert meta["config"]["ppo"]["num_envs"] == 4
    assert meta["config"]["env"]["w_dist"] == 10.0
    assert "git_commit" in meta and "dexrl_version" in meta
    assert (run / "checkpoints" / "latest.pt").is_file()
    assert (run / "checkpoints" / "model_2.pt").is_file()
    assert list((run / "tb").glob("events.*"))
    rows = _rows(run)
    assert [int(float(r["iteration"])) for r in rows] == [1, 2]
    assert {"env_steps", "reward", "consecutive_successes", "loss_value", "steps_per_s"} <= set(
        rows[0]
    )
    ck = torch.load(run / "checkpoints" / "latest.pt", weights_only=True)
    assert ck["iteration"] == 2 and ck["env_steps"] == 2 * 4 * 6
    assert "actor_state_dict" in ck and "optimizer_state_dict" in ck
    assert any("obs_normalizer" in k for k in ck["actor_state_dict"])
    assert set(ck["rng"]) == {"torch", "env"}


def test_resume_eval_plot_export(run, capsys):
    assert main(["train", "reorient", "--resume", str(run), "--iterations", "1", "--quiet",
                 "--threads", "1"]) == 0  # fmt: skip
    rows = _rows(run)
    assert [int(float(r["iteration"])) for r in rows] == [1, 2, 3]
    steps = [float(r["env_steps"]) for r in rows]
    assert steps == [24.0, 48.0, 72.0]
    ck = torch.load(run / "checkpoints" / "latest.pt", weights_only=True)
    assert ck["iteration"] == 3
    # eval: the protocol's shape, fewer episodes
    args = ["--episodes", "2", "--seeds", "42,663", "--num-envs", "2", "--threads", "1"]
    assert main(["eval", str(run), *args]) == 0
    res = json.loads((run / "eval" / "trained.json").read_text())
    assert [r["seed"] for r in res["seeds"]] == [42, 663]
    assert res["all"]["episodes"] == 4
    ends = ("drop", "timeout", "finished", "time_limit")
    assert sum(res["all"][f"ended_by_{k}"] for k in ends) == 4
    assert (run / "eval" / "trained.md").read_text().count("|") > 10
    assert (run / "eval" / "positions_trained.npz").is_file()
    assert main(["eval", str(run), *args, "--policy", "zero"]) == 0
    assert (run / "eval" / "zero.csv").is_file()
    assert main(["eval", str(run), *args, "--compare", str(run)]) == 0
    assert "with target position" in capsys.readouterr().out
    # plot
    assert main(["plot", str(run), str(run)]) == 0
    for f in ("curve_reward.png", "curve_consecutive_successes.png", "kde_trained.png"):
        assert (run / "plots" / f).stat().st_size > 1000
    # export, with the equivalence check run by export itself
    assert main(["export", str(run)]) == 0
    assert (run / "export" / "policy.onnx").is_file() and (run / "export" / "policy.pt").is_file()
    assert "match PyTorch" in capsys.readouterr().out


def test_resume_drops_rows_after_checkpoint(run, tmp_path):
    # a row logged after the last checkpoint (a crash between log and save) is dropped
    import shutil

    r2 = tmp_path / "r2"
    shutil.copytree(run, r2)
    ck = torch.load(r2 / "checkpoints" / "latest.pt", weights_only=True)
    with (r2 / "metrics.csv").open("a") as fh:
        fh.write(f"{ck['iteration'] + 1}" + "," * (len(_rows(r2)[0]) - 1) + "\n")
    assert main(["train", "reorient", "--resume", str(r2), "--iterations", "1", "--quiet",
                 "--threads", "1"]) == 0  # fmt: skip
    its = [int(float(r["iteration"])) for r in _rows(r2)]
    assert its == list(range(1, ck["iteration"] + 2))


def test_corrupt_checkpoint_refused(run, tmp_path, capsys):
    import shutil

    r2 = tmp_path / "bad"
    shutil.copytree(run, r2)
    (r2 / "checkpoints" / "latest.pt").write_bytes(b"not a checkpoint at all")
    assert main(["train", "reorient", "--resume", str(r2), "--iterations", "1"]) == 2
    err = capsys.readouterr().err
    assert "corrupt" in err and "latest.pt" in err
    assert main(["eval", str(r2), "--episodes", "1", "--seeds", "1"]) == 2


def test_foreign_checkpoint_refused(run, tmp_path, capsys):
    from dexrl.runs.reorient import CheckpointError, load_checkpoint

    with pytest.raises(CheckpointError, match="hand 'shadow-like', not 'svh-like'"):
        load_checkpoint(run / "checkpoints" / "latest.pt", hand="svh-like")
    ck = torch.load(run / "checkpoints" / "latest.pt", weights_only=True)
    ck["task"] = "pen-spin"
    torch.save(ck, tmp_path / "x.pt")
    with pytest.raises(CheckpointError, match="task 'pen-spin'"):
        load_checkpoint(tmp_path / "x.pt")


@pytest.mark.parametrize(
    "bad, msg",
    [
        ("nonsense=1", "unknown --set key 'nonsense'"),
        ("learning_rate=fast", "bad value for learning_rate"),
        ("w_dist=-1", "w_dist"),
        ("rnn_type=transformer", "rnn_type"),
        ("noequals", "key=value"),
    ],
)
def test_bad_set_refused(tmp_path, capsys, bad, msg):
    rc = main(["train", "reorient", "--run-dir", str(tmp_path), "--set", bad])
    assert rc == 2
    err = capsys.readouterr().err
    assert msg in err
    if "unknown" in msg:
        assert "valid keys:" in err and "w_dist" in err and "num_envs" in err
    assert not (tmp_path / "reorient").exists()  # refused before any work


def test_set_parses_types():
    from dexrl.learners.ppo import preset
    from dexrl.runs.reorient import apply_sets
    from dexrl.tasks.reorient import ReorientConfig

    p, e = apply_sets(
        preset("cpu"),
        ReorientConfig(),
        ["w_dist=0", "critic_rnn=true", "actor_hidden_dims=64,32", "scene.control_hz=15",
         "target_position=(0.0,0.01,0.06)", "num_envs=16"],
    )  # fmt: skip
    assert e.w_dist == 0.0 and p.critic_rnn is True and p.actor_hidden_dims == (64, 32)
    assert e.scene.control_hz == 15.0 and e.target_position == (0.0, 0.01, 0.06)
    assert p.num_envs == 16


def test_sigterm_saves_checkpoint(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    cmd = [sys.executable, "-m", "dexrl.cli", "train", "reorient", "--run-dir", str(tmp_path),
           "--name", "s", "--iterations", "100000", *TINY]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})  # fmt: skip
    run = tmp_path / "reorient" / "s"
    deadline = time.time() + 120
    while not (run / "checkpoints" / "model_4.pt").is_file() and time.time() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    assert "interrupted; saved iteration" in out
    ck = torch.load(run / "checkpoints" / "latest.pt", weights_only=True)
    assert ck["iteration"] >= 4
    assert int(float(_rows(run)[-1]["iteration"])) == ck["iteration"]


def test_eval_uses_uniform_targets_whatever_the_training_curriculum(tmp_path):
    """A cpu-preset run trains on near targets; evaluating it must not inherit them."""
    from dexrl.runs import reorient as runner

    root = tmp_path / "runs"
    rc = main(["train", "reorient", "--run-dir", str(root), "--name", "c", "--iterations", "1",
               "--quiet", "--preset", "cpu", *TINY])  # fmt: skip
    assert rc == 0
    run = root / "reorient" / "c"
    meta, ppo_cfg, env_cfg, ck = runner.load_run(run)
    assert env_cfg.target_max_angle < 3 and ck["target_max_angle"] < 3  # a curriculum run
    env = runner._make_env(meta["hand"], runner.ReorientConfig(), 2, 0, 1)
    runner.policy_for(env, ppo_cfg, ck)
    assert env.task.target_max_angle == pytest.approx(math.pi)


def test_eval_near_targets_option(run, capsys):
    assert main(["eval", str(run), "--target-max-angle", "5", "--episodes", "1"]) == 2
    assert "--target-max-angle must be in (0, π]" in capsys.readouterr().err
    rc = main(["eval", str(run), "--target-max-angle", "0.8", "--episodes", "2", "--seeds", "1",
               "--num-envs", "2", "--threads", "1"])  # fmt: skip
    assert rc == 0
    assert "not the paper's protocol" in (run / "eval" / "trained_near0.80.md").read_text()
