"""``dexrl sysid``: fit a hand's joint dynamics to a recorded trajectory by CMA-ES.

System identification as in *Visual Dexterity* (Chen et al.): the hand's dynamics parameters
are searched so that the simulated joint trajectory under the recorded commands matches the
measured one; the score of a candidate is the mean squared joint error
``mean((q_real - q_sim)²)`` (rad²), minimised by CMA-ES (the ``cma`` library's ask/tell). A
whole CMA-ES generation is one batched rollout: one :func:`dexrl.sim.make` batch holds a world
per candidate (plus one for the distribution mean), each with its own parameters written
through ``sim.model_field``; every world starts at ``q0`` and receives the same commands.

The parts (docs/sysid.md has the method, the file format and the measured recovery):

- :class:`Trajectory`, :func:`save_trajectory`, :func:`load_trajectory`: the npz file format;
- :func:`excitation`, :func:`record`: commands that excite the dynamics and a trajectory
  simulated with given parameters (synthetic "real" data);
- :func:`build_space`: the parameters searched (:data:`PARAMETERS`, grouped per
  :data:`GROUPINGS`), as log factors of the model's nominal values;
- :class:`BatchRollout`: the batched evaluation;
- :func:`fit` → :class:`SysidResult`; :func:`write_params`, :func:`read_params`,
  :func:`apply_params`;
- :func:`main`: the command line.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from dexrl.models import hands
from dexrl.models.scenes import compile_scene

__all__ = [
    "DEFAULT_PARAMS",
    "FACTOR_BOUNDS",
    "GROUPINGS",
    "PARAMETERS",
    "BatchRollout",
    "FitConfig",
    "Group",
    "SearchSpace",
    "SysidError",
    "SysidResult",
    "Trajectory",
    "apply_params",
    "build_space",
    "excitation",
    "export_xml",
    "fit",
    "hand_model",
    "load_trajectory",
    "main",
    "read_params",
    "record",
    "save_trajectory",
    "trajectory_model",
    "write_params",
]

PARAMETERS = ("damping", "kp", "armature", "frictionloss")
"""What can be fitted: ``damping`` (``dof_damping``, N·m·s/rad), ``kp`` (the gain of a position
actuator: ``actuator_gainprm[:, 0]`` and ``actuator_biasprm[:, 1] = -kp``, N·m/rad),
``armature`` (``dof_armature``, kg·m²) and ``frictionloss`` (``dof_frictionloss``, N·m)."""
DEFAULT_PARAMS = ("damping", "kp", "armature")
GROUPINGS = ("shared", "role", "joint")
"""How many factors per parameter: ``shared`` one for the whole hand; ``role`` one per joint
role, the joint's place counted from the fingertip (``J1`` the distal joint of every finger,
``J2`` the next, ... : Shadow's own numbering; a D'Claw-like finger's three joints are three
roles); ``joint`` one per joint (per actuator for ``kp``)."""
FACTOR_BOUNDS = (0.2, 5.0)
"""Default search bounds of every factor (×nominal)."""

_FIELDS = {"damping": "dof_damping", "armature": "dof_armature", "frictionloss": "dof_frictionloss"}
_UNSTABLE_SCORE = 1e3  # rad²: worse than any trajectory that stays inside its joint limits
_KEYS = ("q", "ctrl", "dt", "q0", "hand", "joints")
_OPTIONAL_KEYS = ("qd0", "substeps", "actuators", "truth")


class SysidError(ValueError):
    """Bad input to system identification (the message names the value and what is allowed)."""


# ---------------------------------------------------------------------------------------------
# Trajectory files
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Trajectory:
    """A recorded joint trajectory and the commands that produced it (docs/sysid.md, "File").

    Row ``t`` of ``ctrl`` is the command sent at time ``t·dt`` and held for one control period;
    row ``t`` of ``q`` is the joint position measured at the end of that period, ``(t+1)·dt``.
    ``q0``/``qd0`` are the state at time 0.
    """

    hand: str
    """A registered hand name (``dexrl models list``) or a DoA-table ``.yaml`` path."""
    joints: tuple[str, ...]
    """The measured joints, [J], names of the hand's joints."""
    q: np.ndarray
    """[T, J] measured joint positions (rad)."""
    ctrl: np.ndarray
    """[T, A] commands: the position targets of the hand's actuators, in model order."""
    dt: float
    """Control period (s)."""
    q0: np.ndarray
    """[J] joint positions at time 0 (joints not listed start at the model's ``qpos0``)."""
    qd0: np.ndarray
    """[J] joint velocities at time 0 (zeros when the file has none)."""
    substeps: int | None = None
    """Physics steps per control period; None: ``dt`` / the hand model's timestep."""
    actuators: tuple[str, ...] | None = None
    """Names of the ``ctrl`` columns; checked against the hand's actuators when present."""
    truth: dict[str, float] | None = None
    """The factors a synthetic trajectory was made with (``--make-synthetic``); None for real
    data."""

    @property
    def steps(self) -> int:
        return int(self.q.shape[0])

    def save(self, path: str | Path, **override: Any) -> Path:
        """:func:`save_trajectory` of this trajectory, with fields replaced by ``override``."""
        return save_trajectory(path, **{**{f.name: getattr(self, f.name) for f in fields(self)},
                                        **override})  # fmt: skip


def save_trajectory(
    path: str | Path,
    *,
    hand: str,
    joints: Sequence[str],
    q: np.ndarray,
    ctrl: np.ndarray,
    dt: float,
    q0: np.ndarray,
    qd0: np.ndarray | None = None,
    substeps: int | None = None,
    actuators: Sequence[str] | None = None,
    truth: Mapping[str, float] | None = None,
) -> Path:
    """Write a trajectory as an npz file (no pickles: names are stored as unicode arrays).

    Shapes: ``q`` [T, J], ``ctrl`` [T, A], ``q0``/``qd0`` [J]; see :class:`Trajectory`. The
    values are checked (shapes, finite, ``dt`` > 0) but not against the hand.
    """
    traj = _checked(
        hand=hand,
        joints=tuple(joints),
        q=q,
        ctrl=ctrl,
        dt=dt,
        q0=q0,
        qd0=qd0,
        substeps=substeps,
        actuators=None if actuators is None else tuple(actuators),
        truth=None if truth is None else dict(truth),
        source="save_trajectory",
    )
    arrays: dict[str, Any] = {
        "q": traj.q,
        "ctrl": traj.ctrl,
        "dt": np.float64(traj.dt),
        "q0": traj.q0,
        "qd0": traj.qd0,
        "hand": np.str_(traj.hand),
        "joints": np.array(traj.joints, dtype=np.str_),
    }
    if traj.substeps is not None:
        arrays["substeps"] = np.int64(traj.substeps)
    if traj.actuators is not None:
        arrays["actuators"] = np.array(traj.actuators, dtype=np.str_)
    if traj.truth is not None:
        arrays["truth"] = np.str_(json.dumps(traj.truth))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as fh:  # a file object: np.savez would append .npz to other names
        np.savez(fh, **arrays)
    return path


