"""Grasping from height maps: the height map, the grasp primitive and the Gymnasium env."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import torch

from dexrl.models import menagerie_files
from dexrl.tasks import heightmap as hm

needs_menagerie = pytest.mark.skipif(
    not all(
        menagerie_files.available(n)
        for n in ("universal_robots_ur5e", "shadow_dexee", "robotiq_2f85")
    ),  # fmt: skip
    reason="needs the Menagerie UR5e, DEX-EE and 2F-85 (set MENAGERIE_ROOT)",
)


# ------------------------------------------------------------------------------ height map
def test_grid_cells_and_world_points_agree():
    g = hm.Grid.centred((0.45, 0.0))
    assert math.isclose(g.x_min, 0.45 - 0.224) and math.isclose(g.y_max, 0.224)
    r, c = g.cell_of(*g.world_of(np.array([0, 17, 223]), np.array([5, 100, 223])))
    assert r.tolist() == [0, 17, 223] and c.tolist() == [5, 100, 223]
    # row 0 is the +y edge, column 0 the −x edge
    x, y = g.world_of(0, 0)
    assert x < 0.45 and y > 0.0


def test_heightmap_keeps_the_highest_point_and_its_colour():
    g = hm.Grid(x_min=0.0, y_max=0.01, size=5, resolution=0.002)
    pts = torch.tensor([[0.001, 0.009, 0.02], [0.0012, 0.0088, 0.05], [0.005, 0.005, 0.01],
                        [0.5, 0.5, 1.0], [0.001, 0.009, float("nan")]])  # fmt: skip
    col = torch.tensor([[1, 1, 1], [200, 0, 0], [0, 9, 0], [5, 5, 5], [7, 7, 7]], dtype=torch.uint8)
    h, c = hm.heightmap(pts, col, g)
    assert h.shape == (5, 5) and c.shape == (5, 5, 3)
    assert h[0, 0] == pytest.approx(0.05) and c[0, 0].tolist() == [200, 0, 0]
    assert h[2, 2] == pytest.approx(0.01) and c[2, 2].tolist() == [0, 9, 0]
    assert int((h > 0).sum()) == 2  # the point outside the grid and the NaN are dropped


def test_depth_back_projection_of_a_plane():
    cam = hm.Camera(width=8, height=6, fx=10.0, fy=10.0, cx=4.0, cy=3.0,
                    pos=np.array([1.0, 2.0, 3.0]), rot=np.eye(3))  # fmt: skip
    pts = hm.depth_to_points(torch.full((6, 8), 2.0, dtype=torch.float64), cam)
    assert pts.shape == (48, 3)
    assert torch.allclose(pts[:, 2], torch.full((48,), 1.0, dtype=torch.float64))
    # the first pixel (top left of the image) looks left (−x) and up (+y) of the camera
    assert pts[0, 0] < 1.0 and pts[0, 1] > 2.0


def _box_scene() -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    wb = spec.worldbody
    wb.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1], rgba=[0.5, 0.5, 0.5, 1])
    wb.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03, 0.03, 0.04], pos=[0.05, -0.02, 0.04],
                rgba=[1, 0, 0, 1])  # fmt: skip
    wb.add_camera(name="top", pos=[0.0, 0.0, 0.9], fovy=40.0)
    wb.add_light(pos=[0, 0, 1.5], dir=[0, 0, -1])
    return spec.compile()


def test_rendered_height_map_sees_the_box():
    m = _box_scene()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    grid = hm.Grid.centred((0.0, 0.0))
    try:
        cam = hm.HeightMapCamera(m, "top", 448, grid)
    except Exception as e:  # no OpenGL context on this machine
        pytest.skip(f"offscreen rendering unavailable ({e})")
    color, height = cam.observe(d)
    cam.close()
    r, c = grid.cell_of(0.05, -0.02)
    assert height[r, c] == pytest.approx(0.08, abs=0.003)
    rgb = color[r, c].astype(int)
    assert rgb[0] > rgb[1] + 60 and rgb[0] > rgb[2] + 60  # red
    r, c = grid.cell_of(-0.15, 0.15)
    assert height[r, c] == pytest.approx(0.0, abs=0.002)
    # every cell was seen but those the box hides from the (perspective) camera
    assert (color.sum(-1) > 0).mean() > 0.97


# ------------------------------------------------------------------------------ scene, env
def test_scenarios_and_grippers_are_checked():
    from dexrl.models import grasp_scene as gs

    with pytest.raises(ValueError, match="unknown scenario 'pyramid'; valid: small-sphere"):
        gs.scenario_objects("pyramid")
    with pytest.raises(ValueError, match="unknown gripper 'suction'"):
        gs.grasp_scene("suction", "cube")
    with pytest.raises(ValueError, match="camera_fovy"):
        gs.GraspSceneConfig(camera_fovy=-1.0)
    assert len(gs.scenario_objects("clutter")) == 10


def _place(env, k: int, xy, kind: str) -> np.ndarray:
    from dexrl.models import grasp_scene as gs

    env.reset(seed=0)
    for j in range(len(env.kinds)):
        env.primitive.park(env.data, j)
    a = env.primitive.obj_qadr[k]
    h = gs.object_half_height(kind, env.cfg.scene)
    env.data.qpos[a : a + 7] = (*xy, h + 0.002, 1.0, 0.0, 0.0, 0.0)
    env.present[:] = False
    env.present[k] = True
    mujoco.mj_step(env.model, env.data, nstep=300)
    env._observe()
    return np.array(env.grid.cell_of(*xy))


@needs_menagerie
@pytest.mark.parametrize("gripper", ["three-finger", "two-finger"])
def test_a_centred_grasp_lifts_a_cube_and_ends_the_episode(gripper):
    from dexrl.envs.grasp import GraspEnv

    env = GraspEnv(gripper, "cube")
    row, col = _place(env, 0, (0.47, 0.03), "cube")
    obs, reward, terminated, truncated, info = env.step((0, row, col))
    assert info["success"] and reward == 1.0, info
    assert terminated and not truncated and info["objects_left"] == 0
    assert info["object"] == "cube" and info["grasp_point"][2] == pytest.approx(0.05, abs=0.004)
    # the grasped cube was taken out: the height map is flat again
    assert obs["depth"].max() < 0.005
    env.close()


@needs_menagerie
@pytest.mark.parametrize("gripper, lifted", [("three-finger", True), ("two-finger", False)])
def test_the_large_sphere_is_too_wide_for_the_parallel_gripper(gripper, lifted):
    """The 100 mm sphere: the three-finger hand lifts it from above its centre, the 85 mm
    2F-85 cannot close on it."""
    from dexrl.envs.grasp import GraspEnv

    env = GraspEnv(gripper, "large-sphere")
    row, col = _place(env, 0, (0.45, -0.02), "large-sphere")
    _, reward, _, _, info = env.step((2, row, col))
    assert info["success"] is lifted and reward == float(lifted), info
    env.close()


@needs_menagerie
def test_env_spaces_bad_actions_and_a_miss():
    import gymnasium as gym

    import dexrl  # noqa: F401

    env = gym.make("dexrl/Grasp-v0", gripper="two-finger", scenario="large-sphere")
    obs, info = env.reset(seed=3)
    assert obs["color"].shape == (224, 224, 3) and obs["color"].dtype == np.uint8
    assert obs["depth"].shape == (224, 224) and obs["depth"].dtype == np.float32
    assert env.observation_space.contains(obs)
    assert info["objects_left"] == 3
    assert 0.09 < obs["depth"].max() < 0.105  # the large spheres' tops
    assert env.action_space.nvec.tolist() == [16, 224, 224]
    for bad, msg in (([0, 1], "3 integers"), ([16, 0, 0], "out of range"),
                     ([0.5, 1, 1], "3 integers"), ([0, -1, 5], "out of range")):  # fmt: skip
        with pytest.raises(ValueError, match=msg):
            env.step(np.array(bad))
    # a corner of the table, far from every object: a clean miss, not a crash
    obs, reward, terminated, truncated, info = env.step((3, 0, 0))
    assert reward == 0.0 and not info["success"] and info["attempts"] == 1
    assert info["reason"] in ("empty", "ik")
    env.close()
