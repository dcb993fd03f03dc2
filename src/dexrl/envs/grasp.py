"""Grasping from height maps as a Gymnasium env (docs/tasks/grasp.md):
``gymnasium.make("dexrl/Grasp-v0", gripper="three-finger" | "two-finger", scenario=...)``.

One step is one grasp attempt. The observation is the top-down height map of the workspace,
``{"color": uint8 [224, 224, 3], "depth": float32 [224, 224]}`` (height above the table, m);
the action ``(rotation, row, col)`` of ``MultiDiscrete([16, 224, 224])`` grasps at the world
point under height-map cell (row, col), at the cell's height, with the gripper's closing axis
at ``rotation · 22.5°`` about the vertical. Reward 1 on a successful grasp, else 0. The
episode ends (terminated) when no object is left in the workspace, and is truncated after
``max_attempts`` attempts.

This env is not a :class:`dexrl.envs.core.BatchEnv` task: an action is a whole scripted motion
of one world (hundreds of physics steps, three IK solves and a render), so it steps one MuJoCo
world directly; the learner batches over rotations and pixels instead (docs/architecture.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import gymnasium as gym
import mujoco
import numpy as np

from dexrl.models import grasp_scene as gs
from dexrl.models.scenes import look_at
from dexrl.tasks import grasp_primitive as gp
from dexrl.tasks import heightmap as hm

ENV_ID = "dexrl/Grasp-v0"
NUM_ROTATIONS = 16
PALETTE = np.array([[0.85, 0.2, 0.2], [0.2, 0.65, 0.25], [0.2, 0.35, 0.85], [0.9, 0.75, 0.15],
                    [0.6, 0.3, 0.75], [0.95, 0.5, 0.1], [0.15, 0.7, 0.75], [0.9, 0.4, 0.6]])  # fmt: skip
"""Object colours (RGB in [0, 1]); each reset paints every object one of them at random."""


@dataclass(frozen=True)
class GraspConfig:
    """The grasping env's settings."""

    scene: gs.GraspSceneConfig = field(default_factory=gs.GraspSceneConfig)
    primitive: gp.PrimitiveConfig = field(default_factory=gp.PrimitiveConfig)
    heightmap_size: int = 224
    """Height-map cells per side."""
    heightmap_resolution: float = 0.002
    """Cell size (m); size × resolution is the workspace (0.448 m)."""
    max_attempts: int = 0
    """Attempts before truncation; 0: twice the number of objects dropped."""
    drop_margin: float = 0.06
    """Objects are dropped at least this far (m) inside the workspace's edges."""
    settle_time: float = 1.5
    """Seconds the dropped objects get to come to rest."""
    clutter_min: int = 8
    """``clutter`` drops between clutter_min and all 10 of its objects."""

    def __post_init__(self) -> None:
        if self.heightmap_size < 8 or not self.heightmap_resolution > 0:
            raise ValueError("heightmap_size must be >= 8 and heightmap_resolution > 0")
        if self.max_attempts < 0 or self.settle_time < 0 or self.drop_margin < 0:
            raise ValueError("max_attempts, settle_time and drop_margin must be >= 0")


PRESETS: dict[str, GraspConfig] = {"paper": GraspConfig(), "cpu": GraspConfig()}
"""The grasping env's named settings (the same scene either way; the learner presets
differ)."""


def yaw_of(rotation: int) -> float:
    """The gripper's closing-axis angle (rad) of rotation index ``rotation``."""
    return 2 * math.pi * rotation / NUM_ROTATIONS


