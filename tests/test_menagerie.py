"""Menagerie hands (Shadow, Allegro, LEAP): counts, fingertip sites, palm frame, file lookup.

Needs the Menagerie model files: set MENAGERIE_ROOT to a folder holding
``<name>/right_hand.xml`` (e.g. ``MENAGERIE_ROOT=/work/shared/menagerie``), or install
mujoco-menagerie with the models downloaded. Without them the tests that read the models are
skipped; the lookup-error tests run regardless.
"""

from __future__ import annotations

import sys
import types
import warnings

import mujoco
import numpy as np
import pytest

from dexrl.models import hands, menagerie

HANDS = tuple(menagerie.MODELS)
# name -> (joints, actuators, couplings, fingers)
COUNTS = {
    "shadow_hand": (24, 20, 4, ("thumb", "index", "middle", "ring", "little")),
    "wonik_allegro": (16, 16, 0, ("thumb", "index", "middle", "ring")),
    "leap_hand": (16, 16, 0, ("thumb", "index", "middle", "ring")),
}

needs_models = pytest.mark.skipif(
    not all(menagerie.available(n) for n in HANDS),
    reason="MuJoCo Menagerie models not found: set MENAGERIE_ROOT to a folder with a Menagerie "
    "checkout (e.g. MENAGERIE_ROOT=/work/shared/menagerie) or install mujoco-menagerie",
)


def _kinematics(spec: mujoco.MjSpec, q: dict[str, float] | None = None):
    model = spec.compile()
    data = mujoco.MjData(model)
    for name, value in (q or {}).items():
        data.joint(name).qpos[0] = value
    mujoco.mj_kinematics(model, data)
    return model, data


def _in_palm(data: mujoco.MjData, site: str) -> np.ndarray:
    palm = data.site(hands.PALM_SITE)
    return palm.xmat.reshape(3, 3).T @ (data.site(site).xpos - palm.xpos)


def test_registered_without_files(monkeypatch, tmp_path):
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    assert set(HANDS) <= set(hands.names())


def test_missing_models_message(monkeypatch, tmp_path):
    monkeypatch.setenv("MENAGERIE_ROOT", str(tmp_path))
    assert menagerie.menagerie_root() == tmp_path
    for name in HANDS:
        assert not menagerie.available(name)
        with pytest.raises(FileNotFoundError) as err:
            menagerie.load(name)
        msg = str(err.value)
        assert isinstance(err.value, menagerie.MenagerieNotFoundError)
        assert name in msg and "could not be found" in msg and str(tmp_path) in msg
        assert "set MENAGERIE_ROOT to a folder with a MuJoCo Menagerie checkout" in msg
        assert "install mujoco-menagerie with internet access" in msg


def test_missing_package_message(monkeypatch):
    monkeypatch.delenv("MENAGERIE_ROOT", raising=False)
    monkeypatch.setitem(sys.modules, "mujoco_menagerie", None)  # import fails
    assert menagerie.menagerie_root() is None
    assert not menagerie.available("leap_hand")
    with pytest.raises(menagerie.MenagerieNotFoundError, match="not installed"):
        menagerie.model_xml("leap_hand")


def _fake_package(folder=None, cached=True, error=None):
    class Robot:
        def path(self, cache=None, progress=None):
            if error is not None:
                raise error
            return folder

    mod = types.ModuleType("mujoco_menagerie")
    mod.get = lambda name: Robot()
    mod.Cache = lambda: types.SimpleNamespace(is_cached=lambda robot: cached)
    return mod


def test_package_download_failure_message(monkeypatch):
    monkeypatch.delenv("MENAGERIE_ROOT", raising=False)
    fake = _fake_package(error=OSError("no network"))
    monkeypatch.setitem(sys.modules, "mujoco_menagerie", fake)
    with pytest.raises(menagerie.MenagerieNotFoundError, match="internet access") as err:
        menagerie.model_xml("shadow_hand")
    assert "no network" in str(err.value)
    monkeypatch.setitem(sys.modules, "mujoco_menagerie", _fake_package(cached=False))
    assert not menagerie.available("shadow_hand")  # never downloads


@needs_models
def test_package_path_is_used(monkeypatch):
    folder = menagerie.model_xml("leap_hand").parent
    monkeypatch.delenv("MENAGERIE_ROOT", raising=False)
    monkeypatch.setitem(sys.modules, "mujoco_menagerie", _fake_package(folder))
    assert menagerie.available("leap_hand")
    assert menagerie.model_xml("leap_hand") == folder / "right_hand.xml"


@pytest.fixture(scope="module", params=HANDS)
def hand(request) -> hands.HandSpec:
    if not menagerie.available(request.param):
        pytest.skip(f"{request.param}: Menagerie model not found (set MENAGERIE_ROOT)")
    return hands.get(request.param)


