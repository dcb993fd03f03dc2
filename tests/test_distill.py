"""rsl-distill end to end on a tiny budget: a tiny rsl-ppo teacher → a DAgger student → resume
→ eval → export; bad teachers refused before any run folder is left; the behaviour-cloning
loss falls on a fixed batch."""

from __future__ import annotations

import csv
import json
import os
from dataclasses import fields

import pytest
import torch
from tensordict import TensorDict

from dexrl import config as config_mod
from dexrl.cli import main
from dexrl.learners import rsl_distill, rsl_ppo

TEACHER = [  # a recurrent teacher (reorient's cpu preset is an MLP): the harder path
    "--set", "rnn_type=lstm", "--set", "rnn_hidden_dim=8",
    "--set", "num_envs=4", "--set", "num_steps_per_env=6",
    "--set", "actor_hidden_dims=(16,)", "--set", "critic_hidden_dims=(16,)",
    "--set", "num_mini_batches=2", "--set", "num_learning_epochs=1",
]  # fmt: skip
STUDENT = [
    "--learner", "rsl-distill", "--set", "num_envs=4", "--set", "num_steps_per_env=6",
    "--set", "gradient_length=3", "--set", "rnn_hidden_dim=8", "--set", "hidden_dims=(16,)",
    "--quiet", "--threads", "1",
]  # fmt: skip


