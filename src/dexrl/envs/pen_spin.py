"""``PenSpinEnv``: a Gymnasium env where a Shadow hand rolls a pen about its axis (SPEC.md §4).

The scene (built with ``mujoco.MjSpec``): the hand — Menagerie ``shadow_hand`` when available,
else the procedural ``shadow-like`` hand (``hand=``) — palm up, its palm site at the world
origin (x: little → thumb, y: wrist → fingers, z: palm normal, up); a free cylindrical pen
lying across the fingers, its axis along the world x axis (body z = world +x, so that its
*start* (body +z) faces the index and thumb, its *end* (body −z) the little finger); touch sensors on the five
fingertips and at three sites on the pen (start, middle, end) — 8 values — and framepos /
framequat sensors of the pen.

Observation: hand joint positions, pen quaternion (framequat), the 8 touch values as
log(1 + N) (``touch=False`` drops them: the no-touch baseline); with ``clock_hz`` > 0 also
a clock (episode progress, sin/cos of a ``clock_hz`` rhythm; not in SPEC.md §4). Action: the actuators named in
``actuators`` (default :data:`KEY_ACTUATORS`, the seven key joints of SPEC.md §4) in [−1, 1],
scaled to their ctrlrange; every other actuator holds :data:`REST` (or 0 clipped to range).
An episode lasts 1000 steps and ends early on a drop or a success (rotation ≥ π − tol).

Positive rotation is the roll towards the palm: flexing the fingers tilts the surface under the
pen and the pen rolls down it; pushing with the thumb and the fingertips rolls it further.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from dexrl.models import hands, scenes
from dexrl.tasks import pen_spin as task

ENV_ID = "dexrl/PenSpin-v0"
PEN_BODY = "pen"
PEN_GEOM = "pen_geom"

# SPEC.md §4: "7 key joints of thumb, index, middle, ring, little". We pick the joints that
# roll a pen lying across the fingers: the thumb's opposition (THJ5) and flexion (THJ4) bring
# its tip onto the pen start/middle; each finger's proximal flexion (J3) tilts the surface under
# the pen; the index also gets its coupled distal flexion (J2+J1) to push the pen start.
KEY_ACTUATORS: dict[str, tuple[str, ...]] = {
    "shadow-like": ("A_THJ5", "A_THJ4", "A_FFJ3", "A_FFJ2", "A_MFJ3", "A_RFJ3", "A_LFJ3"),
    "shadow_hand": (
        "rh_A_THJ5",
        "rh_A_THJ4",
        "rh_A_FFJ3",
        "rh_A_FFJ0",
        "rh_A_MFJ3",
        "rh_A_RFJ3",
        "rh_A_LFJ3",
    ),
}

# The fixed pose of the actuators a policy does not drive (their ctrl; missing → 0 clipped to
# ctrlrange, i.e. a flat hand). The thumb lies beside the palm at 0, clear of the pen.
REST: dict[str, float] = {}


def default_hand() -> str:
    """``shadow_hand`` when the Menagerie model is available, else ``shadow-like``."""
    from dexrl.models import menagerie

    return "shadow_hand" if menagerie.available("shadow_hand") else "shadow-like"


@dataclass(frozen=True)
class PenSceneConfig:
    """The pen and the physics of the scene (SPEC.md §4)."""

    pen_radius: float = 0.008
    """Pen radius (m)."""
    pen_half_length: float = 0.06
    """Half the pen length (m): it spans index to little finger."""
    pen_mass: float = 0.015
    """Pen mass (kg)."""
    pen_y: float = 0.06
    """Where the pen is dropped along the fingers, palm frame (m): near the knuckles."""
    drop_z: float = 0.03
    """Height above the palm plane the pen is dropped from when the start state is made (m)."""
    friction: float = 1.0
    """Sliding friction of the pen."""
    timestep: float = 0.002
    """Physics step (s)."""
    substeps: int = 10
    """Physics steps per control step (control at 50 Hz)."""
    touch_radius: float = 0.016
    """Radius of the fingertip touch zones (m)."""
    settle_time: float = 10.0
    """Longest time (s) the dropped pen is left to settle into the start state; settling stops
    earlier once the pen is at rest. (It used to be a fixed 1 s, after which the pen was still
    rolling: a zero action then rolled it by −1.3 rad over ~6 s and every policy had to fight
    that creep first.)"""


@dataclass(frozen=True)
class PenSpinEnvConfig:
    """Everything that defines a PenSpinEnv; ``dexrl train pen-spin --set`` overrides fields."""

    hand: str = ""
    """Hand name; empty → :func:`default_hand`."""
    actuators: tuple[str, ...] = ()
    """Actuators the policy drives; empty → :data:`KEY_ACTUATORS` of the hand."""
    touch: bool = True
    """Include the 8 touch values in the observation (False: the no-touch baseline)."""
    init_noise: float = 0.005
    """Uniform noise (m) on the pen's initial position along its axis at reset."""
    clock_hz: float = 0.0
    """0 (SPEC.md §4's observation): no clock. > 0: append a clock to the observation, the
    episode progress step/max_steps (which tells the policy the current reward phase, which
    the phase bonuses depend on) and sin/cos(2π · clock_hz · t). A deviation from SPEC.md §4
    used by the ``cpu`` benchmark: without any time input a deterministic policy has no
    rhythm to drive a finger gait with (the PPO policies only spun the pen with their
    sampling noise)."""
    scene: PenSceneConfig = field(default_factory=PenSceneConfig)
    task: task.PenSpinConfig = field(default_factory=task.PenSpinConfig)


