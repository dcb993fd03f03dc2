"""dexrl: train, evaluate and compare dexterous robot-hand manipulation policies in MuJoCo."""

import os as _os

__version__ = "0.1.0"

# Offscreen rendering without a display needs EGL, chosen before mujoco is first imported.
if not _os.environ.get("MUJOCO_GL") and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"


def _register() -> None:
    from dexrl.envs.registration import register_envs

    register_envs()


_register()