def _iterations(run):
    with (run / "metrics.csv").open() as fh:
        return [(int(float(r["iteration"])), r) for r in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    assert main(["train", "reorient", "--run-dir", str(root), "--name", "teacher",
                 "--iterations", "2", "--quiet", "--threads", "1", *TEACHER]) == 0  # fmt: skip
    teacher = root / "reorient" / "teacher"
    assert main(["train", "reorient", "--run-dir", str(root), "--name", "student",
                 "--iterations", "2", "--set", f"teacher={teacher}", *STUDENT]) == 0  # fmt: skip
    return root, teacher, root / "reorient" / "student"


def test_student_run(runs):
    _, teacher, student = runs
    meta = json.loads((student / "run.json").read_text())
    assert meta["learner"] == "rsl-distill"
    assert meta["config"]["learner"]["teacher"] == str(teacher.absolute())
    rows = _iterations(student)
    assert [i for i, _ in rows] == [1, 2]
    assert float(rows[-1][1]["loss_behavior"]) >= 0 and "reward" in rows[-1][1]
    ck = torch.load(student / "checkpoints" / "latest.pt", weights_only=True)
    tk = torch.load(teacher / "checkpoints" / "latest.pt", weights_only=True)
    assert ck["iteration"] == 2 and ck["env_steps"] == 2 * 4 * 6 and ck["teacher_iteration"] == 2
    # the teacher is the PPO actor exactly as trained, and distillation left it unchanged
    assert ck["teacher_state_dict"].keys() == tk["actor_state_dict"].keys()
    for k, v in tk["actor_state_dict"].items():
        assert torch.equal(ck["teacher_state_dict"][k], v), k


def test_resume_eval_export(runs):
    _, teacher, student = runs
    assert main(["train", "reorient", "--resume", str(student), "--iterations", "1", "--quiet",
                 "--threads", "1"]) == 0  # fmt: skip
    assert [i for i, _ in _iterations(student)] == [1, 2, 3]
    ck = torch.load(student / "checkpoints" / "latest.pt", weights_only=True)
    assert ck["iteration"] == 3 and ck["env_steps"] == 3 * 4 * 6
    # eval and export need the student only: the teacher's folder may be gone
    teacher.rename(teacher.with_name("moved"))
    try:
        args = ["--episodes", "2", "--num-envs", "2", "--seeds", "1", "--threads", "1"]
        assert main(["eval", str(student), *args]) == 0
        assert json.loads((student / "eval" / "trained.json").read_text())["iteration"] == 3
        assert main(["export", str(student)]) == 0
        assert (student / "export" / "policy.onnx").is_file()
    finally:
        teacher.with_name("moved").rename(teacher)


def test_teacher_labels_are_clipped_to_the_action_range(runs):
    """The teacher's actions label the student clipped to [−1, 1], the range the env applies
    (teacher_action_clip=0: as the teacher gives them); its weights are the PPO actor's."""
    from dataclasses import replace

    from dexrl.learners.point_student import RNNClippedTeacher
    from dexrl.runs.lifecycle import Run

    _, teacher, student = runs
    run, tr = Run.open(student), Run.open(teacher)
    env = rsl_ppo.make_env(run, 4, 0, threads=1)
    labels = {}
    for clip in (1.0, 0.0):
        alg = rsl_distill.make_distill(env, replace(run.cfg.learner, teacher_action_clip=clip),
                                       tr.cfg.learner)  # fmt: skip
        rsl_distill.load_teacher(alg, tr)
        assert isinstance(alg.teacher, RNNClippedTeacher) == (clip > 0)
        with torch.no_grad():  # a teacher whose actions leave the range
            alg.teacher.mlp[-1].weight.mul_(1e3)
            alg.teacher.mlp[-1].bias.mul_(1e3)
            labels[clip] = alg.teacher(env.get_observations())
    assert labels[0.0].abs().max() > 1
    torch.testing.assert_close(labels[1.0], labels[0.0].clamp(-1, 1))
    env.close()


def test_bad_teacher_refused(runs, capsys):
    root, teacher, student = runs
    cases = {
        "missing": (root / "no-such-run", "does not exist"),
        "not-ppo": (student, "learner 'rsl-distill', not 'rsl-ppo'"),
        "other-hand": (teacher, "hand 'shadow-like', not 'bice-like'"),
    }
    for name, (path, why) in cases.items():
        extra = ["--hand", "bice-like"] if name == "other-hand" else []
        rc = main(["train", "reorient", "--run-dir", str(root), "--name", name, *extra,
                   "--iterations", "1", "--set", f"teacher={path}", *STUDENT])  # fmt: skip
        err = capsys.readouterr().err
        assert rc == 2 and str(path) in err and why in err, err
        assert not (root / "reorient" / name).exists()
    # a teacher that does not fit the student's env (another obs group): refused, no folder left
    rc = main(["train", "reorient", "--run-dir", str(root), "--name", "misfit", "--set",
               f"teacher={teacher}", "--set", "teacher_obs_group=critic", *STUDENT])  # fmt: skip
    assert rc == 2 and "does not fit" in capsys.readouterr().err
    assert not (root / "reorient" / "misfit").exists()
    rc = main(["train", "reorient", "--run-dir", str(root), "--name", "none", *STUDENT])
    assert rc == 2 and "needs a teacher" in capsys.readouterr().err
    assert not (root / "reorient" / "none").exists()


def test_config_documented_validated_roundtrip():
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(rsl_distill))
    body = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Config").body
    documented = {b.target.id for b, nxt in zip(body, body[1:])
                  if isinstance(b, ast.AnnAssign) and isinstance(nxt, ast.Expr)}  # fmt: skip
    assert documented == {f.name for f in fields(rsl_distill.Config)}
    assert set(rsl_distill.PRESETS) >= {"paper", "cpu"}
    for bad in ({"loss_type": "l1"}, {"rnn_type": "rnn"}, {"gradient_length": 0}):
        with pytest.raises(ValueError):
            rsl_distill.Config(**bad)
    for bad in ({"done_label_clip": -0.1, "done_label": True}, {"done_label_clip": 0.4}):
        with pytest.raises(ValueError, match="done_label_clip"):
            rsl_distill.Config(**bad)
    cfg = rsl_distill.Config(teacher="runs/reorient/t", hidden_dims=(8, 4))
    assert cfg.teacher == os.path.abspath("runs/reorient/t")  # resolved, never read
    assert config_mod.from_dict(rsl_distill.Config, config_mod.to_dict(cfg)) == cfg


class _FakeEnv:
    num_envs, num_actions = 8, 3

    def get_observations(self):
        return TensorDict({"policy": torch.zeros(8, 5)}, batch_size=[8])


