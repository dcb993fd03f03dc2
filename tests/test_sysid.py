"""System identification (docs/sysid.md): trajectory files, the batched evaluation against a
plain MjData rollout, recovery of perturbed parameters, and ``dexrl sysid`` end to end."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dexrl import sysid
from dexrl.models import hands

# the D'Claw-like hand (9 joints) when registered: about 3x cheaper per step than shadow-like
HAND = "three-finger" if "three-finger" in hands.names() else "shadow-like"
DT = 0.01


@pytest.fixture(scope="module")
def ctrl() -> np.ndarray:
    return sysid.excitation(HAND, 100, DT, seed=0)


def _short(ctrl: np.ndarray, steps: int = 20, **kw) -> sysid.Trajectory:
    return sysid.record(HAND, ctrl[:steps], DT, **kw)


def _save(path, traj: sysid.Trajectory, **override):
    return traj.save(path, **override)


# --------------------------------------------------------------------------------------------
# trajectory files
# --------------------------------------------------------------------------------------------


def test_trajectory_round_trip(tmp_path, ctrl):
    traj = _short(ctrl, params={"damping": 1.5}, noise=0.001, seed=3)
    assert traj.truth == {"damping": 1.5}
    back = sysid.load_trajectory(_save(tmp_path / "t.npz", traj))
    for name in ("q", "ctrl", "q0", "qd0"):
        np.testing.assert_array_equal(getattr(back, name), getattr(traj, name))
    assert (back.hand, back.joints, back.dt, back.substeps) == (
        traj.hand,
        traj.joints,
        traj.dt,
        traj.substeps,
    )
    assert back.actuators == traj.actuators and back.truth == traj.truth
    # a file with only the required keys loads too (qd0 defaults to zeros)
    np.savez(
        tmp_path / "min.npz",
        q=traj.q,
        ctrl=traj.ctrl,
        dt=DT,
        q0=traj.q0,
        hand=HAND,
        joints=np.array(traj.joints),
    )
    minimal = sysid.load_trajectory(tmp_path / "min.npz")
    assert minimal.substeps is None and not minimal.qd0.any()


@pytest.mark.parametrize(
    "override, match",
    [
        ({"q": "nan"}, "non-finite"),
        ({"q": "short"}, r"'q' must be \[T, "),
        ({"ctrl": "cols"}, "columns"),
        ({"q0": "short"}, "'q0' must be"),
        ({"dt": -0.01}, "'dt' must be a positive"),
        ({"dt": 0.0105}, "not a whole number"),
        ({"substeps": 0}, "'substeps' must be an integer"),
        ({"hand": "no-such-hand"}, "unknown hand 'no-such-hand'"),
        ({"joints": "renamed"}, "has no joint NOPE"),
        ({"actuators": "reversed"}, "not hand .* actuators in model order"),
    ],
)
def test_load_refuses_bad_trajectories(tmp_path, ctrl, override, match):
    traj = _short(ctrl, steps=5)
    key, how = next(iter(override.items()))
    value = {
        "nan": np.where(np.arange(traj.q.size).reshape(traj.q.shape) == 3, np.nan, traj.q),
        "short": getattr(traj, key)[..., :-1] if key in ("q", "q0") else None,
        "cols": traj.ctrl[:, :-1],
        "renamed": ("NOPE",) + traj.joints[1:],
        "reversed": traj.actuators[::-1],
    }.get(how, how)
    path = tmp_path / "bad.npz"
    if key in ("q", "q0", "ctrl", "dt", "substeps"):  # save_trajectory refuses these itself
        np.savez(
            path,
            **{
                "q": traj.q,
                "ctrl": traj.ctrl,
                "dt": DT,
                "q0": traj.q0,
                "hand": HAND,
                "joints": np.array(traj.joints),
                key: value,
            },
        )
    else:
        _save(path, traj, **{key: value})
    with pytest.raises((sysid.SysidError, hands.UnknownHandError), match=match):
        sysid.load_trajectory(path)


def test_load_refuses_missing_file_and_keys(tmp_path):
    with pytest.raises(sysid.SysidError, match="does not exist"):
        sysid.load_trajectory(tmp_path / "nope.npz")
    np.savez(tmp_path / "partial.npz", q=np.zeros((3, 2)))
    with pytest.raises(sysid.SysidError, match="lacks ctrl, dt, q0, hand, joints"):
        sysid.load_trajectory(tmp_path / "partial.npz")


def test_search_space_groupings():
    model = sysid.hand_model(HAND)
    hand = hands.get(HAND)
    shared = sysid.build_space(model, HAND, ("damping", "kp"), "shared")
    assert shared.labels == ("damping", "kp")
    assert len(shared.groups[0].names) == hand.dof
    per_joint = sysid.build_space(model, HAND, ("damping", "kp"), "joint")
    assert per_joint.dim == hand.dof + hand.doa
    role = sysid.build_space(model, HAND, ("damping",), "role")
    assert role.labels[0] == "damping[J1]"  # the distal joint of every finger
    tips = {joints[-1] for joints in hand.finger_joints.values()}
    assert set(role.groups[0].names) == tips
    with pytest.raises(sysid.SysidError, match="unknown or repeated parameter.*valid parameters"):
        sysid.build_space(model, HAND, ("stiffness",))
    with pytest.raises(sysid.SysidError, match="valid groupings"):
        sysid.build_space(model, HAND, ("kp",), "finger")


# --------------------------------------------------------------------------------------------
# the batched evaluation
# --------------------------------------------------------------------------------------------


def test_batch_matches_plain_mjdata_rollout(ctrl):
    """Each world of one batch, with its own parameters, reproduces a single MjData stepped
    by mj_step with those parameters written into its model (and, independently, compiled
    from an MjSpec with them)."""
    traj = _short(ctrl, steps=30)
    model, substeps = sysid.trajectory_model(traj)
    space = sysid.build_space(model, HAND, sysid.PARAMETERS, "shared")
    factors = np.array([[1.0, 1.0, 1.0, 1.0], [2.0, 0.6, 1.5, 0.5], [0.5, 1.3, 0.7, 2.0]])
    batch = sysid.BatchRollout(traj, space, num_worlds=4, nthread=1)
    q_batch, unstable = batch.rollout(factors)
    assert q_batch.shape == (3, 30, len(traj.joints)) and not unstable.any()

    qadr = [model.joint(j).qposadr[0] for j in traj.joints]
    for w, f in enumerate(factors):
        values = space.values(f)
        for target in ("model", "spec"):
            if target == "model":
                m = sysid.apply_params(sysid.hand_model(HAND), values)
            else:
                m = sysid.apply_params(hands.get(HAND).mjspec(), values).compile()
            data = mujoco.MjData(m)
            data.qpos[qadr] = traj.q0
            mujoco.mj_forward(m, data)
            q = []
            for u in traj.ctrl:
                data.ctrl[:] = u
                for _ in range(substeps):
                    mujoco.mj_step(m, data)
                q.append(data.qpos[qadr].copy())
            np.testing.assert_allclose(q_batch[w], np.array(q), rtol=0, atol=1e-9)
    # the nominal world scores against the nominal recording: exactly 0
    assert batch.scores(factors[:1])[0] == 0.0


def test_recovery(ctrl):
    """Perturbed damping ×2 and kp ×0.6 (and armature ×1.5 where it is identifiable: see
    docs/sysid.md) are found within 5 % from a noise-free synthetic trajectory."""
    truth = {"damping": 2.0, "kp": 0.6}
    if HAND == "three-finger":  # shadow-like's armature barely moves q (docs/sysid.md)
        truth["armature"] = 1.5
    traj = sysid.record(HAND, ctrl, DT, params=truth)
    cfg = sysid.FitConfig(params=tuple(truth), popsize=8, generations=30, seed=0, nthread=1)
    result = sysid.fit(traj, cfg, log=None)
    found = dict(zip(result.labels, result.factors, strict=True))
    for p, f in truth.items():
        assert found[p] == pytest.approx(f, rel=0.05), (p, found, result.stop)
    assert result.score_before > 100 * result.score_after
    assert result.evaluations == result.generations * (cfg.popsize + 1)
    # fitted absolute values are the nominal ones times the factors
    name, nominal = next(iter(result.nominal["damping"].items()))
    assert result.values["damping"][name] == pytest.approx(nominal * found["damping"])


def test_fit_is_deterministic_by_seed(ctrl):
    traj = _short(ctrl, steps=20, params={"damping": 1.5})
    cfg = sysid.FitConfig(params=("damping",), popsize=4, generations=3, seed=7, nthread=1)
    a, b = (sysid.fit(traj, cfg, log=None) for _ in range(2))
    np.testing.assert_array_equal(a.factors, b.factors)
    assert a.history == b.history


# --------------------------------------------------------------------------------------------
# dexrl sysid
# --------------------------------------------------------------------------------------------


def test_cli_end_to_end(tmp_path, capsys):
    data, out, xml = tmp_path / "real.npz", tmp_path / "fitted.json", tmp_path / "hand.xml"
    argv = ["--make-synthetic", str(data), "--hand", HAND, "--perturb", "damping=1.5"]
    assert sysid.main(argv + ["--steps", "30", "--seed", "1"]) == 0
    assert sysid.load_trajectory(data).truth["damping"] == 1.5
    argv = [str(data), "--params", "damping,kp", "--popsize", "4", "--generations", "3"]
    argv += ["--threads", "1", "--out", str(out), "--export-xml", str(xml)]
    assert sysid.main(argv) == 0
    printed = capsys.readouterr().out
    assert "gen   3" in printed and "parameter" in printed and "factor" in printed

    saved = sysid.read_params(out)
    assert saved["hand"] == HAND and set(saved["values"]) == {"damping", "kp"}
    assert saved["evaluations"] == 3 * 5 and saved["score_after"] <= saved["score_before"]
    joint, damping = next(iter(saved["values"]["damping"].items()))
    model = mujoco.MjModel.from_xml_path(str(xml))
    assert model.dof_damping[model.joint(joint).dofadr[0]] == pytest.approx(damping)
    applied = sysid.apply_params(sysid.hand_model(HAND), saved)
    assert applied.dof_damping[applied.joint(joint).dofadr[0]] == pytest.approx(damping)


@pytest.mark.parametrize(
    "argv, match",
    [
        (["{tmp}/missing.npz"], "does not exist"),
        (["--make-synthetic", "{tmp}/s.npz", "--hand", "no-such-hand"], "unknown hand"),
        (["--make-synthetic", "{tmp}/s.npz", "--hand", HAND, "--perturb", "mass=2"], "PARAM="),
        (["--make-synthetic", "{tmp}/s.npz"], "needs --hand"),
        (["{good}", "--params", "damping,stiffness"], "valid parameters: damping, kp"),
        (["{good}", "--bounds", "2,5"], "0 < low < 1 < high"),
        (["{lacking}"], "has no joint NOPE"),
        ([], "give a TRAJECTORY"),
    ],
)
def test_cli_refuses_bad_input(tmp_path, capsys, ctrl, argv, match):
    traj = _short(ctrl, steps=5)
    good = _save(tmp_path / "good.npz", traj)
    lacking = _save(tmp_path / "lacking.npz", traj, joints=("NOPE",) + traj.joints[1:])
    argv = [a.format(tmp=tmp_path, good=good, lacking=lacking) for a in argv]
    assert sysid.main(argv + ["--out", str(tmp_path / "f.json")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dexrl sysid: ") and match in err
    assert not (tmp_path / "f.json").exists() and not (tmp_path / "s.npz").exists()