def load_trajectory(path: str | Path) -> Trajectory:
    """Read and validate a trajectory file: keys, shapes, finite values, and the hand (it is
    registered, has every listed joint, and ``ctrl`` has a column per actuator)."""
    path = Path(path)
    if not path.is_file():
        raise SysidError(f"trajectory file '{path}' does not exist")
    try:
        with np.load(path, allow_pickle=False) as npz:
            raw = {k: npz[k] for k in npz.files}
    except (OSError, ValueError) as e:
        raise SysidError(f"trajectory file '{path}' is not a readable npz file ({e})") from e
    missing = [k for k in _KEYS if k not in raw]
    if missing:
        raise SysidError(
            f"trajectory file '{path}' lacks {', '.join(missing)}; a trajectory holds "
            f"{', '.join(_KEYS)} and optionally {', '.join(_OPTIONAL_KEYS)} (docs/sysid.md)"
        )
    unknown = sorted(set(raw) - set(_KEYS) - set(_OPTIONAL_KEYS))
    if unknown:
        raise SysidError(
            f"trajectory file '{path}' has unknown keys {', '.join(unknown)}; valid keys: "
            f"{', '.join(_KEYS + _OPTIONAL_KEYS)}"
        )
    for k in ("dt", "hand", "substeps", "truth"):
        if k in raw and raw[k].ndim != 0:
            raise SysidError(f"trajectory '{k}' must be a scalar, got shape {raw[k].shape}")
    try:
        truth = json.loads(str(raw["truth"])) if "truth" in raw else None
    except json.JSONDecodeError as e:
        raise SysidError(f"trajectory 'truth' is not JSON ({e})") from e
    traj = _checked(
        hand=str(raw["hand"]),
        joints=tuple(str(j) for j in np.atleast_1d(raw["joints"])),
        q=raw["q"],
        ctrl=raw["ctrl"],
        dt=raw["dt"],
        q0=raw["q0"],
        qd0=raw.get("qd0"),
        substeps=None if "substeps" not in raw else raw["substeps"],
        actuators=None
        if "actuators" not in raw
        else tuple(str(a) for a in np.atleast_1d(raw["actuators"])),
        truth=truth,
        source=f"trajectory file '{path}'",
    )
    trajectory_model(traj)  # the hand-level checks
    return traj


def _checked(
    *, hand, joints, q, ctrl, dt, q0, qd0, substeps, actuators, truth, source
) -> Trajectory:
    def array(name: str, value: Any, ndim: int) -> np.ndarray:
        try:
            a = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise SysidError(f"{source}: '{name}' must be numbers ({e})") from e
        if a.ndim != ndim:
            raise SysidError(f"{source}: '{name}' must have {ndim} dimensions, got {a.shape}")
        if not np.isfinite(a).all():
            raise SysidError(f"{source}: '{name}' has non-finite values (NaN or inf)")
        return np.ascontiguousarray(a)

    if not isinstance(hand, str) or not hand:
        raise SysidError(f"{source}: 'hand' must be a hand name, got {hand!r}")
    if not joints or len(set(joints)) != len(joints):
        raise SysidError(f"{source}: 'joints' must be distinct names, got {list(joints)}")
    q = array("q", q, 2)
    ctrl = array("ctrl", ctrl, 2)
    q0 = array("q0", q0, 1)
    qd0 = np.zeros_like(q0) if qd0 is None else array("qd0", qd0, 1)
    if q.shape[0] < 1 or q.shape[1] != len(joints):
        raise SysidError(f"{source}: 'q' must be [T, {len(joints)}] (T >= 1), got {q.shape}")
    if ctrl.shape[0] != q.shape[0]:
        raise SysidError(
            f"{source}: 'ctrl' must have a row per row of 'q' ({q.shape[0]}), got {ctrl.shape}"
        )
    for name, a in (("q0", q0), ("qd0", qd0)):
        if a.shape != (len(joints),):
            raise SysidError(f"{source}: '{name}' must be [{len(joints)}], got {a.shape}")
    dt = float(np.asarray(dt))
    if not (math.isfinite(dt) and dt > 0):
        raise SysidError(f"{source}: 'dt' must be a positive number of seconds, got {dt}")
    if substeps is not None:
        s = float(np.asarray(substeps))
        if s != int(s) or s < 1:
            raise SysidError(f"{source}: 'substeps' must be an integer >= 1, got {substeps}")
        substeps = int(s)
    if actuators is not None and len(actuators) != ctrl.shape[1]:
        raise SysidError(
            f"{source}: 'actuators' names {len(actuators)} columns, 'ctrl' has {ctrl.shape[1]}"
        )
    return Trajectory(hand, tuple(joints), q, ctrl, dt, q0, qd0, substeps, actuators, truth)


# ---------------------------------------------------------------------------------------------
# The hand model and the parameters searched
# ---------------------------------------------------------------------------------------------


def hand_model(hand_name: str, *, timestep: float | None = None) -> mujoco.MjModel:
    """The hand alone (its root body fixed to the world), compiled; ``timestep`` overrides the
    model's. Unknown hands raise :class:`dexrl.models.hands.UnknownHandError`."""
    spec = hands.get(hand_name).mjspec()
    if timestep is not None:
        spec.option.timestep = float(timestep)
    model = compile_scene(spec)
    if (model.jnt_type == mujoco.mjtJoint.mjJNT_FREE).any():
        raise SysidError(f"hand '{hand_name}' has a free joint; sysid needs a fixed base")
    return model


