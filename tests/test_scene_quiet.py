"""Scene builds print no MuJoCo warning, and the attached hand keeps its names and placement.

MuJoCo prints its warnings from C (not through Python's ``warnings``), so the quiet check runs
the scene build in a subprocess and reads its stderr.
"""

from __future__ import annotations

import subprocess
import sys

import mujoco
import numpy as np
import pytest

from dexrl.models import hands, menagerie
from dexrl.models.scenes import attach_hand, compile_scene, reorient_scene

HANDS = [
    "shadow-like",
    pytest.param(
        "shadow_hand",
        marks=pytest.mark.skipif(
            not menagerie.available("shadow_hand"),
            reason="MuJoCo Menagerie model shadow_hand not found: set MENAGERIE_ROOT",
        ),
    ),
]

_BUILD = """
import sys, tempfile, os
import mujoco
from dexrl.models import hands
from dexrl.models.scenes import reorient_scene, compile_scene
spec = reorient_scene(hands.get(sys.argv[1]))
model = compile_scene(spec)
path = os.path.join(tempfile.mkdtemp(), "scene.xml")
with open(path, "w") as fh:
    fh.write(spec.to_xml())
mujoco.MjModel.from_xml_path(path)
print("built", model.nu)
"""


def _hinges(model: mujoco.MjModel) -> list[str]:
    return [
        model.joint(j).name
        for j in range(model.njnt)
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
    ]


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, n: int) -> list[str]:
    return [mujoco.mj_id2name(model, obj, i) or "" for i in range(n)]


@pytest.mark.parametrize("name", HANDS)
def test_scene_build_prints_no_mujoco_warning(name):
    out = subprocess.run(
        [sys.executable, "-c", _BUILD, name], capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert "built" in out.stdout
    assert "Attaching" not in out.stderr, out.stderr
    assert "WARNING" not in out.stderr and "Attach conflict" not in out.stderr, out.stderr


@pytest.mark.parametrize("name", HANDS)
def test_scene_keeps_hand_names_and_palm_pose(name):
    hand = hands.get(name)
    model = compile_scene(reorient_scene(hand))
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.site(hand.palm_site).xpos, 0.0, atol=1e-9)
    np.testing.assert_allclose(data.site(hand.palm_site).xmat.reshape(3, 3), np.eye(3), atol=1e-9)
    # every hinge of the scene is the hand's (the cube has a free joint), with the same names;
    # procedural HandSpecs list joints in DoA-table order (thumb first), the model in tree order
    hinges = _hinges(model)
    assert sorted(hinges) == sorted(hand.joints)
    if hand.source == "menagerie":
        assert tuple(hinges) == hand.joints
    assert _names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu) == list(hand.actuators)
    for site in (hand.palm_site, *hand.fingertips.values()):
        assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
    # nothing in the compiled model carries the attach prefix
    for obj, n in (
        (mujoco.mjtObj.mjOBJ_BODY, model.nbody),
        (mujoco.mjtObj.mjOBJ_GEOM, model.ngeom),
        (mujoco.mjtObj.mjOBJ_SITE, model.nsite),
        (mujoco.mjtObj.mjOBJ_TENDON, model.ntendon),
        (mujoco.mjtObj.mjOBJ_EQUALITY, model.neq),
        (mujoco.mjtObj.mjOBJ_SENSOR, model.nsensor),
        (mujoco.mjtObj.mjOBJ_MESH, model.nmesh),
        (mujoco.mjtObj.mjOBJ_MATERIAL, model.nmat),
    ):
        assert not [s for s in _names(model, obj, n) if s.startswith(f"{hand.name}/")]


@pytest.mark.parametrize("name", HANDS)
def test_attach_hand_places_palm_and_matches_the_hand_alone(name):
    hand = hands.get(name)
    pos = np.array([0.1, -0.2, 0.3])
    quat = np.array([0.9, 0.1, -0.3, 0.2])
    quat /= np.linalg.norm(quat)
    scene = mujoco.MjSpec()
    scene.compiler.degree = False
    attach_hand(scene, hand, palm_pos=pos, palm_quat=quat)
    model = compile_scene(scene)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.site(hand.palm_site).xpos, pos, atol=1e-9)
    want = np.zeros(9)
    mujoco.mju_quat2Mat(want, quat)
    np.testing.assert_allclose(data.site(hand.palm_site).xmat, want, atol=1e-9)
    # the scene holds the hand as it is alone: same names, couplings and tendons
    alone = hand.mjspec().compile()
    for obj, n in (
        ("mjOBJ_JOINT", "njnt"),
        ("mjOBJ_ACTUATOR", "nu"),
        ("mjOBJ_TENDON", "ntendon"),
        ("mjOBJ_EQUALITY", "neq"),
        ("mjOBJ_SITE", "nsite"),
        ("mjOBJ_EXCLUDE", "nexclude"),
    ):
        o = getattr(mujoco.mjtObj, obj)
        assert _names(model, o, getattr(model, n)) == _names(alone, o, getattr(alone, n)), obj
    for a in ("wrap_objid", "wrap_prm", "tendon_num", "eq_data", "actuator_trnid"):
        np.testing.assert_array_equal(getattr(model, a), getattr(alone, a), err_msg=a)
    # the scene's options, not the hand's (Shadow's elliptic cones are not carried over)
    assert model.opt.cone == mujoco.MjModel.from_xml_string("<mujoco/>").opt.cone


@pytest.mark.parametrize("name", HANDS)
def test_scene_xml_export_loads(name, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    hand = hands.get(name)
    spec = reorient_scene(hand)
    model = compile_scene(spec)
    path = tmp_path / "scene.xml"
    path.write_text(spec.to_xml())
    loaded = mujoco.MjModel.from_xml_path(str(path))
    assert (loaded.nbody, loaded.njnt, loaded.nu, loaded.ntendon, loaded.nmesh) == (
        model.nbody,
        model.njnt,
        model.nu,
        model.ntendon,
        model.nmesh,
    )
    assert _hinges(loaded) == _hinges(model)
    np.testing.assert_allclose(loaded.body_pos, model.body_pos)