def test_bc_loss_falls_on_a_fixed_batch():
    torch.manual_seed(0)
    steps = 8
    cfg = rsl_distill.Config(teacher="x", num_envs=8, num_steps_per_env=steps,
                             num_learning_epochs=4, gradient_length=4, rnn_hidden_dim=16,
                             hidden_dims=(32,), learning_rate=1e-2,
                             obs_normalization=False)  # fmt: skip
    teacher_cfg = rsl_ppo.Config(rnn_hidden_dim=8, actor_hidden_dims=(16,))
    alg = rsl_distill.make_distill(_FakeEnv(), cfg, teacher_cfg)
    batch = [TensorDict({"policy": torch.randn(8, 5)}, batch_size=[8]) for _ in range(steps)]
    none = torch.zeros(8)

    def bc_loss():
        alg.student.reset(None), alg.teacher.reset(None)
        with torch.no_grad():
            return sum(float(((alg.student(o) - alg.teacher(o)) ** 2).mean()) for o in batch)

    before = bc_loss()
    for _ in range(5):
        alg.student.reset(None), alg.teacher.reset(None)
        alg.last_hidden_states = (None, None)  # every update on the same batch from zero memory
        with torch.inference_mode():
            for o in batch:
                alg.act(o)
                alg.process_env_step(o, none, none, {})
        memory = [h.clone() for h in alg.teacher.get_hidden_state()]
        losses = rsl_distill.update(alg)
        # the teacher's LSTM memory goes on (rsl_rl's update alone would reset it)
        assert all(torch.equal(a, b) for a, b in zip(alg.teacher.get_hidden_state(), memory))
    after = bc_loss()
    assert losses["behavior"] > 0 and after < 0.5 * before, (before, after)


def test_point_encoder_standardises_the_coordinates():
    """The PointNet's coordinates are standardised per axis by running statistics of the
    points seen in training (a few centimetres of workspace become unit spread), the source
    ids untouched; point_normalization=false keeps them raw."""
    from dexrl.learners.point_student import PointEncoder

    gen = torch.Generator().manual_seed(0)
    n, p = 64, 30
    xyz = torch.tensor([0.05, -0.02, 0.12]) + 0.03 * torch.randn(n, p, 3, generator=gen)
    src = torch.randint(0, 3, (n, p, 1), generator=gen).float()
    flat = torch.cat((xyz, src), -1).reshape(n, -1)
    enc = PointEncoder(4, 3, (8,))
    enc.update_normalization(flat)
    z = enc.xyz_normalizer(enc.split(flat)[0]).reshape(-1, 3)
    torch.testing.assert_close(z.mean(0), torch.zeros(3), atol=1e-4, rtol=0)
    torch.testing.assert_close(z.std(0), torch.ones(3), atol=2e-2, rtol=0)
    assert torch.equal(enc.split(flat)[1], src[..., 0].long())
    assert {"xyz_normalizer._mean", "xyz_normalizer._std"} <= set(enc.state_dict())
    raw = PointEncoder(4, 3, (8,), normalize=False)
    raw.update_normalization(flat)
    assert torch.equal(raw.xyz_normalizer(xyz), xyz)


def test_per_source_pooling_pools_each_source_alone():
    """'per-source' pooling: one max per source, concatenated; a point of one source never
    changes another source's block; an absent source pools to 0. Bad names are refused."""
    from dexrl.learners.point_student import PointEncoder

    gen = torch.Generator().manual_seed(1)
    xyz = torch.randn(2, 12, 3, generator=gen)
    src = torch.tensor([0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2]).repeat(2, 1)[..., None].float()
    enc = PointEncoder(4, 3, (5,), pooling="per-source")
    assert enc.out_dim == 15
    flat = torch.cat((xyz, src), -1)
    out = enc(flat.reshape(2, -1))
    moved = flat.clone()
    moved[:, 0, :3] += 10.0  # a hand point moves: only the hand's block may change
    out2 = enc(moved.reshape(2, -1))
    torch.testing.assert_close(out2[:, 5:], out[:, 5:])
    onehot = torch.nn.functional.one_hot(src[..., 0].long(), 3)
    feats = enc.mlp(torch.cat((enc.xyz_normalizer(xyz), onehot), -1))
    torch.testing.assert_close(out[:, 5:10], feats[:, 4:8].amax(1))
    no_goal = flat.clone()
    no_goal[:, 8:, 3] = 1.0
    assert torch.equal(enc(no_goal.reshape(2, -1))[:, 10:], torch.zeros(2, 5))
    with pytest.raises(ValueError, match="per-source"):
        PointEncoder(4, 3, (5,), pooling="mean")
    with pytest.raises(ValueError, match="point_pooling"):
        rsl_distill.Config(teacher="x", point_pooling="mean")