def trajectory_model(traj: Trajectory) -> tuple[mujoco.MjModel, int]:
    """The hand model a trajectory is simulated with, and the physics steps per command.

    With ``traj.substeps`` the physics timestep is ``dt / substeps``; without, ``dt`` must be
    a whole number of the model's timesteps. Checks the trajectory against the hand.
    """
    hand = hands.get(traj.hand)  # UnknownHandError lists the valid hands
    model = hand_model(traj.hand)
    substeps = traj.substeps
    if substeps is None:
        n = traj.dt / model.opt.timestep
        substeps = round(n)
        if substeps < 1 or abs(n - substeps) > 1e-6 * n:
            raise SysidError(
                f"dt {traj.dt} s is not a whole number of hand '{traj.hand}' timesteps "
                f"({model.opt.timestep} s); store 'substeps' in the trajectory"
            )
    elif abs(traj.dt / substeps - model.opt.timestep) > 1e-12:
        model = hand_model(traj.hand, timestep=traj.dt / substeps)
    missing = [j for j in traj.joints if j not in hand.joints]
    if missing:
        raise SysidError(
            f"hand '{traj.hand}' has no joint {', '.join(missing)}; its joints: "
            f"{', '.join(hand.joints)}"
        )
    if traj.ctrl.shape[1] != model.nu:
        raise SysidError(
            f"'ctrl' has {traj.ctrl.shape[1]} columns, hand '{traj.hand}' has {model.nu} actuators"
        )
    if traj.actuators is not None:
        names = tuple(model.actuator(i).name for i in range(model.nu))
        if traj.actuators != names:
            raise SysidError(
                f"trajectory actuators {list(traj.actuators)} are not hand '{traj.hand}' "
                f"actuators in model order: {list(names)}"
            )
    return model, int(substeps)


@dataclass(frozen=True)
class Group:
    """One searched factor: it scales the nominal value of every element it holds."""

    param: str
    """One of :data:`PARAMETERS`."""
    label: str
    """``damping`` (shared), ``damping[J2]`` (role), ``damping[FFJ2]`` or ``kp[A_FFJ2]``."""
    names: tuple[str, ...]
    """Joint names (``kp``: actuator names) of the elements."""
    index: np.ndarray
    """Dof addresses (``kp``: actuator ids) of the elements, [E]."""
    nominal: np.ndarray
    """The elements' nominal values, [E]."""


@dataclass(frozen=True)
class SearchSpace:
    """The factors searched: ``x`` [G] = log(factor) of each group, within log ``bounds``."""

    hand: str
    groups: tuple[Group, ...]
    bounds: tuple[float, float]

    @property
    def dim(self) -> int:
        return len(self.groups)

    @property
    def labels(self) -> tuple[str, ...]:
        return tuple(g.label for g in self.groups)

    @property
    def params(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(g.param for g in self.groups))

    def values(self, factors: np.ndarray) -> dict[str, dict[str, float]]:
        """factors [G] → absolute values ``{param: {joint or actuator: value}}``."""
        out: dict[str, dict[str, float]] = {}
        for g, f in zip(self.groups, np.asarray(factors, dtype=np.float64), strict=True):
            out.setdefault(g.param, {}).update(
                {n: float(v) for n, v in zip(g.names, g.nominal * f, strict=True)}
            )
        return out


def _is_position_actuator(model: mujoco.MjModel, i: int) -> bool:
    gain, bias = model.actuator_gainprm[i], model.actuator_biasprm[i]
    return (
        model.actuator_gaintype[i] == mujoco.mjtGain.mjGAIN_FIXED
        and model.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_AFFINE
        and gain[0] > 0
        and bias[0] == 0
        and bias[1] == -gain[0]
    )


def _actuator_joint(model: mujoco.MjModel, i: int) -> str | None:
    """The joint an actuator drives (a tendon actuator: the tendon's first joint)."""
    trn = model.actuator_trntype[i]
    if trn == mujoco.mjtTrn.mjTRN_JOINT:
        return model.joint(int(model.actuator_trnid[i, 0])).name
    if trn == mujoco.mjtTrn.mjTRN_TENDON:
        t = int(model.actuator_trnid[i, 0])
        for w in range(model.tendon_adr[t], model.tendon_adr[t] + model.tendon_num[t]):
            if model.wrap_type[w] == mujoco.mjtWrap.mjWRAP_JOINT:
                return model.joint(int(model.wrap_objid[w])).name
    return None


def _roles(hand: hands.HandSpec) -> dict[str, str]:
    """Joint → role: its place from the fingertip (``J1`` distal), per finger; joints in a
    non-finger group (a Menagerie wrist) get the group's name (``wrist1``, ...)."""
    roles: dict[str, str] = {}
    for finger, joints in hand.finger_joints.items():
        for k, j in enumerate(reversed(joints), start=1):
            roles[j] = f"J{k}" if finger in hand.fingers else f"{finger}{k}"
    return roles


def build_space(
    model: mujoco.MjModel,
    hand_name: str,
    params: Sequence[str] = DEFAULT_PARAMS,
    grouping: str = "shared",
    bounds: tuple[float, float] = FACTOR_BOUNDS,
) -> SearchSpace:
    """The groups of :data:`PARAMETERS` ``params`` by ``grouping`` (:data:`GROUPINGS`).

    Elements whose nominal value is 0 are left out (a factor cannot move them); a parameter
    with no element left is refused.
    """
    bad = [p for p in params if p not in PARAMETERS]
    if bad or not params or len(set(params)) != len(params):
        raise SysidError(
            f"unknown or repeated parameter(s) {', '.join(bad) or list(params)}; valid "
            f"parameters: {', '.join(PARAMETERS)}"
        )
    if grouping not in GROUPINGS:
        raise SysidError(f"unknown grouping '{grouping}'; valid groupings: {', '.join(GROUPINGS)}")
    lo, hi = (float(b) for b in bounds)
    if not (0 < lo < 1 < hi and math.isfinite(hi)):
        raise SysidError(f"factor bounds must satisfy 0 < low < 1 < high, got {bounds}")
    hand = hands.get(hand_name)
    roles = _roles(hand)
    joints = [j for j in hand.joints if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j) >= 0]
    groups: list[Group] = []
    for p in params:
        # elements: (joint or actuator name, dof address or actuator id, nominal value)
        if p == "kp":
            elements = [
                (model.actuator(i).name, i, float(model.actuator_gainprm[i, 0]))
                for i in range(model.nu)
                if _is_position_actuator(model, i)
            ]
            role_of = {
                model.actuator(i).name: roles.get(_actuator_joint(model, i) or "", "other")
                for i in range(model.nu)
            }
            what = "position actuator"
        else:
            values = getattr(model, _FIELDS[p])
            dofs = [int(model.joint(j).dofadr[0]) for j in joints]
            elements = [(j, d, float(values[d])) for j, d in zip(joints, dofs, strict=True)]
            role_of = {j: roles.get(j, "other") for j in joints}
            what = "joint"
        elements = [e for e in elements if e[2] > 0]
        if not elements:
            raise SysidError(
                f"parameter '{p}' is 0 on every {what} of hand '{hand_name}' (or it has no "
                f"{what}s): a factor cannot move it; leave it out of --params"
            )
        if grouping == "shared":
            buckets = {p: elements}
        elif grouping == "role":
            buckets = {}
            for e in elements:
                buckets.setdefault(f"{p}[{role_of[e[0]]}]", []).append(e)
            buckets = dict(sorted(buckets.items()))
        else:
            buckets = {f"{p}[{e[0]}]": [e] for e in elements}
        for label, es in buckets.items():
            groups.append(
                Group(
                    param=p,
                    label=label,
                    names=tuple(e[0] for e in es),
                    index=np.array([e[1] for e in es], dtype=np.int64),
                    nominal=np.array([e[2] for e in es], dtype=np.float64),
                )
            )
    return SearchSpace(hand_name, tuple(groups), (lo, hi))