class GraspEnv(gym.Env):
    """See the module doc; ``hand`` is another name for ``gripper``. ``info``: ``success``,
    ``objects_left``, ``grasp_point`` (world, m), ``reason`` (the primitive's outcome),
    ``object`` (kind grasped or touched, "" if none), ``fingers``, ``attempts``."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(self, gripper: str = "three-finger", scenario: str = "mixed",
                 cfg: GraspConfig | None = None, render_mode: str | None = None,
                 hand: str | None = None) -> None:  # fmt: skip
        gripper = hand or gripper  # ``hand``, as every dexrl env names it (dexrl.pretrained)
        if gripper not in gs.GRIPPERS:
            raise ValueError(f"unknown gripper '{gripper}'; valid: {', '.join(gs.GRIPPERS)}")
        if scenario not in gs.SCENARIOS:
            raise ValueError(f"unknown scenario '{scenario}'; valid: {', '.join(gs.SCENARIOS)}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.cfg = cfg or GraspConfig()
        self.gripper, self.scenario, self.render_mode = gripper, scenario, render_mode
        self.kinds = gs.scenario_objects(scenario)
        spec = gs.grasp_scene(gripper, scenario, self.cfg.scene)
        spec.worldbody.add_camera(name="view", pos=[1.25, -0.75, 0.75],
                                  xyaxes=look_at((1.25, -0.75, 0.75), (0.45, 0.0, 0.05)))  # fmt: skip
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.primitive = gp.GraspPrimitive(self.model, gripper, len(self.kinds),
                                           self.cfg.primitive)  # fmt: skip
        s, res = self.cfg.heightmap_size, self.cfg.heightmap_resolution
        self.grid = hm.Grid.centred(self.cfg.scene.workspace_center, s, res)
        self.camera = hm.HeightMapCamera(self.model, "top", self.cfg.scene.camera_resolution,
                                         self.grid)  # fmt: skip
        self.observation_space = gym.spaces.Dict({
            "color": gym.spaces.Box(0, 255, (s, s, 3), np.uint8),
            "depth": gym.spaces.Box(0.0, 1.0, (s, s), np.float32),
        })  # fmt: skip
        self.action_space = gym.spaces.MultiDiscrete([NUM_ROTATIONS, s, s])
        self._viewer: mujoco.Renderer | None = None
        self.present = np.zeros(len(self.kinds), dtype=bool)
        self.attempts, self.max_attempts = 0, 1
        self._obs: dict[str, np.ndarray] | None = None

    # ---------------------------------------------------------------------------- helpers
    def _in_workspace(self) -> np.ndarray:
        """[K] bool: object k lies on the table over the height map's grid."""
        p = self.data.xpos[self.primitive.obj_body]
        return self.grid.inside(*self.grid.cell_of(p[:, 0], p[:, 1])) & (p[:, 2] > -0.05)

    def _tidy(self) -> None:
        """Park the objects that left the workspace; update ``present``."""
        inside = self._in_workspace()
        for k in np.nonzero(self.present & ~inside)[0]:
            self.primitive.park(self.data, int(k))
        self.present &= inside

    def _observe(self) -> dict[str, np.ndarray]:
        color, height = self.camera.observe(self.data)
        self._obs = {"color": color, "depth": np.clip(height, 0.0, 1.0).astype(np.float32)}
        return self._obs

    def _info(self, **extra) -> dict:
        return {"objects_left": int(self.present.sum()), "attempts": self.attempts, **extra}

    def grasp_point(self, row: int, col: int) -> np.ndarray:
        """World point (x, y, height-map z) of height-map cell (row, col)."""
        x, y = self.grid.world_of(row, col)
        return np.array([float(x), float(y), float(self._obs["depth"][row, col])])

    # ---------------------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self.primitive.reset_arm(d)
        n = len(self.kinds)
        count = n
        if self.scenario == "clutter":
            count = int(rng.integers(min(self.cfg.clutter_min, n), n + 1))
        chosen = np.sort(rng.choice(n, size=count, replace=False))
        half = self.grid.size * self.grid.resolution / 2 - self.cfg.drop_margin
        cx, cy = self.cfg.scene.workspace_center
        self.present[:] = False
        m.geom_rgba[list(self.primitive.obj_geom), :3] = PALETTE[rng.integers(len(PALETTE), size=n)]
        for i, k in enumerate(chosen):
            q = rng.normal(size=4)
            a = self.primitive.obj_qadr[k]
            d.qpos[a : a + 3] = (cx + rng.uniform(-half, half), cy + rng.uniform(-half, half),
                                 0.08 + 0.07 * i)  # fmt: skip
            d.qpos[a + 3 : a + 7] = q / np.linalg.norm(q)
            self.present[k] = True
        mujoco.mj_forward(m, d)
        mujoco.mj_step(m, d, nstep=max(1, int(self.cfg.settle_time / m.opt.timestep)))
        self._tidy()
        self.attempts = 0
        self.max_attempts = self.cfg.max_attempts or 2 * count
        return self._observe(), self._info()

    def step(self, action):
        a = np.asarray(action)
        numeric = np.issubdtype(a.dtype, np.integer) or (
            np.issubdtype(a.dtype, np.floating)
            and bool(np.all(np.isfinite(a) & (a == np.round(a))))
        )
        if a.shape != (3,) or not numeric:
            raise ValueError(f"action must be 3 integers (rotation, row, col), got {action!r}")
        rot, row, col = (int(v) for v in a)
        s = self.grid.size
        if not (0 <= rot < NUM_ROTATIONS and 0 <= row < s and 0 <= col < s):
            raise ValueError(f"action {tuple(a.tolist())} out of range: rotation in [0, "
                             f"{NUM_ROTATIONS}), row and col in [0, {s})")  # fmt: skip
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        point = self.grasp_point(row, col)
        out = self.primitive.attempt(self.data, point, yaw_of(rot))
        if out.success:
            self.present[out.object] = False
        self._tidy()
        self.attempts += 1
        obs = self._observe()
        terminated = not self.present.any()
        truncated = not terminated and self.attempts >= self.max_attempts
        info = self._info(success=out.success, grasp_point=point, reason=out.reason,
                          object=self.kinds[out.object] if out.object >= 0 else "",
                          fingers=out.fingers)  # fmt: skip
        return obs, float(out.success), terminated, truncated, info

    def render(self):
        """An RGB frame of the scene from the side (``render_mode="rgb_array"``)."""
        if self._viewer is None:
            self._viewer = mujoco.Renderer(self.model, height=480, width=640)
        self._viewer.update_scene(self.data, camera="view")
        return self._viewer.render().copy()

    def close(self) -> None:
        self.camera.close()
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
