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
    assert meta["config"]["learner"]["num_envs"] == 4
    assert meta["config"]["task"]["weights"]["dist"] == 10.0
    assert meta["backend"] == "cpu" and meta["device"] == "cpu" and meta["world_size"] == 1
    assert "git_commit" in meta and "dexrl_version" in meta
    assert (run / "checkpoints" / "latest.pt").is_file()
    assert (run / "checkpoints" / "model_2.pt").is_file()
    assert list((run / "tb").glob("events.*"))
    rows = _rows(run)
    assert [int(float(r["iteration"])) for r in rows] == [1, 2]
    assert {"env_steps", "reward", "loss_value", "steps_per_s", "targets_reached"} <= set(rows[0])
    assert "reward/rot" in rows[0] and "metrics/angle_to_target" in rows[0]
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
    bands = res["all"]["first_target_by_angle"]
    assert len(bands) == 3 and sum(b["episodes"] for b in bands) == 4
    assert (run / "eval" / "trained.md").read_text().count("|") > 10
    assert "First target reached, by its angle" in (run / "eval" / "trained.md").read_text()
    assert (run / "eval" / "positions_trained.npz").is_file()
    assert main(["eval", str(run), *args, "--policy", "zero"]) == 0
    assert (run / "eval" / "zero.csv").is_file()
    assert main(["eval", str(run), *args, "--compare", str(run)]) == 0
    assert "with target position" in capsys.readouterr().out
    assert (run / "plots" / f"kde_compare_{run.name}.png").stat().st_size > 1000
    # plot
    assert main(["plot", str(run), str(run)]) == 0
    for f in ("curve_reward.png", "curve_targets_reached.png", "kde_trained.png"):
        assert (run / "plots" / f).stat().st_size > 1000
    # export, with the equivalence check run by export itself
    assert main(["export", str(run)]) == 0
    assert (run / "export" / "policy.onnx").is_file() and (run / "export" / "policy.pt").is_file()
    assert "match PyTorch" in capsys.readouterr().out


def test_per_target_clocks_are_spread_after_a_resume_too(tmp_path):
    # 6 steps per iteration, 12 per target: only worlds whose clocks were spread can time out
    # in an iteration's first 6 steps (a resume used to restart every clock at 0)
    args = [*TINY, "--set", "num_envs=32", "--set", "steps_per_target=12", "--quiet"]
    assert main(["train", "reorient", "--run-dir", str(tmp_path), "--name", "c", "--seed", "5",
                 "--iterations", "1", *args]) == 0  # fmt: skip
    run = tmp_path / "reorient" / "c"
    assert main(["train", "reorient", "--resume", str(run), "--iterations", "1", "--quiet",
                 "--threads", "1"]) == 0  # fmt: skip
    first, resumed = _rows(run)
    for row in (first, resumed):
        assert float(row["episodes_ended"]) > 0 and float(row["ended_by_timeout"]) > 0


def test_an_adaptive_learning_rate_resumes_where_it_stood(tmp_path):
    # KL far below a huge target: the adaptive schedule multiplies the rate by 1.5 once per
    # iteration (its first mini-batch sees KL 0); a resume goes on from the saved rate, not
    # from the config's start value
    args = [*TINY, "--set", "schedule=adaptive", "--set", "desired_kl=1000",
            "--set", "num_learning_epochs=2", "--set", "num_mini_batches=1", "--quiet"]  # fmt: skip
    assert main(["train", "reorient", "--run-dir", str(tmp_path), "--name", "a", "--seed", "6",
                 "--iterations", "2", *args]) == 0  # fmt: skip
    run = tmp_path / "reorient" / "a"
    assert main(["train", "reorient", "--resume", str(run), "--iterations", "1", "--quiet",
                 "--threads", "1"]) == 0  # fmt: skip
    lrs = [float(r["learning_rate"]) for r in _rows(run)]
    assert lrs == pytest.approx([3e-4 * 1.5, 3e-4 * 1.5**2, 3e-4 * 1.5**3])