def test_centred_sources_make_shape_features_independent_of_position():
    """centre_sources: each source is taken about its own centroid, so that moving a source
    rigidly changes only its centroid entries; the appended statistics are each source's
    centroid (5 cm units) and covariance ((2 cm)² units), in the state dict's normaliser."""
    from dexrl.learners.point_student import PointEncoder

    gen = torch.Generator().manual_seed(2)
    xyz = 0.02 * torch.randn(3, 12, 3, generator=gen)
    src = torch.tensor([0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2, 2]).repeat(3, 1)[..., None].float()
    flat = torch.cat((xyz, src), -1)
    for pooling, width in (("max", 6), ("per-source", 18)):
        enc = PointEncoder(4, 3, (6,), pooling=pooling, centre_sources=True)
        assert enc.out_dim == width + 27
        enc.update_normalization(flat.reshape(3, -1))
        enc.eval()
        out = enc(flat.reshape(3, -1))
        moved = flat.clone()
        moved[:, 4:8, :3] += torch.tensor([0.03, -0.01, 0.02])  # the object, moved rigidly
        out2 = enc(moved.reshape(3, -1))
        torch.testing.assert_close(out2[:, :width], out[:, :width])  # the shape features
        stats = enc.stats_normalizer
        raw = out2[:, width:] * (stats._std + stats.eps) + stats._mean  # un-normalised
        raw0 = out[:, width:] * (stats._std + stats.eps) + stats._mean
        delta = (raw - raw0).view(3, 3, 9)
        torch.testing.assert_close(delta[:, 1, :3], torch.tensor([0.03, -0.01, 0.02]).expand(3, 3)
                                   / 0.05, atol=1e-4, rtol=0)  # fmt: skip
        assert delta[:, :, 3:].abs().max() < 1e-3 and delta[:, [0, 2]].abs().max() < 1e-4
    # the covariance entries are the source's second moments about its centroid
    obj = xyz[0, 4:8]
    c = obj - obj.mean(0)
    cov = c.T @ c / 4
    raw0 = raw0.view(3, 3, 9)[0, 1, 3:]
    torch.testing.assert_close(raw0, cov[tuple(torch.triu_indices(3, 3))] / 0.02**2,
                               atol=1e-3, rtol=0)  # fmt: skip
    assert {"stats_normalizer._mean", "stats_normalizer._std"} <= set(enc.state_dict())


def test_goal_rotation_is_the_rotation_between_two_clouds_of_one_shape():
    """point_goal_rotation: the principal frames of the object's cloud and the goal's (one
    asymmetric shape, two poses) give their relative rotation; appended to the feature."""
    from dexrl.learners.point_student import PointEncoder, principal_frames
    from dexrl.tasks.rotations import quat_conj, quat_mul, quat_rotate, random_quat

    gen = torch.Generator().manual_seed(3)
    n, k = 5, 40
    # a skewed, anisotropic shape: distinct spreads and third moments along each axis
    local = torch.randn(k, 3, generator=gen) * torch.tensor([0.03, 0.015, 0.007])
    local = local + 0.6 * local.square() / torch.tensor([0.03, 0.015, 0.007])
    qa = random_quat(n, gen, dtype=torch.float32)
    qb = random_quat(n, gen, dtype=torch.float32)
    obj = quat_rotate(qa[:, None].expand(n, k, 4), local.expand(n, k, 3)) + 0.05
    goal = quat_rotate(qb[:, None].expand(n, k, 4), local.expand(n, k, 3)) - 0.02
    hand = torch.randn(n, 6, 3, generator=gen) * 0.02
    xyz = torch.cat((hand, obj, goal), 1)
    src = torch.tensor([0] * 6 + [1] * k + [2] * k).expand(n, -1)
    frames = principal_frames(xyz, src, 3)
    eye = torch.eye(3).expand(n, 3, 3)
    torch.testing.assert_close(frames @ frames.transpose(-1, -2), eye.unsqueeze(1).expand(n, 3, 3, 3),
                               atol=1e-4, rtol=0)  # fmt: skip
    assert bool((torch.linalg.det(frames) > 0).all())  # rotations, not reflections
    rel = frames[:, 1] @ frames[:, 2].transpose(-1, -2)
    want = quat_mul(qa, quat_conj(qb))
    cols = torch.stack([quat_rotate(want, e.expand(n, 3)) for e in torch.eye(3)], -1)
    torch.testing.assert_close(rel, cols, atol=1e-3, rtol=0)
    enc = PointEncoder(4, 3, (6,), goal_rotation=True)
    assert enc.out_dim == 6 + 9
    flat = torch.cat((xyz, src[..., None].float()), -1).reshape(n, -1)
    torch.testing.assert_close(enc(flat)[:, 6:], rel.flatten(-2), atol=1e-3, rtol=0)
    # a source without points gives the identity
    torch.testing.assert_close(principal_frames(hand, torch.zeros(n, 6, dtype=torch.long), 3)[:, 2],
                               eye)  # fmt: skip
    with pytest.raises(ValueError, match="goal_rotation"):
        PointEncoder(4, 2, (6,), goal_rotation=True)


