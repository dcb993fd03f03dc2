"""Batched simulation: N worlds of one model, stepped together.

Backends share one interface (:class:`dexrl.sim.base.Sim`), so tasks never know which one runs:

- ``cpu`` (default): ``mujoco.batch.Batch`` — native threads across worlds.
- ``warp``: MuJoCo Warp (GPU, or Warp's CPU device for tests) — not yet implemented; the
  interface (torch tensors in and out, reset by row ids) is what it must provide.
"""

from __future__ import annotations

import mujoco

from dexrl.sim.base import Sim
from dexrl.sim.cpu import CpuSim

BACKENDS = ("cpu",)


def make(model: mujoco.MjModel, num_worlds: int, *, backend: str = "cpu", nthread: int = 0) -> Sim:
    """A batch of ``num_worlds`` copies of ``model`` on ``backend``."""
    if backend not in BACKENDS:
        raise ValueError(f"unknown sim backend '{backend}'; valid backends: {', '.join(BACKENDS)}")
    return CpuSim(model, num_worlds, nthread=nthread)


__all__ = ["BACKENDS", "CpuSim", "Sim", "make"]
