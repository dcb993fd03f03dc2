"""Hands, chosen by name: procedural hands built from a DoA table, and Menagerie hands.

A hand is described by a :class:`HandSpec` (fingers, joints, actuators, couplings, fingertip
sites, palm frame, DoA per finger, joint limits) and built into a fresh ``mujoco.MjSpec`` by
:meth:`HandSpec.mjspec`. Hands are registered by name (:func:`register`,
:func:`register_table`) and looked up with :func:`get` and :func:`names`; the presets of
:data:`PRESET_TABLES` are registered here, the Menagerie hands by
:mod:`dexrl.models.menagerie`.

The parts live in their own modules, and every name is also importable from here:

- :mod:`dexrl.models.anatomy`: the finger names, the palm site and Shadow's joint catalogue
  (:data:`FINGERS`, :data:`PALM`, :data:`PALM_SITE`, :data:`JOINTS`, :data:`FINGER_JOINTS`);
- :mod:`dexrl.models.doa`: DoA tables (:class:`DoATable`, :func:`parse_table`,
  :func:`load_table`, :data:`PRESET_TABLES`);
- :mod:`dexrl.models.procedural`: the builder of procedural hands (:func:`build_procedural`).

The palm frame, shared by every hand, is a site named ``palm`` with axes
x = transverse (little → thumb), y = longitudinal (wrist → fingers), z = palm normal (out of
the palm). Scenes place hands by this site.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from dexrl.models import dclaw as _dclaw
from dexrl.models.anatomy import FINGER_JOINTS, FINGERS, JOINTS, PALM, PALM_SITE
from dexrl.models.doa import (
    PRESET_TABLES,
    Actuation,
    DoATable,
    HandTableError,
    load_table,
    parse_table,
)
from dexrl.models.procedural import PALM_EXTENT, build_procedural, palm_frame_bases

__all__ = [
    "FINGERS",
    "FINGER_JOINTS",
    "JOINTS",
    "PALM",
    "PALM_SITE",
    "PRESET_TABLES",
    "Actuation",
    "DoATable",
    "HandSpec",
    "HandTableError",
    "UnknownHandError",
    "build_procedural",
    "get",
    "load_table",
    "names",
    "palm_pose",
    "parse_table",
    "register",
    "register_table",
]

# ---------------------------------------------------------------------------------------------
# HandSpec
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HandSpec:
    """What a learner and a task need to know of a hand; names are those of the built model."""

    name: str
    source: str
    """``procedural`` or ``menagerie``."""
    fingers: tuple[str, ...]
    joints: tuple[str, ...]
    """Every hinge joint of the hand (wrist joints included for Menagerie hands)."""
    finger_joints: dict[str, tuple[str, ...]]
    actuators: tuple[str, ...]
    doa_per_finger: dict[str, int]
    """Actuators counted per finger; a palm DoA (e.g. Shadow's LFJ5) under ``palm``."""
    couplings: tuple[tuple[str, str, float], ...]
    """(follower, driver, coef): the follower joint or tendon member moves with the driver."""
    fingertips: dict[str, str]
    """Finger → site at its tip."""
    joint_limits: dict[str, tuple[float, float]]
    palm_site: str = PALM_SITE
    finger_bases: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    """Finger → base position in the palm frame (m), for the target-position rule."""
    palm_extent: tuple[float, float] = (0.09, 0.09)
    """(width, length) of the palm (m), in the palm frame."""
    builder: Callable[[], mujoco.MjSpec] | None = field(default=None, repr=False, compare=False)

    @property
    def dof(self) -> int:
        return len(self.joints)

    @property
    def doa(self) -> int:
        return len(self.actuators)

    def mjspec(self) -> mujoco.MjSpec:
        """A fresh MjSpec of this hand alone (root body = the hand)."""
        if self.builder is None:
            raise RuntimeError(f"hand '{self.name}' has no builder")
        return self.builder()


def _procedural_spec(table: DoATable) -> HandSpec:
    couplings = tuple(
        (j, a.joints[0], c) for a in table.actuators for j, c in zip(a.joints[1:], a.coefs[1:])
    )
    bases = palm_frame_bases()
    return HandSpec(
        name=table.name,
        source="procedural",
        fingers=tuple(table.fingers),
        joints=table.joints,
        finger_joints=dict(table.fingers),
        actuators=tuple(a.name for a in table.actuators),
        doa_per_finger=table.doa(),
        couplings=couplings,
        fingertips={f: f"{f}_tip" for f in table.fingers},
        joint_limits={j: JOINTS[j].range for j in table.joints},
        finger_bases={f: bases[f] for f in table.fingers},
        palm_extent=PALM_EXTENT,
        builder=lambda: build_procedural(table),
    )


# ---------------------------------------------------------------------------------------------
# Registry
# ---------------------------------------------------------------------------------------------

_REGISTRY: dict[str, Callable[[], HandSpec]] = {}
_CACHE: dict[str, HandSpec] = {}


class UnknownHandError(KeyError):
    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0])


def register(name: str, factory: Callable[[], HandSpec], *, overwrite: bool = False) -> None:
    """Register a hand under ``name``; ``factory`` builds its HandSpec on first use."""
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"hand '{name}' is already registered")
    _REGISTRY[name] = factory
    _CACHE.pop(name, None)


def register_table(table: DoATable | Mapping[str, Any] | str | os.PathLike[str]) -> HandSpec:
    """Register a procedural hand from a DoA table (a DoATable, a mapping or a YAML path)."""
    if isinstance(table, (str, os.PathLike)):
        table = load_table(table)
    elif not isinstance(table, DoATable):
        table = parse_table(table)
    hand = _procedural_spec(table)
    register(table.name, lambda: hand, overwrite=True)
    return hand


def names() -> list[str]:
    """Names of every registered hand."""
    from dexrl.models import menagerie  # noqa: F401  (registers the Menagerie hands)

    return list(_REGISTRY)


def get(name: str) -> HandSpec:
    """The HandSpec of a registered hand, or of a DoA table given as a ``.yaml`` path."""
    if name not in _REGISTRY and str(name).endswith((".yaml", ".yml")):
        return register_table(name)
    valid = names()
    if name not in _REGISTRY:
        raise UnknownHandError(f"unknown hand '{name}'; valid hands: {', '.join(valid)}")
    if name not in _CACHE:
        _CACHE[name] = _REGISTRY[name]()
    return _CACHE[name]


for _name, _table in PRESET_TABLES.items():
    register(_name, (lambda t=_table: _procedural_spec(parse_table(t))))
# the downward-facing D'Claw-like hands of Visual Dexterity (docs/tasks/visual-dexterity.md)
for _n, _dname in ((3, "three-finger"), (4, "four-finger")):
    register(_dname, (lambda n=_n: _dclaw.hand_spec(n)))


def palm_pose(spec: mujoco.MjSpec, site: str = PALM_SITE) -> tuple[np.ndarray, np.ndarray]:
    """World position and rotation matrix of ``site`` in a compiled copy of ``spec`` at q=0."""
    model = spec.copy().compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    if sid < 0:
        raise ValueError(f"hand model has no site '{site}'")
    return data.site_xpos[sid].copy(), data.site_xmat[sid].reshape(3, 3).copy()
