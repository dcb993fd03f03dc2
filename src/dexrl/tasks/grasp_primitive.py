"""The grasp primitive (docs/tasks/grasp.md "Grasp primitive"): move above the grasp point,
turn the wrist, descend, close the fingers, lift, all simulated with the arm's and the
gripper's own position actuators; the arm's joint targets come from inverse kinematics by
`mink` (differential IK on the MuJoCo model, solved to convergence for each waypoint).

Success (the seed's rule, with our lift test): after the lift the object is held by the
opposing finger and at least one other (three-finger: F1–F2–F3, F1–F3 or F2–F3; two same-side
fingers are not a grasp; two-finger: both pads), the tips of the fingers in contact are closer
than ``finger_distance`` to each other, and the object is at least ``lift_check`` above where
it started. An unreachable point (IK does not converge) is a failed attempt, never an error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from dexrl.models.grasp_scene import (
    GRIPPERS,
    READY_QPOS,
    Gripper,
    arm_with_gripper,
    home_qpos,
    park_pos,
)

ARM_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
              "wrist_2_joint", "wrist_3_joint")  # fmt: skip
PINCH_SITE = "gripper/pinch_site"


@dataclass(frozen=True)
class PrimitiveConfig:
    """Motion and success settings of one grasp attempt."""

    approach_height: float = 0.15
    """Height (m) above the grasp point where the descent starts."""
    grasp_depth: float | None = None
    """How far (m) below the height map's surface at the grasp point the pinch point goes
    (never below the gripper's ``min_height``); None: the gripper's own (three-finger
    0.045, two-finger 0.02)."""
    lift: float = 0.15
    """Lift (m) after closing."""
    lift_check: float = 0.08
    """The object must end at least this far (m) above where it started."""
    finger_distance: float = 0.16
    """Largest distance (m) between the tips of the fingers in contact."""
    move_time: float = 0.6
    """Seconds per arm move (joint targets interpolated linearly)."""
    close_time: float = 0.6
    """Seconds the fingers get to close."""
    settle_time: float = 0.2
    """Seconds the arm waits after each move."""
    ik_tolerance: float = 0.005
    """Largest pinch position error (m) of an IK solution (orientation: 0.05 rad)."""
    ik_iterations: int = 300

    def __post_init__(self) -> None:
        if self.grasp_depth is not None and not (
            math.isfinite(self.grasp_depth) and self.grasp_depth >= 0
        ):
            raise ValueError(
                f"PrimitiveConfig.grasp_depth must be >= 0 or None, got {self.grasp_depth}"
            )
        for name in ("approach_height", "lift", "lift_check",
                     "finger_distance", "move_time", "close_time", "ik_tolerance"):  # fmt: skip
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"PrimitiveConfig.{name} must be a finite number > 0, got {v}")
        if self.settle_time < 0 or self.ik_iterations < 1:
            raise ValueError("settle_time must be >= 0 and ik_iterations >= 1")


@dataclass(frozen=True)
class Outcome:
    """What one attempt did."""

    success: bool
    object: int
    """Index of the object grasped (or touched by the most fingers), −1 if none was touched."""
    reason: str
    """"success", "ik" (unreachable), "empty" (nothing between the fingers), "no-grasp"
    (touched, but not by an opposing pair with its tips close enough), "dropped" (held by an
    opposing pair, but not lifted)."""
    fingers: tuple[str, ...] = ()
    """Fingers touching the object after the lift."""


def down_rotation(yaw: float) -> np.ndarray:
    """The pinch frame pointing down (its z = world −z) with its y axis (the closing
    direction) at angle ``yaw`` (rad) from world x... turned about the vertical."""
    c, s = math.cos(yaw), math.sin(yaw)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    flip = np.diag([1.0, -1.0, -1.0])  # Rx(π)
    return rz @ flip


class GraspIK:
    """Differential IK (mink) of the pinch site of the arm + gripper model, with the arm's
    joint limits; waypoints are solved from a seed configuration to convergence."""

    def __init__(self, gripper: Gripper, cfg: PrimitiveConfig) -> None:
        import mink

        self.mink, self.cfg = mink, cfg
        self.model = arm_with_gripper(gripper).compile()
        self.conf = mink.Configuration(self.model)
        self.task = mink.FrameTask(PINCH_SITE, "site", position_cost=1.0, orientation_cost=0.5,
                                   lm_damping=1e-3)  # fmt: skip
        self.posture = mink.PostureTask(self.model, cost=1e-3)
        self.limits = [mink.ConfigurationLimit(self.model)]
        self.qadr = np.array([self.model.joint(j).qposadr[0] for j in ARM_JOINTS])

    def solve(self, pos, yaw: float, seed: np.ndarray) -> tuple[np.ndarray, bool]:
        """(arm joint angles [6], converged) placing the pinch at ``pos`` pointing down at
        ``yaw``, from the arm configuration ``seed``."""
        mink = self.mink
        q = self.model.qpos0.copy()
        q[self.qadr] = seed
        self.conf.update(q)
        self.posture.set_target(q)
        target = mink.SE3.from_rotation_and_translation(
            mink.SO3.from_matrix(down_rotation(yaw)), np.asarray(pos, dtype=float)
        )
        self.task.set_target(target)
        dt = 0.05
        ok = False
        for _ in range(self.cfg.ik_iterations):
            err = self.task.compute_error(self.conf)
            if np.linalg.norm(err[:3]) < self.cfg.ik_tolerance and np.linalg.norm(err[3:]) < 0.05:
                ok = True
                break
            vel = mink.solve_ik(self.conf, [self.task, self.posture], dt, "daqp", damping=1e-3,
                                limits=self.limits)  # fmt: skip
            self.conf.integrate_inplace(vel, dt)
        return self.conf.q[self.qadr].copy(), ok


class GraspPrimitive:
    """Runs grasp attempts in one MuJoCo world of a grasping scene."""

    def __init__(self, model: mujoco.MjModel, gripper: str, num_objects: int,
                 cfg: PrimitiveConfig | None = None) -> None:  # fmt: skip
        self.model, self.cfg = model, cfg or PrimitiveConfig()
        self.gripper = GRIPPERS[gripper]
        self.ik = GraspIK(self.gripper, self.cfg)
        m = model
        self.arm_qadr = np.array([m.joint(j).qposadr[0] for j in ARM_JOINTS])
        self.arm_act = np.array([m.actuator(a).id for a in
                                 ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2",
                                  "wrist_3")])  # fmt: skip
        self.grip_act = np.array([i for i in range(m.nu) if i not in set(self.arm_act)])
        self.obj_body = np.array([m.body(f"obj{i}").id for i in range(num_objects)])
        self.obj_qadr = np.array([m.joint(f"obj{i}_free").qposadr[0] for i in range(num_objects)])
        self.obj_geom = {m.geom(f"obj{i}_geom").id: i for i in range(num_objects)}
        # finger → the geoms of its roots' subtrees
        from mink import get_subtree_geom_ids

        self.finger_geoms = {
            finger: {g for r in roots for g in get_subtree_geom_ids(m, m.body(f"gripper/{r}").id)}
            for finger, roots in self.gripper.fingers.items()
        }
        self.tips = {f: self._site_or_body(f"gripper/{name}") for f, name in
                     self.gripper.tips.items()}  # fmt: skip
        self.home = home_qpos()
        self.ready = np.array(READY_QPOS)

    def _site_or_body(self, name: str):
        try:
            return ("site", self.model.site(name).id)
        except KeyError:
            return ("body", self.model.body(name).id)

    def _tip_pos(self, data, finger: str) -> np.ndarray:
        kind, i = self.tips[finger]
        return data.site_xpos[i] if kind == "site" else data.xpos[i]

    # ---------------------------------------------------------------------------- motion
    def _run(self, data, seconds: float) -> None:
        mujoco.mj_step(
            self.model, data, nstep=max(1, int(round(seconds / self.model.opt.timestep)))
        )

    def _move(self, data, q_goal: np.ndarray, seconds: float) -> None:
        q0 = data.ctrl[self.arm_act].copy()
        n = max(1, int(round(seconds / self.model.opt.timestep / 10)))
        for k in range(1, n + 1):
            data.ctrl[self.arm_act] = q0 + (q_goal - q0) * (k / n)
            mujoco.mj_step(self.model, data, nstep=10)
        self._run(data, self.cfg.settle_time)

    def set_gripper(self, data, closed: bool) -> None:
        data.ctrl[self.grip_act] = self.gripper.close_ctrl if closed else self.gripper.open_ctrl

    def go_home(self, data) -> None:
        """Open the gripper and move the arm to :func:`home_qpos`."""
        self.set_gripper(data, closed=False)
        self._move(data, self.home, self.cfg.move_time)

    def reset_arm(self, data) -> None:
        """Put the arm at home with the gripper open, at rest (no simulation)."""
        data.qpos[self.arm_qadr] = self.home
        data.qvel[:] = 0
        data.ctrl[self.arm_act] = self.home
        self.set_gripper(data, closed=False)
        mujoco.mj_forward(self.model, data)

    def touching(self, data) -> dict[int, set[str]]:
        """Object index → fingers in contact with it."""
        out: dict[int, set[str]] = {}
        for c in data.contact[: data.ncon]:
            for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                obj = self.obj_geom.get(int(a))
                if obj is None:
                    continue
                for finger, geoms in self.finger_geoms.items():
                    if int(b) in geoms:
                        out.setdefault(obj, set()).add(finger)
        return out

    def attempt(self, data, point, yaw: float) -> Outcome:
        """One grasp at ``point`` (x, y, surface z in the world, m) with the closing axis at
        ``yaw`` (rad), from the arm at home; ends back at home, a grasped object parked."""
        cfg = self.cfg
        x, y, z = (float(v) for v in point)
        depth = self.gripper.grasp_depth if cfg.grasp_depth is None else cfg.grasp_depth
        z_pinch = max(z - depth, self.gripper.min_height)
        above = (x, y, z_pinch + cfg.approach_height)
        q_above, ok1 = self.ik.solve(above, yaw, self.ready)
        q_down, ok2 = self.ik.solve((x, y, z_pinch), yaw, q_above)
        q_lift, ok3 = self.ik.solve((x, y, z_pinch + cfg.lift), yaw, q_down)
        if not (ok1 and ok2 and ok3):
            return Outcome(False, -1, "ik")
        start_z = data.xpos[self.obj_body, 2].copy()
        self.set_gripper(data, closed=False)
        self._move(data, q_above, cfg.move_time)
        self._move(data, q_down, cfg.move_time)
        self.set_gripper(data, closed=True)
        self._run(data, cfg.close_time)
        self._move(data, q_lift, cfg.move_time)
        outcome = self.judge(data, start_z)
        if outcome.success:
            self.park(data, outcome.object)
        self.go_home(data)
        return outcome

    def judge(self, data, start_z: np.ndarray) -> Outcome:
        """The outcome after the lift (the module doc's rule), for the object touched by the
        most fingers; ``start_z`` [K] is every object's height before the attempt."""
        touch = self.touching(data)
        if not touch:
            return Outcome(False, -1, "empty")
        obj, fingers = max(touch.items(), key=lambda kv: len(kv[1]))
        named = tuple(sorted(fingers))
        if self.gripper.opposing not in fingers or len(fingers) < 2:
            return Outcome(False, obj, "no-grasp", named)
        tips = [self._tip_pos(data, f) for f in fingers]
        if max(np.linalg.norm(a - b) for a in tips for b in tips) > self.cfg.finger_distance:
            return Outcome(False, obj, "no-grasp", named)
        if data.xpos[self.obj_body[obj], 2] - start_z[obj] < self.cfg.lift_check:
            return Outcome(False, obj, "dropped", named)
        return Outcome(True, obj, "success", named)

    def park(self, data, obj: int) -> None:
        """Move object ``obj`` to its parking spot below the table (out of the scene)."""
        a = self.obj_qadr[obj]
        data.qpos[a : a + 7] = (*park_pos(obj), 1.0, 0.0, 0.0, 0.0)
        dof = self.model.jnt_dofadr[self.model.body_jntadr[self.obj_body[obj]]]
        data.qvel[dof : dof + 6] = 0
        mujoco.mj_forward(self.model, data)