def test_goal_icp_repairs_the_principal_frames_flips():
    """point_goal_icp: where the principal frames' estimate flips (a shape whose third moments
    are near 0, so their signs follow the noise), choosing the best-fitting sign flip and ICP
    recover the rotation between two noisy clouds of one shape; stacked leading dimensions
    [T, N] work; the object's and the goal's points are found as blocks of the cloud."""
    from dexrl.learners.point_student import (
        PointEncoder,
        object_to_goal,
        principal_frames,
        refine_goal_rotation,
        source_blocks,
    )
    from dexrl.tasks.rotations import quat_conj, quat_mul, quat_rotate, random_quat

    gen = torch.Generator().manual_seed(4)
    t, n, k = 2, 200, 64
    # a box with a knob, mirrored in x: no rotational symmetry, but a third moment of exactly
    # 0 along its longest axis, whose sign the noise then decides in each cloud
    half = (torch.rand(k // 2, 3, generator=gen) - 0.5) * torch.tensor([0.05, 0.03, 0.02])
    half[:5] = torch.tensor([0.0, 0.012, 0.008]) + 0.002 * torch.randn(5, 3, generator=gen)
    local = torch.cat((half, half * torch.tensor([-1.0, 1.0, 1.0])))
    qa = random_quat(t * n, gen, dtype=torch.float32)
    qb = random_quat(t * n, gen, dtype=torch.float32)
    noise = 0.001 * torch.randn(t * n, k, 3, generator=gen)
    obj = quat_rotate(qa[:, None].expand(-1, k, 4), local.expand(t * n, k, 3)) + noise + 0.05
    goal = quat_rotate(qb[:, None].expand(-1, k, 4), local.expand(t * n, k, 3)) - 0.02
    hand = torch.randn(t * n, 8, 3, generator=gen) * 0.02
    xyz = torch.cat((hand, obj, goal), 1).reshape(t, n, -1, 3)
    src = torch.tensor([0] * 8 + [1] * k + [2] * k).expand(t, n, -1)
    want = quat_mul(qa, quat_conj(qb))
    true = torch.stack([quat_rotate(want, e.expand(t * n, 3)) for e in torch.eye(3)], -1)

    def err(r):
        r = true.transpose(-1, -2) @ r.reshape(-1, 3, 3)
        return torch.arccos(((r.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1))

    frames = principal_frames(xyz, src, 3)
    pca = err(object_to_goal(frames))
    assert source_blocks(src) == (8, k, 8 + k, k)
    icp = err(refine_goal_rotation(xyz[..., 8 : 8 + k, :], xyz[..., 8 + k :, :], frames, 3))
    assert (pca > 1.0).float().mean() > 0.05  # the principal frames do flip here
    assert (icp < 0.1).float().mean() > 0.97 and icp.median() < 0.05
    # the encoder appends the refined estimate
    enc = PointEncoder(4, 3, (6,), goal_rotation=True, goal_icp=3)
    flat = torch.cat((xyz, src[..., None].float()), -1).flatten(-2)
    out = enc(flat)[..., 6:].reshape(-1, 3, 3)
    assert (err(out) < 0.1).float().mean() > 0.97
    # sources out of place in one frame, or split into two blocks: no static layout
    ragged = src.clone()
    ragged[0, 0, 8] = 0
    assert source_blocks(ragged) is None
    split = src[0, 0].clone()
    split[[8, 8 + k]] = split[[8 + k, 8]]  # one goal point inside the object's block
    assert source_blocks(split) is None
    with pytest.raises(ValueError, match="goal_icp"):
        PointEncoder(4, 3, (6,), goal_icp=2)
