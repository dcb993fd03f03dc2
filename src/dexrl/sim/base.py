"""The interface every simulation backend provides."""

from __future__ import annotations

from abc import ABC, abstractmethod

import mujoco
import torch


class Sim(ABC):
    """N worlds of one model. Arrays are torch tensors, batch dimension first.

    State views (``qpos``, ``qvel``, ``ctrl``, ``mocap_pos``, ``mocap_quat``, ``xfrc_applied``) are live and
    writable; derived views (``site_xpos``, ``site_xmat``, ``xpos``, ``xquat``,
    ``sensordata``) are refreshed by every call and, as with ``mj_step``, describe the state
    before the last substep of a :meth:`step`.
    """

    model: mujoco.MjModel
    num_worlds: int
    device: torch.device

    qpos: torch.Tensor
    qvel: torch.Tensor
    ctrl: torch.Tensor
    mocap_pos: torch.Tensor
    mocap_quat: torch.Tensor
    xfrc_applied: torch.Tensor
    """[N, nbody, 6] Cartesian force and torque applied to each body (world frame), writable;
    cleared by :meth:`reset`."""
    xpos: torch.Tensor
    xquat: torch.Tensor
    site_xpos: torch.Tensor
    site_xmat: torch.Tensor
    sensordata: torch.Tensor

    @abstractmethod
    def step(self, nstep: int) -> torch.Tensor:
        """Advance every world by ``nstep`` substeps; return a bool [N] of unstable worlds.

        An unstable world (NaN, a MuJoCo warning, a solver error) keeps running as far as the
        backend allows; the caller resets it.
        """

    @abstractmethod
    def reset(self, ids: torch.Tensor) -> None:
        """Reset rows ``ids`` to the model defaults (no forward); write state, then forward."""

    @abstractmethod
    def forward(self, ids: torch.Tensor | None = None) -> None:
        """Recompute derived quantities of rows ``ids`` (all if None) from their state."""

    def model_field(self, name: str) -> torch.Tensor:
        """A live, writable [N, ...] view of MjModel field ``name`` with a value per world
        (domain randomisation, system identification, per-world objects). MjOption fields are
        named ``opt.<name>``. Writes take effect at the next step; after a field that
        ``mj_setConst`` reads (masses, armature), call :meth:`set_const`."""
        raise NotImplementedError(
            f"the {type(self).__name__} backend has no per-world model fields; use backend='cpu'"
        )

    def set_const(self, ids: torch.Tensor | None = None) -> None:
        """Recompute the constants derived from per-world model fields (``mj_setConst``) of
        rows ``ids`` (all if None)."""
        raise NotImplementedError(
            f"the {type(self).__name__} backend has no per-world model fields; use backend='cpu'"
        )

    def get_model(self, world: int, out: mujoco.MjModel | None = None) -> mujoco.MjModel:
        """World ``world``'s model, with its per-world fields (for rendering, mj_ functions):
        written into ``out`` (a model of the same sizes) when given, else a copy; the shared
        model itself where no field is per-world."""
        return self.model

    def name2id(self, objtype: mujoco.mjtObj, name: str) -> int:
        i = mujoco.mj_name2id(self.model, objtype, name)
        if i < 0:
            raise KeyError(f"model has no {objtype.name[6:].lower()} named '{name}'")
        return i
