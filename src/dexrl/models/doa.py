"""DoA tables: which of Shadow's joints a procedural hand has, and how its actuators drive them.

A DoA table (:class:`DoATable`, read from a mapping or YAML file by :func:`parse_table` and
:func:`load_table`) chooses which joints of :data:`~dexrl.models.anatomy.FINGER_JOINTS`
exist (the others are rigid) and which actuator drives which joints. One actuator driving
several joints is a *coupling*: the first joint of the group is the driver and every other
joint follows it (``q_follower = coef * q_driver``). :data:`PRESET_TABLES` holds the three
hands of docs/tasks/reorient.md §1; :mod:`dexrl.models.procedural` builds a table into a model.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dexrl.models.anatomy import FINGER_JOINTS, FINGERS, PALM


@dataclass(frozen=True)
class Actuation:
    """One actuator: it drives ``joints[0]``; ``joints[i]`` follows as ``coefs[i] * joints[0]``."""

    joints: tuple[str, ...]
    coefs: tuple[float, ...]
    group: str
    """The finger (or ``palm``) whose DoA this actuator counts for."""

    @property
    def name(self) -> str:
        return f"A_{self.joints[0]}"


@dataclass(frozen=True)
class DoATable:
    """Which joints a procedural hand has, and how its actuators drive them."""

    name: str
    fingers: dict[str, tuple[str, ...]]
    actuators: tuple[Actuation, ...]

    @property
    def joints(self) -> tuple[str, ...]:
        return tuple(j for f in self.fingers.values() for j in f)

    def doa(self) -> dict[str, int]:
        out = {f: 0 for f in self.fingers}
        for a in self.actuators:
            out[a.group] = out.get(a.group, 0) + 1
        return out


class HandTableError(ValueError):
    """A DoA table that cannot be built (the message names the fault)."""


def _parse_actuator(raw: Any, group: str) -> Actuation:
    if isinstance(raw, str):
        raw = [raw]
    if isinstance(raw, Mapping):
        joints = raw.get("joints")
        coefs = raw.get("coefs")
    else:
        joints, coefs = raw, None
    if not isinstance(joints, Sequence) or isinstance(joints, str) or not joints:
        raise HandTableError(
            f"actuator {raw!r} in '{group}' must be a non-empty list of joint names "
            "or a mapping {joints: [...], coefs: [...]}"
        )
    joints = tuple(str(j) for j in joints)
    if coefs is None:
        coefs = (1.0,) * len(joints)
    coefs = tuple(float(c) for c in coefs)
    if len(coefs) != len(joints):
        raise HandTableError(
            f"actuator {list(joints)} in '{group}' has {len(coefs)} coefs for {len(joints)} joints"
        )
    if coefs[0] != 1.0:
        raise HandTableError(
            f"actuator {list(joints)} in '{group}': the driver's coef must be 1, got {coefs[0]}"
        )
    if any(c == 0 for c in coefs):
        raise HandTableError(f"actuator {list(joints)} in '{group}' has a zero coef")
    return Actuation(joints=joints, coefs=coefs, group=group)


def parse_table(data: Mapping[str, Any]) -> DoATable:
    """Validate a DoA table given as a mapping (e.g. loaded from YAML) and return it.

    Format::

        name: my-hand
        fingers:
          thumb: {joints: [THJ5, THJ4, THJ2, THJ1], actuators: [[THJ5], [THJ4], [THJ2, THJ1]]}
          index: {joints: [FFJ4, FFJ3, FFJ2, FFJ1], actuators: [[FFJ4], [FFJ3], [FFJ2, FFJ1]]}
        palm: {actuators: [{joints: [FFJ4, RFJ4], coefs: [1, 1]}]}

    An actuator lists the joints it drives; the first is the driver, the others follow it
    (``coefs`` default to 1). Refused, with the fault named: an unknown finger or joint, a
    joint listed twice, a joint coupled twice, a joint that no actuator drives, a finger with
    no actuation.
    """
    if not isinstance(data, Mapping):
        raise HandTableError(f"a DoA table must be a mapping, got {type(data).__name__}")
    unknown_keys = set(data) - {"name", "fingers", "palm"}
    if unknown_keys:
        raise HandTableError(
            f"unknown key(s) {sorted(unknown_keys)} in DoA table; allowed: name, fingers, palm"
        )
    name = str(data.get("name", "custom"))
    fingers_raw = data.get("fingers")
    if not isinstance(fingers_raw, Mapping) or not fingers_raw:
        raise HandTableError(f"DoA table '{name}' needs a non-empty 'fingers' mapping")
    fingers: dict[str, tuple[str, ...]] = {}
    actuators: list[Actuation] = []
    owner: dict[str, str] = {}
    for finger in FINGERS:  # canonical order, whatever the file's order
        if finger not in fingers_raw:
            continue
        entry = fingers_raw[finger] or {}
        joints = tuple(str(j) for j in entry.get("joints", ()))
        if not joints:
            raise HandTableError(f"finger '{finger}' lists no joints")
        for j in joints:
            if j not in FINGER_JOINTS[finger]:
                raise HandTableError(
                    f"unknown joint '{j}' for finger '{finger}'; valid: {list(FINGER_JOINTS[finger])}"
                )
            if j in owner:
                raise HandTableError(f"joint '{j}' is listed twice")
            owner[j] = finger
        # keep Shadow's proximal-to-distal order
        fingers[finger] = tuple(j for j in FINGER_JOINTS[finger] if j in joints)
        for raw in entry.get("actuators", ()):
            actuators.append(_parse_actuator(raw, finger))
    bad_fingers = sorted(set(fingers_raw) - set(FINGERS))
    if bad_fingers:
        raise HandTableError(f"unknown finger(s) {bad_fingers}; valid: {list(FINGERS)}")
    for raw in (data.get("palm") or {}).get("actuators", ()):
        actuators.append(_parse_actuator(raw, PALM))

    driven: dict[str, str] = {}
    for a in actuators:
        for j in a.joints:
            if j not in owner:
                raise HandTableError(
                    f"actuator {list(a.joints)} in '{a.group}' names unknown joint '{j}'; "
                    f"joints of this hand: {list(owner)}"
                )
            if j in driven:
                raise HandTableError(
                    f"joint '{j}' is coupled twice: in actuator {driven[j]} and {list(a.joints)}"
                )
            driven[j] = str(list(a.joints))
    for finger, joints in fingers.items():
        if not any(a.group == finger for a in actuators):
            raise HandTableError(f"finger '{finger}' has no actuation (no actuator listed)")
        for j in joints:
            if j not in driven:
                raise HandTableError(f"joint '{j}' of finger '{finger}' is driven by no actuator")
    # order actuators as their drivers appear in the hand
    order = {j: i for i, j in enumerate(j for f in fingers.values() for j in f)}
    actuators.sort(key=lambda a: order[a.joints[0]])
    return DoATable(name=name, fingers=fingers, actuators=tuple(actuators))


def load_table(path: str | os.PathLike[str]) -> DoATable:
    """Read and validate a DoA table from a YAML file (see :func:`parse_table`)."""
    import yaml

    p = Path(path)
    if not p.is_file():
        raise HandTableError(f"DoA table file '{p}' does not exist")
    with p.open() as fh:
        return parse_table(yaml.safe_load(fh))


PRESET_TABLES: dict[str, dict[str, Any]] = {
    # docs/tasks/reorient.md §1: 22 joints, 18 actuated; thumb 5; index, middle, ring 3 (J1+J2 coupled);
    # little 3 + palm/metacarpal 1.
    "shadow-like": {
        "name": "shadow-like",
        "fingers": {
            "thumb": {
                "joints": list(FINGER_JOINTS["thumb"]),
                "actuators": [["THJ5"], ["THJ4"], ["THJ3"], ["THJ2"], ["THJ1"]],
            },
            **{
                f: {
                    "joints": list(FINGER_JOINTS[f]),
                    "actuators": [[f"{p}J4"], [f"{p}J3"], [f"{p}J2", f"{p}J1"]],
                }
                for f, p in (("index", "FF"), ("middle", "MF"), ("ring", "RF"))
            },
            "little": {
                "joints": list(FINGER_JOINTS["little"]),
                "actuators": [["LFJ4"], ["LFJ3"], ["LFJ2", "LFJ1"]],
            },
        },
        "palm": {"actuators": [["LFJ5"]]},
    },
    # 20 joints (4 per finger), 13 actuated: thumb 3, index 3, middle 3, ring 2, little 2.
    "bice-like": {
        "name": "bice-like",
        "fingers": {
            "thumb": {
                "joints": ["THJ5", "THJ4", "THJ2", "THJ1"],
                "actuators": [["THJ5"], ["THJ4"], ["THJ2", "THJ1"]],
            },
            **{
                f: {
                    "joints": [f"{p}J4", f"{p}J3", f"{p}J2", f"{p}J1"],
                    "actuators": [[f"{p}J4"], [f"{p}J3"], [f"{p}J2", f"{p}J1"]],
                }
                for f, p in (("index", "FF"), ("middle", "MF"))
            },
            **{
                f: {
                    "joints": [f"{p}J4", f"{p}J3", f"{p}J2", f"{p}J1"],
                    "actuators": [[f"{p}J4"], [f"{p}J3", f"{p}J2", f"{p}J1"]],
                }
                for f, p in (("ring", "RF"), ("little", "LF"))
            },
        },
    },
    # 20 joints, 9 actuated: thumb 2, index 2, middle 2, ring 1, little 1, palm spread 1.
    # No opposable thumb: THJ5 (Shadow's opposition rotation) is rigid.
    "svh-like": {
        "name": "svh-like",
        "fingers": {
            "thumb": {
                "joints": ["THJ4", "THJ3", "THJ2", "THJ1"],
                "actuators": [
                    ["THJ4"],
                    {"joints": ["THJ1", "THJ2", "THJ3"], "coefs": [1.0, 0.4, 0.1]},
                ],
            },
            "index": {
                "joints": ["FFJ4", "FFJ3", "FFJ2", "FFJ1"],
                "actuators": [["FFJ3"], ["FFJ2", "FFJ1"]],
            },
            "middle": {
                "joints": ["MFJ3", "MFJ2", "MFJ1"],
                "actuators": [["MFJ3"], ["MFJ2", "MFJ1"]],
            },
            "ring": {
                "joints": ["RFJ4", "RFJ3", "RFJ2", "RFJ1"],
                "actuators": [["RFJ3", "RFJ2", "RFJ1"]],
            },
            "little": {
                "joints": ["LFJ5", "LFJ4", "LFJ3", "LFJ2", "LFJ1"],
                "actuators": [["LFJ3", "LFJ2", "LFJ1"]],
            },
        },
        "palm": {
            "actuators": [
                {"joints": ["FFJ4", "RFJ4", "LFJ4", "LFJ5"], "coefs": [1.0, 1.0, 1.0, 1.0]}
            ]
        },
    },
}