@needs_models
def test_counts_and_names(hand):
    njoints, nact, ncoup, fingers = COUNTS[hand.name]
    assert hand.source == "menagerie"
    assert hand.fingers == fingers
    assert (hand.dof, hand.doa, len(hand.couplings)) == (njoints, nact, ncoup)
    assert sum(hand.doa_per_finger.values()) == hand.doa
    grouped = [j for js in hand.finger_joints.values() for j in js]
    assert sorted(grouped) == sorted(hand.joints)
    assert set(hand.fingertips) == set(fingers) == set(hand.finger_bases)
    assert set(hand.joint_limits) == set(hand.joints)
    assert all(lo < hi for lo, hi in hand.joint_limits.values())
    model, _ = _kinematics(hand.mjspec())
    for j in hand.joints:
        assert model.joint(j).type == mujoco.mjtJoint.mjJNT_HINGE
        np.testing.assert_allclose(model.joint(j).range, hand.joint_limits[j])
    for a in hand.actuators:
        model.actuator(a)
    for s in (hand.palm_site, *hand.fingertips.values()):
        model.site(s)
    width, length = hand.palm_extent
    assert 0.06 < width < 0.15 and 0.06 < length < 0.15


@needs_models
def test_shadow_details():
    h = hands.get("shadow_hand")
    assert h.finger_joints["wrist"] == ("rh_WRJ2", "rh_WRJ1")
    assert h.doa_per_finger == {
        "thumb": 5,
        "index": 3,
        "middle": 3,
        "ring": 3,
        "little": 3,
        "wrist": 2,
        "palm": 1,
    }
    assert ("rh_FFJ1", "rh_FFJ2", 1.0) in h.couplings
    assert {c[1] for c in h.couplings} == {"rh_FFJ2", "rh_MFJ2", "rh_RFJ2", "rh_LFJ2"}
    assert h.joints[0] == "rh_WRJ2" and "rh_A_FFJ0" in h.actuators


@needs_models
def test_builder_is_fresh(hand):
    a, b = hand.mjspec(), hand.mjspec()
    assert a is not b
    a.site(hand.palm_site).pos = [1.0, 2.0, 3.0]
    assert list(b.site(hand.palm_site).pos) != [1.0, 2.0, 3.0]
    assert list(hand.mjspec().site(hand.palm_site).pos) != [1.0, 2.0, 3.0]


@needs_models
def test_fingertips_at_tips(hand):
    model, data = _kinematics(hand.mjspec())
    palm = data.site(hand.palm_site)
    for finger, site in hand.fingertips.items():
        tip = _in_palm(data, site)
        base = np.asarray(hand.finger_bases[finger])
        assert np.linalg.norm(tip) > np.linalg.norm(base) + 0.05, finger
        # beyond the distal joint, at the end of the finger's last link
        body = model.site(site).bodyid[0]
        while model.body_jntnum[body] == 0:
            body = model.body_parentid[body]
        distal = model.body_jntadr[body] + model.body_jntnum[body] - 1
        anchor = palm.xmat.reshape(3, 3).T @ (data.xanchor[distal] - palm.xpos)
        assert 0.015 < np.linalg.norm(tip - anchor) < 0.07, finger
    pos, _ = hands.palm_pose(hand.mjspec())
    assert np.allclose(pos, palm.xpos)


@needs_models
def test_palm_frame(hand):
    """Fingers point +y, thumb is on +x of the little side, fingers curl toward +z."""
    spec = hand.mjspec()
    _, data = _kinematics(spec)
    fingers = [f for f in hand.fingers if f != "thumb"]
    open_tips = {f: _in_palm(data, hand.fingertips[f]) for f in hand.fingers}
    for f in fingers:
        assert open_tips[f][1] > 0.1, (f, open_tips[f])
        assert open_tips[f][1] > hand.finger_bases[f][1] + 0.05
        assert abs(open_tips[f][2]) < 0.03  # extended fingers lie along the palm
    xs = [hand.finger_bases[f][0] for f in fingers]
    assert xs == sorted(xs, reverse=True)  # index … little: thumb side first
    assert hand.finger_bases["thumb"][0] > hand.finger_bases[fingers[-1]][0]
    # curl every finger joint halfway to its upper limit
    q = {
        j: 0.5 * hand.joint_limits[j][1]
        for f in fingers
        for j in hand.finger_joints[f]
        if hand.joint_limits[j][1] > 0
    }
    _, data = _kinematics(spec, q)
    for f in fingers:
        curled = _in_palm(data, hand.fingertips[f])
        assert curled[2] - open_tips[f][2] > 0.03, (f, curled, open_tips[f])
        assert curled[1] < open_tips[f][1]
    # the palm site sits mid-palm on its surface: the fingers start between it and the palm's end
    bx, by, bz = hand.finger_bases["middle"]
    assert abs(bx) < 0.02 and 0.02 < by < hand.palm_extent[1] and abs(bz) < 0.03


@needs_models
@pytest.mark.parametrize("how", ["attach", "attach_body"])
def test_attach_into_scene(hand, how, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # mesh paths must not depend on the working directory
    scene = mujoco.MjSpec()
    scene.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    frame = scene.worldbody.add_frame(pos=[0, 0, 0.3])
    child = hand.mjspec()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # option conflicts, empty prefix
        if how == "attach":
            scene.attach(child, frame=frame, prefix="")
        else:
            frame.attach_body(child.worldbody.first_body(), prefix="")
        model = scene.compile()
    assert model.nu == hand.doa and model.njnt == hand.dof
    for name in (*hand.joints, *hand.actuators):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name) >= 0 or (
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name) >= 0
        )
    for s in (hand.palm_site, *hand.fingertips.values()):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s) >= 0
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data)
    assert np.isfinite(data.qpos).all()
