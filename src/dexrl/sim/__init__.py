"""Batched simulation: N worlds of one model, stepped together.

Backends share one interface (:class:`dexrl.sim.base.Sim`), so tasks never know which one runs:

- ``cpu`` (default): ``mujoco.batch.Batch`` — native threads across worlds.
- ``warp``: MuJoCo Warp (GPU, or Warp's CPU device for tests); float32 torch views on
  ``sim.device``. Needs the optional extra: ``pip install -e .[warp]``.
"""

from __future__ import annotations

import mujoco

from dexrl.sim.base import Sim
from dexrl.sim.cpu import CpuSim

BACKENDS = ("cpu", "warp")


def make(
    model: mujoco.MjModel,
    num_worlds: int,
    *,
    backend: str = "cpu",
    nthread: int = 0,
    device: str | None = None,
) -> Sim:
    """A batch of ``num_worlds`` copies of ``model`` on ``backend``.

    ``device``: ``cpu`` only for the cpu backend; for warp a Warp device (``cpu``,
    ``cuda:0``), default ``cuda:0`` when available, else ``cpu``.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown sim backend '{backend}'; valid backends: {', '.join(BACKENDS)}")
    if backend == "warp":
        try:
            from dexrl.sim.warp import WarpSim
        except ModuleNotFoundError as e:
            if e.name not in ("mujoco_warp", "warp"):
                raise
            raise ModuleNotFoundError(
                f"sim backend 'warp' needs mujoco-warp ({e}); install it with: pip install -e '.[warp]'"
            ) from e
        return WarpSim(model, num_worlds, nthread=nthread, device=device)
    if device not in (None, "cpu"):
        raise ValueError(f"device '{device}' is not available with backend 'cpu'; use 'cpu'")
    return CpuSim(model, num_worlds, nthread=nthread)


__all__ = ["BACKENDS", "CpuSim", "Sim", "make"]