def _hand_key(hand: hands.HandSpec) -> str:
    return "shadow_hand" if hand.source == "menagerie" else "shadow-like"


def pen_spin_scene(hand: hands.HandSpec, cfg: PenSceneConfig) -> mujoco.MjSpec:
    """The pen-spinning scene (see the module doc string)."""
    scene = mujoco.MjSpec()
    scene.modelname = f"pen_spin_{hand.name}"
    scene.compiler.degree = False
    scene.option.timestep = cfg.timestep
    scene.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    scenes.attach_hand(scene, hand)
    r, h = cfg.pen_radius, cfg.pen_half_length
    # the fingers' palmar surface is ~3 mm below the palm plane (finger axes at −12 mm)
    z0 = -0.003 + r + 0.002
    # body z = world +x: a +90° rotation about y
    quat = [np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0]
    pen = scene.worldbody.add_body(name=PEN_BODY, pos=[0.0, cfg.pen_y, z0], quat=quat)
    pen.add_freejoint(name="pen_free")
    pen.add_geom(
        name=PEN_GEOM,
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[r, h, 0],
        mass=cfg.pen_mass,
        rgba=[0.1, 0.3, 0.9, 1],
        condim=4,
        friction=[cfg.friction, 0.005, 0.0001],
    )
    # a stripe, so that the roll is visible in renders
    pen.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.001, r * 0.5, h * 0.98],
        pos=[r * 0.95, 0, 0],
        contype=0,
        conaffinity=0,
        mass=0,
        rgba=[1, 1, 1, 1],
    )
    # start (body +z, thumb side), middle, end (body −z, little side): a third of the pen each
    third = 2 * h / 3
    for name, z in zip(task.PEN_SITES, (third, 0.0, -third), strict=True):
        pen.add_site(
            name=f"pen_{name}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[r * 1.6, r * 1.6, third / 2],
            pos=[0, 0, z],
            group=4,
            rgba=[1, 0, 0, 0.1],
        )
    scenes.add_touch_sensors(scene, hand, radius=cfg.touch_radius)
    for name in task.PEN_SITES:
        scene.add_sensor(
            name=f"touch_pen_{name}",
            type=mujoco.mjtSensor.mjSENS_TOUCH,
            objtype=mujoco.mjtObj.mjOBJ_SITE,
            objname=f"pen_{name}",
        )
    for kind, typ in (
        ("pos", mujoco.mjtSensor.mjSENS_FRAMEPOS),
        ("quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT),
    ):
        scene.add_sensor(
            name=f"pen_{kind}", type=typ, objtype=mujoco.mjtObj.mjOBJ_BODY, objname=PEN_BODY
        )
    scenes.add_visuals(scene, lookat=(0.0, cfg.pen_y, 0.0))
    return scene


def check_actuators(names: tuple[str, ...] | list[str], valid: list[str]) -> tuple[str, ...]:
    """Refuse unknown actuator names, naming them and listing the valid ones."""
    names = tuple(names)
    bad = [n for n in names if n not in valid]
    if bad:
        raise ValueError(f"unknown actuator(s) {bad}; valid actuators: {', '.join(valid)}")
    if not names:
        raise ValueError(f"actuators must name at least one; valid actuators: {', '.join(valid)}")
    if len(set(names)) != len(names):
        raise ValueError(f"actuators listed twice in {list(names)}")
    return names


class PenSpinEnv(gym.Env):
    """Single-world pen spinning (SPEC.md §4); see the module doc string."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        hand: str | None = None,
        actuators: list[str] | tuple[str, ...] | None = None,
        touch: bool = True,
        sparse: bool = False,
        render_mode: str | None = None,
        config: PenSpinEnvConfig | None = None,
        **overrides: Any,
    ) -> None:
        cfg = config or PenSpinEnvConfig()
        if hand is not None:
            cfg = replace(cfg, hand=hand)
        if isinstance(actuators, str):
            actuators = [a for a in actuators.split(",") if a]
        if actuators is not None:
            cfg = replace(cfg, actuators=tuple(actuators))
        cfg = replace(cfg, touch=bool(touch) and cfg.touch)
        if sparse:
            cfg = replace(cfg, task=replace(cfg.task, sparse=True))
        if overrides:
            cfg = apply_overrides(cfg, overrides)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode '{render_mode}' unsupported; valid: rgb_array")
        self.cfg = cfg
        self.render_mode = render_mode
        self.hand = hands.get(cfg.hand or default_hand())
        self.spec_ = pen_spin_scene(self.hand, cfg.scene)
        self.model = self.spec_.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        valid = [m.actuator(i).name for i in range(m.nu)]
        act = cfg.actuators or KEY_ACTUATORS[_hand_key(self.hand)]
        self.actuators = check_actuators(act, valid)
        # names → indices, once (STYLE.md principle 3)
        self._act = np.array([valid.index(a) for a in self.actuators])
        lo, hi = m.actuator_ctrlrange[self._act].T
        self._lo, self._hi = lo.copy(), hi.copy()
        rest = np.array([REST.get(n, 0.0) for n in valid])
        self._rest = np.clip(rest, m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1])
        self._qpos_adr = np.array([m.joint(j).qposadr[0] for j in self.hand.joints])
        self._pen_body = m.body(PEN_BODY).id
        self._pen_geom = m.geom(PEN_GEOM).id
        self._pen_qadr = m.joint("pen_free").qposadr[0]
        self._pen_dadr = m.joint("pen_free").dofadr[0]
        self._touch_adr = np.array([m.sensor(n).adr[0] for n in task.TOUCH_NAMES])
        self._pos_adr = m.sensor("pen_pos").adr[0]
        self._quat_adr = m.sensor("pen_quat").adr[0]
        tip_bodies = [m.site(self.hand.fingertips[f]).bodyid[0] for f in task.FINGERS]
        self._finger_of_body = {int(b): i for i, b in enumerate(tip_bodies)}
        palm = m.site(self.hand.palm_site).id
        mujoco.mj_kinematics(m, self.data)
        self._palm_pos = self.data.site_xpos[palm].copy()
        self._palm_rot = self.data.site_xmat[palm].reshape(3, 3).copy()
        self.dt = cfg.scene.timestep * cfg.scene.substeps
        n_obs = len(self._qpos_adr) + 4 + (len(task.TOUCH_NAMES) if cfg.touch else 0)
        n_obs += 3 if cfg.clock_hz > 0 else 0
        self.observation_space = spaces.Box(-np.inf, np.inf, (n_obs,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (len(self.actuators),), np.float32)
        self._renderer: mujoco.Renderer | None = None
        self._settle()
        self._paid = np.zeros((1, len(task.PHASES)), dtype=bool)
        self._step = 0
        self.rotation = 0.0

    # -- reading the state ------------------------------------------------------------------
    def touch_values(self) -> np.ndarray:
        """[8] raw touch values (N): 5 fingertips, then the pen's start, middle, end."""
        return self.data.sensordata[self._touch_adr].copy()

    def pen_quat(self) -> np.ndarray:
        return self.data.sensordata[self._quat_adr : self._quat_adr + 4].copy()

    def pen_pos_palm(self) -> np.ndarray:
        """Pen centre in the palm frame [3]."""
        p = self.data.sensordata[self._pos_adr : self._pos_adr + 3]
        return self._palm_rot.T @ (p - self._palm_pos)

    def contact_matrix(self) -> np.ndarray:
        """[5 fingers, 3 pen sites] bool: fingertip (distal link) f touches pen third s."""
        out = np.zeros((len(task.FINGERS), len(task.PEN_SITES)), dtype=bool)
        d, m = self.data, self.model
        xpos, xmat = d.xpos[self._pen_body], d.xmat[self._pen_body].reshape(3, 3)
        third = self.cfg.scene.pen_half_length / 3
        for c in d.contact[: d.ncon]:
            if c.geom1 == self._pen_geom:
                other = c.geom2
            elif c.geom2 == self._pen_geom:
                other = c.geom1
            else:
                continue
            f = self._finger_of_body.get(int(m.geom_bodyid[other]))
            if f is None:
                continue
            z = (xmat.T @ (c.pos - xpos))[2]
            s = 0 if z > third else (2 if z < -third else 1)
            out[f, s] = True
        return out

    def _obs(self) -> np.ndarray:
        parts = [self.data.qpos[self._qpos_adr], self.pen_quat()]
        if self.cfg.touch:
            parts.append(np.log1p(self.touch_values()))
        if self.cfg.clock_hz > 0:
            w = 2 * np.pi * self.cfg.clock_hz * self._step * self.dt
            progress = self._step / self.cfg.task.max_episode_steps
            parts.append(np.array([progress, np.sin(w), np.cos(w)]))
        return np.concatenate(parts).astype(np.float32)

    # -- the env contract -------------------------------------------------------------------
    def _settle(self) -> None:
        """The start state, computed once: the hand at its zero-action pose, the pen at rest.

        The hand first moves to the pose a zero action commands (driven actuators mid-range,
        the others at :data:`REST`) with the pen held clear above it; then the pen is dropped
        across the fingers and left to settle, rolling into the crease between the flexed
        fingers and the palm, until it is at rest (``scene.settle_time``). Starting there, a zero
        action does nothing and a rotation needs
        the fingers to roll the pen (SPEC.md §4 asks for a rotation by the fingers).
        """
        m, d, sc = self.model, self.data, self.cfg.scene
        mujoco.mj_resetData(m, d)
        d.ctrl[:] = self._rest
        d.ctrl[self._act] = self.scale_action(np.zeros(len(self._act)))
        qa, da = self._pen_qadr, self._pen_dadr
        held = d.qpos[qa : qa + 7].copy()
        held[2] = 0.5
        for _ in range(int(0.5 / sc.timestep)):
            d.qpos[qa : qa + 7] = held
            d.qvel[da : da + 6] = 0
            mujoco.mj_step(m, d)
        d.qpos[qa : qa + 3] = self._palm_pos + self._palm_rot @ np.array([0.0, sc.pen_y, sc.drop_z])
        d.qvel[da : da + 6] = 0
        # settle until the pen is at rest (checked every 0.1 s, twice in a row, after ≥ 1 s)
        chunk, still = max(1, int(0.1 / sc.timestep)), 0
        for i in range(max(1, int(sc.settle_time / (chunk * sc.timestep)))):
            mujoco.mj_step(m, d, nstep=chunk)
            v = d.qvel[da : da + 6]
            still = still + 1 if (np.abs(v[:3]).max() < 1e-3 and np.abs(v[3:]).max() < 1e-2) else 0
            if still >= 2 and (i + 1) * chunk * sc.timestep >= 1.0:
                break
        d.qvel[:] = 0
        self._start_qpos = d.qpos.copy()
        self._start_ctrl = d.ctrl.copy()
        self._start_act = d.act.copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self._start_qpos
        # noise along the pen's own axis (world x) only: the pen stays in its crease
        n = self.cfg.init_noise
        self.data.qpos[self._pen_qadr] += self.np_random.uniform(-n, n)
        self.data.ctrl[:] = self._start_ctrl
        mujoco.mj_forward(self.model, self.data)
        self._paid = np.zeros((1, len(task.PHASES)), dtype=bool)
        self._step = 0
        self.rotation = 0.0
        return self._obs(), self._info(np.zeros((5, 3), bool), 0, {})

    def scale_action(self, action: np.ndarray) -> np.ndarray:
        """[A] in [−1, 1] → ctrl of the driven actuators [A]."""
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        return self._lo + (a + 1.0) * 0.5 * (self._hi - self._lo)

    def step(self, action):
        cfg = self.cfg.task
        q_prev = self.pen_quat()
        ctrl = self._rest.copy()
        ctrl[self._act] = self.scale_action(action)
        self.data.ctrl[:] = ctrl
        mujoco.mj_step(self.model, self.data, nstep=self.cfg.scene.substeps)
        q_cur = self.pen_quat()
        d_theta = task.axis_rotation_step(q_prev[None], q_cur[None])
        self.rotation += float(d_theta[0])
        phase = task.phase_of(np.array([self._step]), cfg.max_episode_steps, cfg.num_phases)
        contacts = self.contact_matrix()
        pen_pos = self.pen_pos_palm()[None]
        terms = task.reward_terms(
            d_theta, self.dt, pen_pos, contacts[None], phase, self._paid,
            np.array([self.rotation]), cfg,
        )  # fmt: skip
        reward = float(task.total_reward(terms, cfg)[0])
        self._step += 1
        drop = bool(task.dropped(pen_pos, cfg)[0])
        success = bool(task.succeeded(np.array([self.rotation]), cfg)[0])
        bad = not np.isfinite(self.data.qpos).all()
        terminated = drop or success or bad
        truncated = self._step >= cfg.max_episode_steps and not terminated
        info = self._info(contacts, int(phase[0]), terms)
        info.update(is_success=success, dropped=drop, reward=reward)
        return self._obs(), reward, terminated, truncated, info

    def _info(self, contacts: np.ndarray, phase: int, terms: dict) -> dict[str, Any]:
        touch = self.touch_values()
        info: dict[str, Any] = {
            "rotation": self.rotation,
            "phase": phase,
            "step": self._step,
            "touch": {n: float(v) for n, v in zip(task.TOUCH_NAMES, touch, strict=True)},
            "contacts": contacts,
        }
        for name in task.REWARD_TERMS:
            v = terms.get(name)
            info[f"reward/{name}"] = float(v[0]) if v is not None else 0.0
        return info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, 480, 640)
        self._renderer.update_scene(self.data, camera="side")
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def config_fields(cfg: Any, prefix: str = "") -> dict[str, Any]:
    """Flat ``{"task.drop_height": value, ...}`` of a (nested) config dataclass."""
    out: dict[str, Any] = {}
    for f in fields(cfg):
        v = getattr(cfg, f.name)
        if hasattr(v, "__dataclass_fields__"):
            out.update(config_fields(v, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = v
    return out


def apply_overrides(cfg: PenSpinEnvConfig, overrides: dict[str, Any]) -> PenSpinEnvConfig:
    """Set dotted fields (``scene.pen_radius``, ``task.weights.rotation``); bad keys refused."""
    valid = config_fields(cfg)
    for key, value in overrides.items():
        parts = key.split(".")
        if parts[:2] == ["task", "weights"] and len(parts) == 3:
            w = dict(cfg.task.weights)
            if parts[2] not in w:
                raise KeyError(f"unknown reward weight '{parts[2]}'; valid: {', '.join(w)}")
            w[parts[2]] = float(value)
            cfg = replace(cfg, task=replace(cfg.task, weights=w))
            continue
        if key not in valid:
            raise KeyError(f"unknown env setting '{key}'; valid: {', '.join(valid)}")
        old = valid[key]
        if isinstance(old, bool):
            value = value if isinstance(value, bool) else str(value).lower() in ("1", "true", "yes")
        elif isinstance(old, tuple):
            value = tuple(value.split(",")) if isinstance(value, str) else tuple(value)
        elif isinstance(old, (int, float)) and not isinstance(old, bool):
            value = type(old)(value)
        if len(parts) == 1:
            cfg = replace(cfg, **{key: value})
        else:
            sub = getattr(cfg, parts[0])
            cfg = replace(cfg, **{parts[0]: replace(sub, **{parts[1]: value})})
    return cfg


def register_pen_spin() -> None:
    """Register ``dexrl/PenSpin-v0`` with Gymnasium (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(
            id=ENV_ID,
            entry_point="dexrl.envs.pen_spin:PenSpinEnv",
            max_episode_steps=None,  # the env truncates itself at 1000 steps (SPEC.md §4)
        )