def test_the_loop_does_not_judge_the_curriculum_before_the_clocks_settle(run):
    # a few steps per iteration, 160 per target: every row of this short run is within the
    # first steps_per_target steps of its (re)start, so none widened the range
    for row in _rows(run):
        assert row["targets_reached_window"] == "nan"
        assert float(row["target_max_angle"]) == pytest.approx(0.8)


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
    from dexrl.runs.lifecycle import CheckpointError, load_checkpoint

    with pytest.raises(CheckpointError, match="hand 'shadow-like', not 'svh-like'"):
        load_checkpoint(run / "checkpoints" / "latest.pt", hand="svh-like")
    ck = torch.load(run / "checkpoints" / "latest.pt", weights_only=True)
    ck["task"] = "pen-spin"
    torch.save(ck, tmp_path / "x.pt")
    with pytest.raises(CheckpointError, match="task 'pen-spin'"):
        load_checkpoint(tmp_path / "x.pt", task="reorient")


@pytest.mark.parametrize(
    "bad, msg",
    [
        ("nonsense=1", "unknown --set key 'nonsense'"),
        ("learning_rate=fast", "bad value for learner.learning_rate"),
        ("weights.dist=-1", "weights"),
        ("dist=x", "bad value for task.weights.dist"),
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
        assert "valid keys:" in err and "task.weights.dist" in err and "learner.num_envs" in err
    assert not (tmp_path / "reorient").exists()  # refused before any work


def test_set_parses_types():
    from dexrl.runs.lifecycle import resolve_config

    cfg = resolve_config(
        "reorient",
        "cpu",
        ["weights.dist=0", "critic_rnn=true", "actor_hidden_dims=64,32", "scene.control_hz=15",
         "target_position=(0.0,0.01,0.06)", "learner.num_envs=16", "action_mode=relative"],
    )  # fmt: skip
    e, p = cfg.task, cfg.learner
    assert e.weights["dist"] == 0.0 and e.weights["rot"] == 1.0
    assert p.critic_rnn is True and p.actor_hidden_dims == (64, 32)
    assert e.scene.control_hz == 15.0 and e.target_position == (0.0, 0.01, 0.06)
    assert p.num_envs == 16 and e.action_mode == "relative"
    assert e.target_max_angle < 1  # the cpu task preset's curriculum


def test_cpu_preset_is_the_recipe_and_changes_the_learner_for_this_task_only():
    from dexrl.learners import rsl_ppo
    from dexrl.runs.lifecycle import resolve_config

    cfg = resolve_config("reorient", "cpu", [])
    # trial R15's recipe: relative targets of 1/12 rad per step, an MLP actor, init_std 0.8
    assert cfg.task.relative_step == pytest.approx(1 / 12) and cfg.task.action_mode == "relative"
    assert cfg.learner.rnn_type == "none" and cfg.learner.init_std == 0.8
    # the learner's own preset is untouched: rotate-z (the same learner) keeps it
    other = resolve_config("rotate-z", "cpu", [])
    assert other.learner == rsl_ppo.PRESETS["cpu"] and rsl_ppo.PRESETS["cpu"].rnn_type == "lstm"
    # --set still wins over the task's change, and the paper preset has none
    assert resolve_config("reorient", "cpu", ["rnn_type=lstm"]).learner.rnn_type == "lstm"
    assert resolve_config("reorient", "paper", []).learner == rsl_ppo.PRESETS["paper"]


def test_sigterm_saves_checkpoint(tmp_path, capsys):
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
    # while it trains, a second training of the same folder is refused before any work
    capsys.readouterr()
    assert main(["train", "reorient", "--resume", str(run), "--iterations", "1",
                 "--threads", "1"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "being trained by another process" in err and f"pid {proc.pid}" in err, err
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    assert "interrupted; saved iteration" in out
    ck = torch.load(run / "checkpoints" / "latest.pt", weights_only=True)
    assert ck["iteration"] >= 4
    assert int(float(_rows(run)[-1]["iteration"])) == ck["iteration"]
    # the killed process's claim went with it: the run resumes
    assert main(["train", "reorient", "--resume", str(run), "--iterations", "1", "--quiet",
                 "--threads", "1"]) == 0  # fmt: skip
    assert int(float(_rows(run)[-1]["iteration"])) == ck["iteration"] + 1


def test_sigterm_waits_for_the_end_of_a_deferred_block():
    import os
    import signal

    from dexrl.runtime import sigterm_as_interrupt

    done = []
    with pytest.raises(KeyboardInterrupt), sigterm_as_interrupt() as interrupts:
        with interrupts.deferred():
            os.kill(os.getpid(), signal.SIGTERM)
            done.append("committed")  # reached: the signal waits
        done.append("after")  # not reached: it is raised at the end of the block
    assert done == ["committed"]


def test_eval_uses_uniform_targets_whatever_the_training_curriculum(tmp_path):
    """A cpu-preset run trains on near targets; evaluating it must not inherit them."""
    from dexrl.learners import rsl_ppo
    from dexrl.runs.lifecycle import Run
    from dexrl.tasks.reorient import ReorientConfig

    root = tmp_path / "runs"
    rc = main(["train", "reorient", "--run-dir", str(root), "--name", "c", "--iterations", "1",
               "--quiet", "--preset", "cpu", *TINY])  # fmt: skip
    assert rc == 0
    run = Run.open(root / "reorient" / "c")
    ck = run.load_checkpoint()
    assert run.cfg.task.target_max_angle < 3  # a curriculum run
    assert ck["task_state"]["target_max_angle"] < 3
    env = rsl_ppo.make_env(run, 2, 0, threads=1, task_cfg=ReorientConfig())
    rsl_ppo.load_actor(run, env)
    assert env.task.target_max_angle == pytest.approx(math.pi)


def test_eval_near_targets_option(run, capsys):
    assert main(["eval", str(run), "--target-max-angle", "5", "--episodes", "1"]) == 2
    assert "--target-max-angle must be in (0, π]" in capsys.readouterr().err
    rc = main(["eval", str(run), "--target-max-angle", "0.8", "--episodes", "2", "--seeds", "1",
               "--num-envs", "2", "--threads", "1"])  # fmt: skip
    assert rc == 0
    assert "not the paper's protocol" in (run / "eval" / "trained_near0.80.md").read_text()


def test_eval_of_an_earlier_checkpoint_is_named_after_it(run):
    args = ["--episodes", "1", "--seeds", "1", "--num-envs", "1", "--threads", "1"]
    assert main(["eval", str(run), *args]) == 0  # the latest checkpoint's results first
    latest = (run / "eval" / "trained.json").read_text()
    ck = run / "checkpoints" / "model_2.pt"
    assert main(["eval", str(run), "--checkpoint", str(ck), *args]) == 0
    res = json.loads((run / "eval" / "trained@model_2.json").read_text())
    assert res["all"]["episodes"] == 1 and res["iteration"] == 2  # model_2, not the latest
    assert (run / "eval" / "trained.json").read_text() == latest  # the latest's results stay


def test_every_verb_answers_help(capsys):
    for verb in ("train", "eval", "plot", "play", "export"):
        assert main([verb, "--help"]) == 0
        assert "usage: dexrl" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        main(["train", "reorient", "--help"])
    assert e.value.code == 0
    assert main(["train", "nope"]) == 2
    assert "valid tasks: reorient, pen-spin" in capsys.readouterr().err


def test_eval_help_of_a_run(run, capsys):
    with pytest.raises(SystemExit) as e:
        main(["eval", str(run), "--help"])
    assert e.value.code == 0 and "--target-max-angle" in capsys.readouterr().out


def test_train_on_warp_backend(tmp_path):
    pytest.importorskip("mujoco_warp", reason="the warp extra is not installed")
    root = tmp_path / "runs"
    rc = main(["train", "reorient", "--hand", "svh-like", "--run-dir", str(root), "--name", "w",
               "--iterations", "2", "--quiet", "--backend", "warp", "--device", "cpu", *TINY])  # fmt: skip
    assert rc == 0
    run = root / "reorient" / "w"
    meta = json.loads((run / "run.json").read_text())
    assert meta["backend"] == "warp" and meta["device"] == "cpu"
    assert [int(float(r["iteration"])) for r in _rows(run)] == [1, 2]


def test_cpu_backend_refuses_cuda(tmp_path, capsys):
    rc = main(["train", "reorient", "--run-dir", str(tmp_path), "--device", "cuda", *TINY])
    assert rc == 2
    assert "cuda" in capsys.readouterr().err.lower()


def test_torchrun_two_processes(tmp_path):
    """Data-parallel training with 2 CPU processes (gloo): one run folder, rank 0 writes it."""
    import os
    import subprocess
    import sys

    root = tmp_path / "runs"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node=2",
           "-m", "dexrl", "train", "reorient", "--run-dir", str(root), "--name", "d",
           "--iterations", "2", *TINY]  # fmt: skip
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})  # fmt: skip
    assert out.returncode == 0, out.stdout + out.stderr
    assert "actor weights identical on all 2 processes" in out.stdout
    run = root / "reorient" / "d"
    meta = json.loads((run / "run.json").read_text())
    assert meta["world_size"] == 2
    rows = _rows(run)
    assert [float(r["env_steps"]) for r in rows] == [48.0, 96.0]  # 4 envs × 6 steps × 2 ranks
    assert sorted(p.name for p in (root / "reorient").iterdir()) == ["d"]


def test_fork_widens_the_networks_without_changing_the_policy(run, tmp_path, capsys):
    """--fork --set actor_hidden_dims / critic_hidden_dims wider: the fork's networks compute
    what the source's did (actions and values), its Adam moments are carried, and it trains;
    narrower or deeper layers and a recurrent change are refused before any folder exists."""
    from dexrl.learners import rsl_ppo
    from dexrl.runs.lifecycle import Run, fork

    sets = ["actor_hidden_dims=(24,)", "critic_hidden_dims=(20,)"]
    wide = fork(run, "reorient", tmp_path, "wide", sets)
    ck, src_ck = wide.load_checkpoint(), Run.open(run).load_checkpoint()
    assert ck["actor_state_dict"]["mlp.0.weight"].shape[0] == 24
    assert ck["critic_state_dict"]["mlp.0.weight"].shape[0] == 20
    new_rows = ck["actor_state_dict"]["mlp.0.weight"][16:]
    assert new_rows.abs().sum() > 0  # new units draw incoming weights
    moments = [s["exp_avg"] for s in ck["optimizer_state_dict"]["state"].values()]
    src_moments = [s["exp_avg"] for s in src_ck["optimizer_state_dict"]["state"].values()]
    assert any(m.shape != o.shape for m, o in zip(moments, src_moments, strict=True))
    env = rsl_ppo.make_env(Run.open(run), 3, seed=4, threads=1)
    try:
        obs = env.get_observations()
        acts = []
        for r in (Run.open(run), wide):
            actor = rsl_ppo.load_actor(r, env)
            actor.reset(None)
            with torch.inference_mode():
                acts.append(actor(obs))
        torch.testing.assert_close(acts[0], acts[1])
    finally:
        env.close()
    args = ["train", "reorient", "--resume", str(wide.dir), "--iterations", "1", "--quiet",
            "--threads", "1"]  # fmt: skip
    assert main(args) == 0
    capsys.readouterr()
    base = ["train", "reorient", "--fork", str(run), "--run-dir", str(tmp_path), "--name", "bad",
            "--iterations", "1", "--quiet"]  # fmt: skip
    for bad, msg in (("actor_hidden_dims=(8,)", "none narrower"),
                     ("critic_hidden_dims=(16,16)", "as many layers"),
                     ("rnn_hidden_dim=16", "rnn_hidden_dim")):  # fmt: skip
        assert main([*base, "--set", bad]) == 2
        assert msg in capsys.readouterr().err
        assert not (tmp_path / "reorient" / "bad").exists()


def test_widening_preserves_the_critic_too():
    import torch.nn as nn

    from dexrl.learners import widen

    torch.manual_seed(0)
    mlp = nn.Sequential(nn.Linear(5, 8), nn.ELU(), nn.Linear(8, 6), nn.ELU(), nn.Linear(6, 2))
    state = {f"mlp.{k}": v for k, v in mlp.state_dict().items()}
    wide = widen.widen(state, (12, 9), torch.Generator().manual_seed(1))
    assert widen.hidden_dims(wide) == (12, 9)
    big = nn.Sequential(nn.Linear(5, 12), nn.ELU(), nn.Linear(12, 9), nn.ELU(), nn.Linear(9, 2))
    big.load_state_dict({k[len("mlp.") :]: v for k, v in wide.items()})
    x = torch.randn(7, 5)
    torch.testing.assert_close(big(x), mlp(x))
    # and the widened units learn: a gradient reaches their outgoing weights at once
    big(x).sum().backward()
    assert big[2].weight.grad[:, 8:].abs().sum() > 0


def test_fork_continues_a_run_under_changed_settings(run, tmp_path, capsys):
    """--fork: a new run from the source's latest checkpoint and curve, its config changed by
    --set and recorded; the source is untouched; shape changes and bad forks are refused."""
    src_rows = _rows(run)
    src_ck = torch.load(run / "checkpoints" / "latest.pt", weights_only=True)
    args = ["train", "reorient", "--fork", str(run), "--run-dir", str(tmp_path), "--iterations",
            "1", "--quiet", "--threads", "1"]  # fmt: skip
    assert main([*args, "--name", "f", "--set", "reset_cache_size=64",
                 "--set", "relative_leak=0.05"]) == 0  # fmt: skip
    f = tmp_path / "reorient" / "f"
    meta = json.loads((f / "run.json").read_text())
    assert meta["config"]["task"]["reset_cache_size"] == 64
    assert meta["config"]["task"]["relative_leak"] == 0.05
    assert meta["forked_from"]["iteration"] == src_ck["iteration"]
    assert meta["forked_from"]["sets"] == ["reset_cache_size=64", "relative_leak=0.05"]
    assert meta["seed"] == 3 and meta["hand"] == "shadow-like"
    rows = _rows(f)
    its = [int(float(r["iteration"])) for r in rows]
    assert its == list(range(1, src_ck["iteration"] + 2))  # the source's curve, then one more
    n = src_ck["iteration"]
    for mine, theirs in zip(rows[:n], src_rows[:n], strict=True):
        assert mine["env_steps"] == theirs["env_steps"] and mine["reward"] == theirs["reward"]
    assert float(rows[-1]["env_steps"]) > float(src_rows[src_ck["iteration"] - 1]["env_steps"])
    assert torch.load(f / "checkpoints" / "latest.pt", weights_only=True)["iteration"] == (
        src_ck["iteration"] + 1
    )
    # the source is untouched
    assert (
        torch.load(run / "checkpoints" / "latest.pt", weights_only=True)["iteration"]
        == (src_ck["iteration"])
    )
    # a fork's learning rate is its config's, not the one the optimiser state brings back
    assert float(src_rows[-1]["learning_rate"]) == 3e-4
    assert main([*args, "--name", "lr", "--set", "learning_rate=1e-4"]) == 0
    lr = tmp_path / "reorient" / "lr"
    assert float(_rows(lr)[-1]["learning_rate"]) == 1e-4
    ck = torch.load(lr / "checkpoints" / "latest.pt", weights_only=False)
    assert ck["learning_rate"] == 1e-4
    assert all(g["lr"] == 1e-4 for g in ck["optimizer_state_dict"]["param_groups"])
    # refused before any folder exists: a shape change, no --set, no --name, an unknown key
    capsys.readouterr()
    for extra, msg in (
        (["--name", "g", "--set", "policy_velocities=true"], "shape"),
        (["--name", "g"], "at least one --set"),
        (["--set", "relative_leak=0.1"], "--name"),
        (["--name", "g", "--set", "no_such_key=1"], "no_such_key"),
    ):
        assert main([*args, *extra]) == 2
        assert msg in capsys.readouterr().err
        assert not (tmp_path / "reorient" / "g").exists()
