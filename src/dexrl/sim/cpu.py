"""The ``cpu`` backend: ``mujoco.batch.Batch`` (MuJoCo ≥ 4), threads in native code.

Every field is bound once; the batch's live numpy arrays are wrapped by ``torch.from_numpy``,
so reading ``sim.qpos`` costs no copy. Results are bit-identical at any thread count
(``mujoco.batch`` guarantees it), so a seed gives one trajectory whatever ``nthread`` is.
"""

from __future__ import annotations

import os
import warnings

import mujoco
import mujoco.batch
import numpy as np
import torch

from dexrl.sim.base import Sim

_T0 = 1.0  # start time of every world; an automatic MuJoCo reset sets time to 0
_STATE = ("qpos", "qvel", "ctrl", "mocap_pos", "mocap_quat", "act", "xfrc_applied")
_DERIVED = ("xpos", "xquat", "site_xpos", "site_xmat", "sensordata")


def _view(a: np.ndarray) -> torch.Tensor:
    with warnings.catch_warnings():
        # derived fields are read-only to numpy; torch only reads them
        warnings.simplefilter("ignore", UserWarning)
        return torch.from_numpy(a)


class CpuSim(Sim):
    def __init__(self, model: mujoco.MjModel, num_worlds: int, *, nthread: int = 0) -> None:
        if int(num_worlds) < 1:
            raise ValueError(f"num_worlds must be >= 1, got {num_worlds}")
        nthread = int(nthread) or (os.cpu_count() or 1)
        if nthread < 1:
            raise ValueError(f"nthread must be >= 0 (0: all cores), got {nthread}")
        self.model = model
        self.num_worlds = int(num_worlds)
        self.nthread = nthread
        self.device = torch.device("cpu")
        self.batch = mujoco.batch.Batch(model, self.num_worlds, nthread=nthread)
        for name in _STATE + _DERIVED + ("time",):
            if name == "act" and model.na == 0:
                continue
            arr = self.batch.bind(name)
            setattr(self, name, _view(arr))
        self._time_np = self.batch.bind("time")
        self.batch.reset()
        self._time_np[:] = _T0
        self.unstable_count = 0
        self._fields: dict[str, torch.Tensor] = {}

    def step(self, nstep: int) -> torch.Tensor:
        # mj_step resets a world whose accelerations blow up (and warns), setting its time to
        # 0; worlds start at time T0 > 0 (see reset), so such a world's time falls behind.
        before = self._time_np.copy()
        bad = np.zeros(self.num_worlds, dtype=bool)
        try:
            self.batch.step(nstep=nstep)
        except mujoco.batch.SimulationError as e:  # those worlds kept their pre-call state
            bad[np.asarray(e.ids, dtype=int)] = True
        expected = before + nstep * self.model.opt.timestep
        bad |= self._time_np < expected - 0.5 * self.model.opt.timestep
        qpos = self.batch.bind("qpos")
        qvel = self.batch.bind("qvel")
        bad |= ~np.isfinite(qpos).all(axis=1) | ~np.isfinite(qvel).all(axis=1)
        self.unstable_count += int(bad.sum())
        return torch.from_numpy(bad)

    def reset(self, ids: torch.Tensor) -> None:
        idx = np.asarray(ids, dtype=np.int64).reshape(-1)
        if idx.size:
            self.batch.reset(idx, stage=mujoco.mjtStage.mjSTAGE_NONE)
            self._time_np[idx] = _T0

    def forward(self, ids: torch.Tensor | None = None) -> None:
        if ids is None:
            self.batch.forward()
            return
        idx = np.asarray(ids, dtype=np.int64).reshape(-1)
        if idx.size:
            self.batch.forward(idx)

    def get_data(self, world: int) -> mujoco.MjData:
        """World ``world`` as an MjData with derived fields computed (for rendering)."""
        data = self.batch.get_data(world)
        mujoco.mj_forward(self.get_model(world), data)
        return data

    def model_field(self, name: str) -> torch.Tensor:
        """``mujoco.batch.Batch.expand``: the field becomes per-world on first use (zero-copy
        torch view of the batch's live array)."""
        if name not in self._fields:
            if name not in mujoco.batch.MODEL_FIELDS:
                raise KeyError(f"MjModel has no field {name!r} (see mujoco.batch.MODEL_FIELDS)")
            self._fields[name] = torch.from_numpy(self.batch.expand(name))
        return self._fields[name]

    def set_const(self, ids: torch.Tensor | None = None) -> None:
        if ids is None:
            self.batch.set_const()
        else:
            self.batch.set_const(np.asarray(ids, dtype=np.int32).reshape(-1))

    def get_model(self, world: int, out: mujoco.MjModel | None = None) -> mujoco.MjModel:
        if not self._fields:
            return self.model
        return self.batch.get_model(int(world), out)