# ---------------------------------------------------------------------------------------------
# Applying parameters to a model or a spec
# ---------------------------------------------------------------------------------------------


def _values_of(params: Any) -> Mapping[str, Mapping[str, float]]:
    if isinstance(params, SysidResult):
        return params.values
    if isinstance(params, Mapping) and "values" in params:
        params = params["values"]
    if not isinstance(params, Mapping):
        raise SysidError(
            f"params must be a SysidResult or {{param: {{name: value}}}}, got {params!r}"
        )
    bad = [p for p in params if p not in PARAMETERS]
    if bad:
        raise SysidError(f"unknown parameter(s) {', '.join(bad)}; valid: {', '.join(PARAMETERS)}")
    return params


def apply_params(target: mujoco.MjSpec | mujoco.MjModel, params: Any):
    """Write absolute parameter values into a hand's MjSpec or compiled MjModel; returns it.

    ``params``: a :class:`SysidResult`, the dict :func:`read_params` returns, or
    ``{param: {joint (kp: actuator) name: value}}``. An MjModel's derived constants are
    recomputed (``mj_setConst``: armature changes the inertia constraints are scaled by).
    """
    values = _values_of(params)
    is_spec = isinstance(target, mujoco.MjSpec)
    for p, per_name in values.items():
        for name, v in per_name.items():
            v = float(v)
            if not (math.isfinite(v) and v >= 0):
                raise SysidError(f"{p} of '{name}' must be a finite number >= 0, got {v}")
            if p == "kp":
                if is_spec:
                    act = target.actuator(name)
                    if act is None:
                        raise SysidError(f"the hand has no actuator '{name}'")
                    gain, bias = list(act.gainprm), list(act.biasprm)
                    gain[0], bias[1] = v, -v
                    act.gainprm, act.biasprm = gain, bias
                else:
                    i = _id(target, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
                    target.actuator_gainprm[i, 0] = v
                    target.actuator_biasprm[i, 1] = -v
                continue
            if is_spec:
                joint = target.joint(name)
                if joint is None:
                    raise SysidError(f"the hand has no joint '{name}'")
                if p == "damping":
                    d = list(joint.damping)  # [linear, polynomial terms]
                    d[0] = v
                    joint.damping = d
                else:
                    setattr(joint, p, v)
            else:
                j = _id(target, mujoco.mjtObj.mjOBJ_JOINT, name)
                getattr(target, _FIELDS[p])[target.jnt_dofadr[j]] = v
    if not is_spec:
        mujoco.mj_setConst(target, mujoco.MjData(target))
    return target


def _id(model: mujoco.MjModel, objtype: mujoco.mjtObj, name: str) -> int:
    i = mujoco.mj_name2id(model, objtype, name)
    if i < 0:
        raise SysidError(f"the hand has no {objtype.name[6:].lower()} '{name}'")
    return i


def _resolve(model: mujoco.MjModel, hand_name: str, params: Mapping[str, Any] | None):
    """``{param: factor}`` (every element scaled) or ``{param: {name: value}}`` → values."""
    out: dict[str, dict[str, float]] = {}
    for p, v in (params or {}).items():
        if isinstance(v, Mapping):
            out[p] = {n: float(x) for n, x in v.items()}
            continue
        factor = float(v)
        if not (math.isfinite(factor) and factor > 0):
            raise SysidError(f"factor of '{p}' must be a positive number, got {v!r}")
        space = build_space(model, hand_name, [p], "shared", (0.5, 2.0))
        out.update(space.values(np.array([factor])))
    _values_of(out)  # names the parameters checked
    return out


# ---------------------------------------------------------------------------------------------
# Rollouts
# ---------------------------------------------------------------------------------------------


def _addresses(model: mujoco.MjModel, joints: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    ids = [_id(model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in joints]
    return model.jnt_qposadr[ids].astype(np.int64), model.jnt_dofadr[ids].astype(np.int64)


def _rollout_single(model: mujoco.MjModel, traj: Trajectory, substeps: int) -> np.ndarray:
    """One MjData, ``mj_step`` in a loop: the reference the batched rollout must match."""
    qadr, dadr = _addresses(model, traj.joints)
    data = mujoco.MjData(model)
    data.qpos[qadr] = traj.q0
    data.qvel[dadr] = traj.qd0
    mujoco.mj_forward(model, data)
    q = np.empty((traj.steps, len(traj.joints)))
    for t in range(traj.steps):
        data.ctrl[:] = traj.ctrl[t]
        mujoco.mj_step(model, data, nstep=substeps)
        q[t] = data.qpos[qadr]
    return q


class BatchRollout:
    """``num_worlds`` worlds of a trajectory's hand, one set of factors each.

    ``rollout(factors [n, G])`` (n ≤ num_worlds) → q [n, T, J], unstable [n]; ``scores`` → the
    mean squared error (rad²) per row against ``traj.q``. One :func:`dexrl.sim.make` batch;
    per-world parameters go through ``sim.model_field``.
    """

    def __init__(
        self, traj: Trajectory, space: SearchSpace, num_worlds: int, *, nthread: int = 1
    ) -> None:
        from dexrl import sim as sim_mod

        self.traj = traj
        self.space = space
        self.model, self.substeps = trajectory_model(traj)
        self.sim = sim_mod.make(self.model, num_worlds, backend="cpu", nthread=nthread)
        self.num_worlds = int(num_worlds)
        self._qadr, self._dadr = _addresses(self.model, traj.joints)
        self._fields: dict[str, np.ndarray] = {}
        for p in space.params:
            if p == "kp":
                self._fields["gain"] = self.sim.model_field("actuator_gainprm").numpy()
                self._fields["bias"] = self.sim.model_field("actuator_biasprm").numpy()
            else:
                self._fields[p] = self.sim.model_field(_FIELDS[p]).numpy()
        self.evaluations = 0

    def _write(self, factors: np.ndarray) -> None:
        for k, g in enumerate(self.space.groups):
            v = factors[:, k, None] * g.nominal  # [N, E]
            if g.param == "kp":
                self._fields["gain"][:, g.index, 0] = v
                self._fields["bias"][:, g.index, 1] = -v
            else:
                self._fields[g.param][:, g.index] = v
        if "armature" in self.space.params:
            self.sim.set_const()

    def rollout(self, factors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """factors [n, G] (×nominal) → q [n, T, J] (rad), unstable [n] (bool)."""
        factors = np.atleast_2d(np.asarray(factors, dtype=np.float64))
        n = factors.shape[0]
        if not 1 <= n <= self.num_worlds or factors.shape[1] != self.space.dim:
            raise SysidError(
                f"factors must be [n <= {self.num_worlds}, {self.space.dim}], got {factors.shape}"
            )
        # spare worlds repeat the last row (their results are dropped)
        padded = np.concatenate([factors, np.repeat(factors[-1:], self.num_worlds - n, 0)])
        self._write(padded)
        sim, traj = self.sim, self.traj
        sim.reset(np.arange(self.num_worlds))
        qpos, qvel, ctrl = sim.qpos.numpy(), sim.qvel.numpy(), sim.ctrl.numpy()
        qpos[:, self._qadr] = traj.q0
        qvel[:, self._dadr] = traj.qd0
        sim.forward()
        q = np.empty((self.num_worlds, traj.steps, len(traj.joints)))
        unstable = np.zeros(self.num_worlds, dtype=bool)
        for t in range(traj.steps):
            ctrl[:] = traj.ctrl[t]
            unstable |= sim.step(self.substeps).numpy()
            q[:, t] = qpos[:, self._qadr]
        self.evaluations += n
        return q[:n], unstable[:n]

    def scores(self, factors: np.ndarray) -> np.ndarray:
        """factors [n, G] → mean squared joint error (rad²) [n]; unstable worlds score 1e3."""
        q, unstable = self.rollout(factors)
        with np.errstate(invalid="ignore", over="ignore"):
            mse = ((q - self.traj.q) ** 2).mean(axis=(1, 2))
        return np.where(unstable | ~np.isfinite(mse), _UNSTABLE_SCORE, mse)


def excitation(
    hand_name: str,
    steps: int,
    dt: float,
    seed: int = 0,
    *,
    amplitude: float = 0.7,
    contact_free: bool = True,
) -> np.ndarray:
    """Commands [steps, A] that excite the hand's dynamics.

    Per actuator: half random steps (held 0.1–0.4 s, the step responses that show damping
    and inertia) and half a sum of three sines (0.2–2 Hz), about a centre ``c`` = the driven
    joint's rest position kept a quarter of the ``ctrlrange`` away from its ends, reaching
    ``amplitude`` × min(c - low, high - c). With ``contact_free``, the amplitudes of the
    actuators that move the bodies of the first self-contact of the nominal model are shrunk
    (×0.8 at a time) until it has none: a finger that hits another makes the score a
    discontinuous function of the parameters (docs/sysid.md).
    """
    if int(steps) < 1 or not dt > 0:
        raise SysidError(f"steps must be >= 1 and dt > 0, got steps={steps}, dt={dt}")
    if not 0 < amplitude <= 1:
        raise SysidError(f"amplitude must be in (0, 1], got {amplitude}")
    model = hand_model(hand_name)
    rng = np.random.default_rng(seed)
    t = np.arange(int(steps)) * dt
    signal = np.empty((int(steps), model.nu))  # in [-1, 1]
    centre, half = np.empty(model.nu), np.empty(model.nu)
    for i in range(model.nu):
        lo, hi = model.actuator_ctrlrange[i]
        if not model.actuator_ctrllimited[i] or not lo < hi:
            raise SysidError(f"actuator '{model.actuator(i).name}' has no ctrlrange to excite")
        joint = _actuator_joint(model, i)
        rest = model.qpos0[model.joint(joint).qposadr[0]] if joint else 0.5 * (lo + hi)
        centre[i] = np.clip(rest, lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo))
        half[i] = min(centre[i] - lo, hi - centre[i])
        holds = rng.uniform(0.1, 0.4, size=int(t[-1] / 0.1) + 2).cumsum()
        levels = rng.uniform(-1, 1, size=holds.size + 1)
        square = levels[np.searchsorted(holds, t, side="right")]
        freq = np.exp(rng.uniform(np.log(0.2), np.log(2.0), size=3))
        weight = rng.dirichlet(np.ones(3))
        phase = rng.uniform(0, 2 * np.pi, size=3)
        sines = (weight * np.sin(2 * np.pi * freq * t[:, None] + phase)).sum(axis=1)
        signal[:, i] = 0.5 * square + 0.5 * sines
    substeps = max(1, round(dt / model.opt.timestep))
    driven = np.array([_actuator_joint(model, i) or "" for i in range(model.nu)])
    scale = np.full(model.nu, float(amplitude))
    for _ in range(40):
        ctrl = centre + scale * half * signal
        touching = _touching_joints(model, ctrl, substeps) if contact_free else set()
        if not touching:
            return ctrl
        shrink = np.isin(driven, sorted(touching))
        if not shrink.any():  # the contact involves no driven joint: nothing to shrink
            break
        scale[shrink] *= 0.8
    raise SysidError(
        f"no excitation of hand '{hand_name}' keeps it free of self-contact; pass "
        "contact_free=False"
    )


def _touching_joints(model: mujoco.MjModel, ctrl: np.ndarray, substeps: int) -> set[str]:
    """The joints that move the two bodies of the first contact the nominal model meets,
    from rest, under commands ``ctrl``; empty when there is none."""
    data = mujoco.MjData(model)
    for u in ctrl:
        data.ctrl[:] = u
        for _ in range(substeps):
            mujoco.mj_step(model, data)
            if data.ncon:
                c = data.contact[0]
                joints: set[str] = set()
                for geom in (c.geom1, c.geom2):
                    body = int(model.geom_bodyid[geom])
                    while body > 0:
                        adr, num = model.body_jntadr[body], model.body_jntnum[body]
                        joints.update(model.joint(j).name for j in range(adr, adr + num))
                        body = int(model.body_parentid[body])
                return joints
    return set()


def record(
    hand_name: str,
    ctrl: np.ndarray,
    dt: float,
    *,
    params: Mapping[str, Any] | None = None,
    substeps: int | None = None,
    joints: Sequence[str] | None = None,
    q0: np.ndarray | None = None,
    qd0: np.ndarray | None = None,
    noise: float = 0.0,
    seed: int = 0,
) -> Trajectory:
    """The trajectory of ``hand_name`` under commands ``ctrl`` [T, A], simulated with ``params``.

    ``params``: ``{param: factor}`` (every joint's / actuator's nominal value times the
    factor, e.g. ``{"damping": 2.0, "kp": 0.6}``) or ``{param: {name: value}}`` (absolute);
    None: the nominal model. ``joints`` (default: every joint of the hand) are recorded from
    ``q0`` (default: the model's ``qpos0``) and ``qd0`` (default 0); ``noise`` (rad) adds
    Gaussian observation noise (seeded by ``seed``). A single MjData is stepped.
    """
    hand = hands.get(hand_name)
    joints = tuple(hand.joints if joints is None else joints)
    model = hand_model(hand_name)
    qadr, _ = _addresses(model, joints)
    q0 = model.qpos0[qadr].copy() if q0 is None else np.asarray(q0, dtype=np.float64)
    draft = _checked(
        hand=hand_name,
        joints=joints,
        q=np.zeros((len(np.atleast_2d(ctrl)), len(joints))),
        ctrl=ctrl,
        dt=dt,
        q0=q0,
        qd0=qd0,
        substeps=substeps,
        actuators=tuple(model.actuator(i).name for i in range(model.nu)),
        truth=None,
        source="record",
    )
    model, steps_per = trajectory_model(draft)
    truth = None
    if params:
        if all(not isinstance(v, Mapping) for v in params.values()):
            truth = {p: float(v) for p, v in params.items()}
        apply_params(model, _resolve(model, hand_name, params))
    q = _rollout_single(model, draft, steps_per)
    if noise < 0:
        raise SysidError(f"noise must be >= 0 rad, got {noise}")
    if noise:
        q = q + np.random.default_rng(seed).normal(0.0, noise, size=q.shape)
    return Trajectory(
        draft.hand,
        draft.joints,
        q,
        draft.ctrl,
        draft.dt,
        draft.q0,
        draft.qd0,
        substeps,
        draft.actuators,
        truth,
    )


# ---------------------------------------------------------------------------------------------
# The fit
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FitConfig:
    """How :func:`fit` searches."""

    params: tuple[str, ...] = DEFAULT_PARAMS
    """Parameters fitted, of :data:`PARAMETERS`."""
    grouping: str = "shared"
    """Factors per parameter, one of :data:`GROUPINGS`."""
    popsize: int = 32
    """CMA-ES candidates per generation (the batch holds one more world, for the mean)."""
    generations: int = 60
    """At most this many generations."""
    seed: int = 0
    """Seeds CMA-ES's samples (the global numpy state is left alone)."""
    nthread: int = 1
    """Simulation threads (0: every core)."""
    sigma0: float = 0.5
    """Initial CMA-ES step in log-factor units (0.5: about ×1.65)."""
    bounds: tuple[float, float] = FACTOR_BOUNDS
    """Bounds of every factor (×nominal)."""
    patience: int = 10
    """Stop when the best score of the last ``patience`` generations is not ``rtol``
    (relative) below that of the ``patience`` before, and the CMA-ES step is below
    ``sigma0``."""
    rtol: float = 1e-3
    xtol: float = 1e-4
    """Stop when CMA-ES's steps are below this (log-factor units: 0.01 %)."""


@dataclass
class SysidResult:
    """What :func:`fit` found. ``factors`` [G] are per group; ``values`` and ``nominal`` are
    ``{param: {joint (kp: actuator): value}}``."""

    hand: str
    params: tuple[str, ...]
    grouping: str
    labels: tuple[str, ...]
    members: dict[str, list[str]]
    """Group label → the joints (kp: actuators) its factor scales."""
    factors: np.ndarray
    values: dict[str, dict[str, float]]
    nominal: dict[str, dict[str, float]]
    score_before: float
    """Mean squared joint error (rad²) of the nominal model."""
    score_after: float
    """Mean squared joint error (rad²) of the fitted model."""
    evaluations: int
    """Rollouts simulated (candidates and distribution means)."""
    generations: int
    wall_time_s: float
    stop: str
    """Why the search stopped."""
    timestep: float
    substeps: int
    history: list[dict[str, float]] = field(default_factory=list)
    """Per generation: ``best`` (so far), ``generation`` (this generation's best) and ``mean``
    (the score of the distribution mean)."""
    truth: dict[str, float] | None = None
    """The factors a synthetic trajectory was made with, when it says."""

    def to_dict(self) -> dict[str, Any]:
        return {
            "hand": self.hand,
            "params": list(self.params),
            "grouping": self.grouping,
            "factors": {k: float(f) for k, f in zip(self.labels, self.factors, strict=True)},
            "members": self.members,
            "values": self.values,
            "nominal": self.nominal,
            "score_before": self.score_before,
            "score_after": self.score_after,
            "evaluations": self.evaluations,
            "generations": self.generations,
            "wall_time_s": self.wall_time_s,
            "stop": self.stop,
            "timestep": self.timestep,
            "substeps": self.substeps,
            "truth": self.truth,
            "history": self.history,
        }

    def table(self) -> str:
        """parameter, nominal, fitted, factor (and the true factor of synthetic data)."""
        head = ["parameter", "nominal", "fitted", "factor"] + (["true"] if self.truth else [])
        rows = [head]
        for label, f in zip(self.labels, self.factors, strict=True):
            p = label.split("[")[0]
            names = self.members[label]
            nom = [self.nominal[p][n] for n in names]
            fit_ = [self.values[p][n] for n in names]
            row = [label, _span(nom), _span(fit_), f"{f:.4f}"]
            if self.truth:
                row.append(f"{self.truth[p]:.4f}" if p in self.truth else "1.0000")
            rows.append(row)
        widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
        lines = [
            "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows
        ]
        lines.insert(1, "  ".join("-" * w for w in widths))
        return "\n".join(lines)


def _span(values: Sequence[float]) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.4g}" if math.isclose(lo, hi, rel_tol=1e-9) else f"{lo:.4g}..{hi:.4g}"


def fit(
    traj: Trajectory,
    cfg: FitConfig = FitConfig(),
    *,
    log: Callable[[str], None] | None = print,
) -> SysidResult:
    """CMA-ES over log factors: each generation is one :class:`BatchRollout` of ``popsize``
    candidates plus the distribution mean (generation 0's mean is the nominal model, whose
    score is ``score_before``). Returns the best candidate seen."""
    import cma

    if cfg.popsize < 2 or cfg.generations < 1:
        raise SysidError(
            f"popsize must be >= 2 and generations >= 1, got {cfg.popsize}, {cfg.generations}"
        )
    t0 = time.perf_counter()
    model, substeps = trajectory_model(traj)
    space = build_space(model, traj.hand, cfg.params, cfg.grouping, cfg.bounds)
    batch = BatchRollout(traj, space, cfg.popsize + 1, nthread=cfg.nthread)
    rng = np.random.default_rng(cfg.seed)
    lo, hi = (math.log(b) for b in space.bounds)
    es = cma.CMAEvolutionStrategy(
        np.zeros(space.dim),
        cfg.sigma0,
        {
            "popsize": cfg.popsize,
            "bounds": [lo, hi],
            "seed": np.nan,  # leave numpy's global state alone; samples come from rng
            "randn": lambda lam, n: rng.standard_normal((lam, n)),
            "maxiter": cfg.generations,
            "tolx": cfg.xtol,
            "tolfun": 0.0,
            "tolflatfitness": 10**9,  # flat scores are handled by `patience`
            "verbose": -9,
        },
    )
    best_x, best, score_before = np.zeros(space.dim), math.inf, math.nan
    history: list[dict[str, float]] = []
    stop = f"{cfg.generations} generations"
    for gen in range(1, cfg.generations + 1):
        xs = np.array(es.ask())
        mean = np.clip(es.mean, lo, hi)  # the mean may leave the bounds; its pheno is clipped
        candidates = np.concatenate([xs, mean[None]])
        scores = batch.scores(np.exp(candidates))
        es.tell(list(xs), scores[:-1].tolist())
        if gen == 1:
            score_before = float(scores[-1])
        i = int(np.argmin(scores))
        if scores[i] < best:
            best, best_x = float(scores[i]), candidates[i].copy()
        history.append({"best": best, "generation": float(scores[i]), "mean": float(scores[-1])})
        if log:
            shown = "  ".join(
                f"{lab}={math.exp(x):.3f}" for lab, x in zip(space.labels[:6], best_x, strict=False)
            )
            more = " ..." if space.dim > 6 else ""
            log(
                f"gen {gen:3d}  evals {batch.evaluations:5d}  best {best:.3e}  "
                f"mean {scores[-1]:.3e}  sigma {es.sigma:.3g}  "
                f"{time.perf_counter() - t0:6.1f}s  {shown}{more}"
            )
        if _stalled(history, cfg) and es.sigma < cfg.sigma0:
            stop = f"stalled: no gain of {cfg.rtol:g} in {cfg.patience} generations"
            break
        if best == 0.0:
            stop = "exact fit"
            break
        reasons = es.stop()
        if reasons and "maxiter" not in reasons:
            stop = ", ".join(f"{k}={v}" for k, v in reasons.items())
            break
    factors = np.exp(best_x)
    zeros = np.ones(space.dim)
    return SysidResult(
        hand=traj.hand,
        params=space.params,
        grouping=cfg.grouping,
        labels=space.labels,
        members={g.label: list(g.names) for g in space.groups},
        factors=factors,
        values=space.values(factors),
        nominal=space.values(zeros),
        score_before=score_before,
        score_after=best,
        evaluations=batch.evaluations,
        generations=len(history),
        wall_time_s=time.perf_counter() - t0,
        stop=stop,
        timestep=float(model.opt.timestep),
        substeps=substeps,
        history=history,
        truth=traj.truth,
    )


def _stalled(history: list[dict[str, float]], cfg: FitConfig) -> bool:
    """The best score of the last ``patience`` generations is not ``rtol`` below that of the
    ``patience`` before. Generation bests, not the best so far: a lucky early sample must not
    hide a population that still improves. :func:`fit` also waits for the CMA-ES step to be
    below ``sigma0``: a search still widening its step (along a ridge) is exploring."""
    p = cfg.patience
    if len(history) < 2 * p:
        return False
    recent = min(h["generation"] for h in history[-p:])
    before = min(h["generation"] for h in history[-2 * p : -p])
    return recent > (1 - cfg.rtol) * before


def write_params(path: str | Path, result: SysidResult) -> Path:
    """Write a fit as JSON (:meth:`SysidResult.to_dict`); :func:`read_params` reads it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    return path


def read_params(path: str | Path) -> dict[str, Any]:
    """A fit written by :func:`write_params`, as a dict :func:`apply_params` accepts."""
    path = Path(path)
    if not path.is_file():
        raise SysidError(f"parameter file '{path}' does not exist")
    data = json.loads(path.read_text())
    if not isinstance(data, dict) or "values" not in data:
        raise SysidError(f"'{path}' is not a sysid parameter file (no 'values')")
    _values_of(data)
    return data


def export_xml(path: str | Path, result: SysidResult | Mapping[str, Any]) -> Path:
    """The hand's MJCF with the fitted values (and the timestep they were fitted at)."""
    data = result.to_dict() if isinstance(result, SysidResult) else dict(result)
    spec = hands.get(data["hand"]).mjspec()
    apply_params(spec, data)
    spec.option.timestep = float(data["timestep"])
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(spec.to_xml())
    mujoco.MjModel.from_xml_path(str(path))  # what we promise: it loads
    return path


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def _parse_list(text: str) -> tuple[str, ...]:
    return tuple(s.strip() for s in text.split(",") if s.strip())


def _parse_perturb(text: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in _parse_list(text):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in PARAMETERS:
            raise SysidError(
                f"--perturb item '{item}' must be PARAM=FACTOR with PARAM one of "
                f"{', '.join(PARAMETERS)}"
            )
        try:
            out[name] = float(value)
        except ValueError as e:
            raise SysidError(f"--perturb {name}: '{value}' is not a number") from e
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dexrl sysid",
        description="Fit a hand's joint damping, kp, armature and friction to a recorded "
        "trajectory by CMA-ES over parallel worlds (docs/sysid.md).",
    )
    p.add_argument("trajectory", nargs="?", help="trajectory .npz (docs/sysid.md, 'File')")
    p.add_argument(
        "--params",
        default=",".join(DEFAULT_PARAMS),
        help=f"comma-separated, of {','.join(PARAMETERS)} (default %(default)s)",
    )
    p.add_argument(
        "--groups",
        default="shared",
        choices=GROUPINGS,
        help="one factor per parameter (shared), per joint role from the tip (role), or per "
        "joint (joint)",
    )
    p.add_argument("--per-joint", action="store_true", help="the same as --groups joint")
    p.add_argument("--popsize", type=int, default=32)
    p.add_argument("--generations", type=int, default=60)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="simulation threads (0: all cores)")
    p.add_argument("--sigma", type=float, default=0.5, help="initial step, log-factor units")
    p.add_argument(
        "--bounds", default=f"{FACTOR_BOUNDS[0]},{FACTOR_BOUNDS[1]}", help="factor bounds LOW,HIGH"
    )
    p.add_argument("--out", default="fitted.json", help="fitted parameters (JSON)")
    p.add_argument("--export-xml", metavar="PATH", help="also write the hand's MJCF, fitted")
    g = p.add_argument_group("synthetic data")
    g.add_argument("--make-synthetic", metavar="OUT.npz", help="write a synthetic trajectory")
    g.add_argument("--hand", help="the hand of --make-synthetic")
    g.add_argument(
        "--perturb", default="", help="true factors, e.g. damping=2.0,kp=0.7 (default: nominal)"
    )
    g.add_argument("--steps", type=int, default=200, help="commands (default %(default)s)")
    g.add_argument("--dt", type=float, default=0.01, help="control period, s (default %(default)s)")
    g.add_argument("--substeps", type=int, help="physics steps per command (default: dt/timestep)")
    g.add_argument("--noise", type=float, default=0.0, help="observation noise std, rad")
    return p


def _make_synthetic(ns: argparse.Namespace) -> int:
    if not ns.hand:
        raise SysidError("--make-synthetic needs --hand")
    if ns.steps < 1:
        raise SysidError(f"--steps must be >= 1, got {ns.steps}")
    perturb = _parse_perturb(ns.perturb)
    hands.get(ns.hand)  # unknown hands refused before any work
    ctrl = excitation(ns.hand, ns.steps, ns.dt, ns.seed)
    traj = record(
        ns.hand,
        ctrl,
        ns.dt,
        params=perturb,
        substeps=ns.substeps,
        noise=ns.noise,
        seed=ns.seed,
    )
    truth = {p: perturb.get(p, 1.0) for p in PARAMETERS}
    path = traj.save(ns.make_synthetic, truth=truth)
    print(
        f"wrote {path}: hand {traj.hand}, {traj.steps} commands x {traj.dt} s, "
        f"{len(traj.joints)} joints, true factors "
        + ", ".join(f"{k}={v:g}" for k, v in truth.items())
        + (f", noise {ns.noise} rad" if ns.noise else "")
    )
    return 0


def _fit(ns: argparse.Namespace) -> int:
    try:
        lo, hi = (float(b) for b in ns.bounds.split(","))
    except ValueError as e:
        raise SysidError(f"--bounds must be LOW,HIGH, got '{ns.bounds}'") from e
    cfg = FitConfig(
        params=_parse_list(ns.params),
        grouping="joint" if ns.per_joint else ns.groups,
        popsize=ns.popsize,
        generations=ns.generations,
        seed=ns.seed,
        nthread=ns.threads,
        sigma0=ns.sigma,
        bounds=(lo, hi),
    )
    if ns.threads < 0:
        raise SysidError(f"--threads must be >= 0 (0: all cores), got {ns.threads}")
    traj = load_trajectory(ns.trajectory)
    model, _ = trajectory_model(traj)
    space = build_space(model, traj.hand, cfg.params, cfg.grouping, cfg.bounds)  # checks first
    print(
        f"sysid {traj.hand}: {traj.steps} commands x {traj.dt} s, {len(traj.joints)} joints; "
        f"{space.dim} factors ({cfg.grouping}: {', '.join(space.params)}), popsize "
        f"{cfg.popsize}, <= {cfg.generations} generations"
    )
    result = fit(traj, cfg)
    print(result.table())
    ratio = result.score_before / result.score_after if result.score_after > 0 else math.inf
    print(
        f"score (mean squared joint error) {result.score_before:.4e} -> {result.score_after:.4e} "
        f"rad² ({ratio:.3g}x lower); {result.evaluations} rollouts, {result.generations} "
        f"generations, {result.wall_time_s:.1f} s; stop: {result.stop}"
    )
    print(f"wrote {write_params(ns.out, result)}")
    if ns.export_xml:
        print(f"wrote {export_xml(ns.export_xml, result)}")
    return 0


def main(argv: list[str]) -> int:
    """``dexrl sysid TRAJECTORY ...`` or ``dexrl sysid --make-synthetic OUT.npz --hand H``.
    Bad input: a message on stderr and exit status 2, before any simulation."""
    ns = _parser().parse_args(argv)
    try:
        if (ns.trajectory is None) == (ns.make_synthetic is None):
            raise SysidError("give a TRAJECTORY to fit or --make-synthetic OUT.npz, not both")
        return _make_synthetic(ns) if ns.make_synthetic else _fit(ns)
    except (SysidError, hands.UnknownHandError, FileNotFoundError) as e:
        print(f"dexrl sysid: {e}", file=sys.stderr)
        return 2
