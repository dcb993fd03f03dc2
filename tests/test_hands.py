import mujoco
import numpy as np
import pytest

from dexrl.models import hands

DOA_TABLE = {  # docs/tasks/reorient.md §1
    "shadow-like": (
        22,
        18,
        {"thumb": 5, "index": 3, "middle": 3, "ring": 3, "little": 3, "palm": 1},
    ),
    "bice-like": (20, 13, {"thumb": 3, "index": 3, "middle": 3, "ring": 2, "little": 2}),
    "svh-like": (20, 9, {"thumb": 2, "index": 2, "middle": 2, "ring": 1, "little": 1, "palm": 1}),
}


@pytest.mark.parametrize("name", list(DOA_TABLE))
def test_preset_matches_spec_table(name):
    dof, doa, per = DOA_TABLE[name]
    h = hands.get(name)
    assert (h.dof, h.doa) == (dof, doa)
    assert h.doa_per_finger == per
    m = h.mjspec().compile()
    assert m.njnt == dof and m.nu == doa
    assert set(h.fingertips) == set(hands.FINGERS)
    for site in h.fingertips.values():
        assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
    for j, (lo, hi) in h.joint_limits.items():
        assert lo < hi
        assert np.allclose(m.joint(j).range, (lo, hi))


def test_svh_has_no_opposable_thumb():
    assert "THJ5" not in hands.get("svh-like").joints
    assert "THJ5" in hands.get("shadow-like").joints


def test_unknown_hand_lists_valid_names():
    with pytest.raises(KeyError, match="valid hands: shadow-like, bice-like, svh-like"):
        hands.get("robot-hand-9000")


def _table(**over):
    t = {
        "name": "t",
        "fingers": {
            "thumb": {"joints": ["THJ4", "THJ1"], "actuators": [["THJ4"], ["THJ1"]]},
            "index": {
                "joints": ["FFJ3", "FFJ2", "FFJ1"],
                "actuators": [["FFJ3"], ["FFJ2", "FFJ1"]],
            },
        },
    }
    t.update(over)
    return t


def test_custom_table_builds():
    t = hands.parse_table(_table(name="two-finger"))
    assert t.doa() == {"thumb": 2, "index": 2}
    m = hands.build_procedural(t).compile()
    assert m.nu == 4 and m.njnt == 5 and m.neq == 1


@pytest.mark.parametrize(
    "fingers,palm,message",
    [
        (
            {"index": {"joints": ["FFJ3", "FFJ2"], "actuators": [["FFJ3", "FFJ2"], ["FFJ2"]]}},
            None,
            "joint 'FFJ2' is coupled twice",
        ),
        ({"index": {"joints": ["FFJ3"], "actuators": []}}, None, "finger 'index' has no actuation"),
        (
            {"index": {"joints": ["FFJ3", "XXJ9"], "actuators": [["FFJ3"]]}},
            None,
            "unknown joint 'XXJ9' for finger 'index'",
        ),
        (
            {"index": {"joints": ["FFJ3"], "actuators": [["FFJ3", "MFJ3"]]}},
            None,
            "names unknown joint 'MFJ3'",
        ),
        ({"index": {"joints": ["FFJ3", "FFJ2"], "actuators": [["FFJ3"]]}}, None, "driven by no"),
        ({"pinky": {"joints": ["LFJ3"], "actuators": [["LFJ3"]]}}, None, "unknown finger"),
    ],
)
def test_invalid_tables_are_refused(fingers, palm, message):
    t = {"name": "bad", "fingers": fingers}
    if palm:
        t["palm"] = palm
    with pytest.raises(hands.HandTableError, match=message):
        hands.parse_table(t)


def test_yaml_hand(tmp_path):
    import yaml

    p = tmp_path / "mine.yaml"
    p.write_text(yaml.safe_dump(_table(name="yaml-hand")))
    h = hands.get(str(p))
    assert h.name == "yaml-hand" and h.doa == 4
    assert "yaml-hand" in hands.names()


def test_missing_yaml_file():
    with pytest.raises(hands.HandTableError, match="does not exist"):
        hands.load_table("/nonexistent/hand.yaml")


@pytest.mark.parametrize("name", list(DOA_TABLE))
def test_coupled_joint_follows_driver(name):
    h = hands.get(name)
    m = h.mjspec().compile()
    m.opt.gravity[:] = 0
    d = mujoco.MjData(m)
    # drive every actuator to 70 % of its range and let the hand settle
    lo, hi = m.actuator_ctrlrange.T
    d.ctrl[:] = lo + 0.7 * (hi - lo)
    for _ in range(1500):
        mujoco.mj_step(m, d)
    assert h.couplings
    moved = 0
    for follower, driver, coef in h.couplings:
        qf, qd = d.joint(follower).qpos[0], d.joint(driver).qpos[0]
        assert qf == pytest.approx(coef * qd, abs=0.02), (follower, driver)
        moved += abs(qd) > 0.05
    assert moved >= len(h.couplings) // 2  # the drivers really moved


def test_palm_frame_convention():
    h = hands.get("shadow-like")
    spec = h.mjspec()
    p, r = hands.palm_pose(spec)
    m = spec.compile()
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    for f in ("index", "middle", "ring", "little"):
        tip = r.T @ (d.site(h.fingertips[f]).xpos - p)
        assert tip[1] > 0.08  # fingers point along +y of the palm frame
    thumb = r.T @ (d.site(h.fingertips["thumb"]).xpos - p)
    assert thumb[0] > 0.03  # the thumb is on +x
