"""The MuJoCo Menagerie hands dexrl knows, and where their model files are found.

:data:`MODELS` says how to read each hand (its palm body and axes, its fingers' root bodies);
:mod:`dexrl.models.menagerie` turns a model into a ``HandSpec``.

Where the model files come from, in this order:

1. ``$MENAGERIE_ROOT/<name>/right_hand.xml`` when ``MENAGERIE_ROOT`` is set (a Menagerie
   checkout, or any folder holding the model folders; the ``mujoco-menagerie`` package reads
   the same variable). When it is set, nothing else is tried.
2. The ``mujoco-menagerie`` package (``mujoco_menagerie.get(name).path()``), which downloads
   the model into its cache on first use.

Neither: :class:`MenagerieNotFoundError` (a ``FileNotFoundError``) says how to fix it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

_FIX = (
    "set MENAGERIE_ROOT to a folder with a MuJoCo Menagerie checkout, "
    "or install mujoco-menagerie with internet access"
)


class MenagerieNotFoundError(FileNotFoundError):
    """A Menagerie model's files could not be found (the message says how to fix it)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


@dataclass(frozen=True)
class _Model:
    """How to read one Menagerie hand (worked out from its XML; checked in the tests)."""

    name: str
    palm_body: str
    palm_x: tuple[float, float, float]
    """The palm frame's x axis (little → thumb) in the palm body's frame."""
    palm_y: tuple[float, float, float]
    """The palm frame's y axis (wrist → fingers) in the palm body's frame."""
    fingers: dict[str, str]
    """Finger → root body; the finger is that body's subtree."""
    bases: dict[str, str] = field(default_factory=dict)
    """Finger → body whose position is the finger's base, where not the root body."""
    palm_joints: tuple[str, ...] = ()
    """Joints inside a finger whose actuators count for the palm."""
    xml: str = "right_hand.xml"


MODELS: dict[str, _Model] = {
    # rh_palm: x little → thumb, z toward the fingers, -y out of the palm (fingers curl to -y).
    "shadow_hand": _Model(
        name="shadow_hand",
        palm_body="rh_palm",
        palm_x=(1, 0, 0),
        palm_y=(0, 0, 1),
        fingers={
            "thumb": "rh_thbase",
            "index": "rh_ffknuckle",
            "middle": "rh_mfknuckle",
            "ring": "rh_rfknuckle",
            "little": "rh_lfmetacarpal",
        },
        bases={"little": "rh_lfknuckle"},
        palm_joints=("rh_LFJ5",),
    ),
    # palm: z toward the fingers, +y toward the index/thumb side, +x out of the palm.
    "wonik_allegro": _Model(
        name="wonik_allegro",
        palm_body="palm",
        palm_x=(0, 1, 0),
        palm_y=(0, 0, 1),
        fingers={
            "thumb": "th_base",
            "index": "ff_base",
            "middle": "mf_base",
            "ring": "rf_base",
        },
    ),
    # palm: x toward the fingers, +y toward the index/thumb side, -z out of the palm.
    "leap_hand": _Model(
        name="leap_hand",
        palm_body="palm",
        palm_x=(0, 1, 0),
        palm_y=(1, 0, 0),
        fingers={
            "thumb": "th_mp",
            "index": "if_bs",
            "middle": "mf_bs",
            "ring": "rf_bs",
        },
    ),
}


ROBOTS: dict[str, str] = {
    "universal_robots_ur5e": "ur5e.xml",
    "shadow_dexee": "shadow_dexee.xml",
    "robotiq_2f85": "2f85.xml",
    "franka_fr3": "fr3.xml",
    "sharpa_wave": "right_hand.xml",
}
"""The other Menagerie models dexrl uses (arms and grippers) → their XML in the model folder."""


def _xml_name(name: str) -> str:
    if name in MODELS:
        return MODELS[name].xml
    if name in ROBOTS:
        return ROBOTS[name]
    raise KeyError(f"unknown Menagerie model '{name}'; known: {', '.join([*MODELS, *ROBOTS])}")


def menagerie_root() -> Path | None:
    """The folder named by ``MENAGERIE_ROOT``, or None when it is unset."""
    root = os.environ.get("MENAGERIE_ROOT")
    return Path(root).expanduser() if root else None


def _not_found(name: str, why: str) -> MenagerieNotFoundError:
    return MenagerieNotFoundError(
        f"MuJoCo Menagerie model '{name}' could not be found: {why}. To fix: {_FIX}."
    )


def model_xml(name: str, *, download: bool = True) -> Path:
    """Path of model ``name``'s XML (a hand of :data:`MODELS` or a robot of :data:`ROBOTS`);
    ``download=False`` never lets mujoco-menagerie fetch it."""
    xml_name = _xml_name(name)
    root = menagerie_root()
    if root is not None:
        xml = root / name / xml_name
        if not xml.is_file():
            raise _not_found(name, f"MENAGERIE_ROOT={root} holds no {name}/{xml_name}")
        return xml
    try:
        import mujoco_menagerie as mm
    except ImportError:
        raise _not_found(
            name,
            "MENAGERIE_ROOT is unset and the mujoco-menagerie package is not installed",
        ) from None
    try:
        robot = mm.get(name)
        if not download and not mm.Cache().is_cached(robot):
            raise _not_found(name, "mujoco-menagerie has not downloaded it yet")
        folder = Path(robot.path(progress=None))
    except MenagerieNotFoundError:
        raise
    except Exception as e:  # MenagerieError, DownloadError, OSError: no network, no cache
        raise _not_found(name, f"mujoco-menagerie could not provide it ({e})") from e
    xml = folder / xml_name
    if not xml.is_file():
        raise _not_found(name, f"mujoco-menagerie's copy at {folder} has no {xml_name}")
    return xml


def available(name: str) -> bool:
    """Whether model ``name``'s files are on disk now (never downloads)."""
    try:
        model_xml(name, download=False)
    except (MenagerieNotFoundError, KeyError):
        return False
    return True
