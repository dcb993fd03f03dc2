"""The ``warp`` backend: MuJoCo Warp (``mujoco-warp``), on a CUDA GPU or Warp's CPU device.

Every field is a ``warp.array`` of the batched ``mujoco_warp.Data``; each is wrapped once by
``wp.to_torch`` (zero-copy, shared memory), so ``sim.qpos`` and friends are live float32
tensors on ``sim.device`` that stay the same objects for the life of the sim. Writes into them
(``sim.qpos[ids[:, None], cols] = x``) go straight to the simulator; a written tensor must be
float32 (torch's index-put does not cast: use ``x.to(sim.qpos.dtype)``).

Differences from the ``cpu`` backend:

- float32, not float64: trajectories agree with ``cpu`` to float32 precision over short
  horizons and then drift apart (contact-rich dynamics are chaotic).
- MuJoCo Warp never resets a world by itself. A world is reported unstable when its qpos/qvel
  hold NaN/inf, or when its constraints overflowed ``njmax`` (it was stepped with rows
  dropped). Contact overflow (``nconmax``) cannot be tied to one world: it warns once.
- Warp's CPU device runs each kernel on one thread, so ``nthread`` has no effect (it is
  accepted for interface parity and ``sim.nthread`` is 1). The CPU device is for tests; it is
  much slower than the ``cpu`` backend.
- ``forward(ids)`` computes every world (MuJoCo Warp has no per-world forward) and then puts
  back the derived views (``xpos`` … ``sensordata``) of the other rows, so only rows ``ids``
  change, as with ``cpu``. No state is changed by a forward.
- The first use compiles Warp kernels (minutes on a small CPU; cached in ~/.cache/warp).

Model features the reorientation scenes use (hinge joints with limits, joint equalities,
position actuators, a free body, a mocap body, touch sensors, implicitfast, Newton, pyramidal
cones) are all supported by mujoco-warp 4.0.0. For a model with one that is not,
:class:`WarpSim` raises ``NotImplementedError`` naming it (mujoco_warp's own check).
"""

from __future__ import annotations

import warnings

import mujoco
import mujoco_warp as mjw
import torch
import warp as wp

from dexrl.sim.base import Sim

_T0 = 1.0  # start time of every world, as in the cpu backend
_STATE = ("qpos", "qvel", "ctrl", "mocap_pos", "mocap_quat", "act", "xfrc_applied")
_DERIVED = ("xpos", "xquat", "site_xpos", "site_xmat", "sensordata")
# per-world overflows: that world was stepped with constraint rows dropped
_WORLD_OVERFLOW = int(mjw.OverflowType.NEFC | mjw.OverflowType.NJMAX_NNZ)
# batch-wide overflows: contacts were dropped, in worlds that cannot be told apart
_BATCH_OVERFLOW = int(
    mjw.OverflowType.BROADPHASE | mjw.OverflowType.NARROWPHASE | mjw.OverflowType.CCD
)


def default_device() -> str:
    """``cuda:0`` when Warp sees a CUDA device, else ``cpu``."""
    return "cuda:0" if wp.is_cuda_available() else "cpu"


def constraint_rows(model: mujoco.MjModel, nconmax: int) -> int:
    """An upper bound on one world's constraint rows with ``nconmax`` contacts."""
    ne = 0
    for t in model.eq_type:
        ne += {
            mujoco.mjtEq.mjEQ_CONNECT: 3,
            mujoco.mjtEq.mjEQ_WELD: 6,
        }.get(mujoco.mjtEq(t), 1)
    nf = int((model.dof_frictionloss > 0).sum()) + int((model.tendon_frictionloss > 0).sum())
    nl = int(model.jnt_limited.sum()) + int(model.tendon_limited.sum())
    condim = int(model.geom_condim.max()) if model.ngeom else 1
    if model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL:
        per_contact = max(1, 2 * (condim - 1))
    else:
        per_contact = condim
    return ne + nf + nl + nconmax * per_contact


class WarpSim(Sim):
    def __init__(
        self,
        model: mujoco.MjModel,
        num_worlds: int,
        *,
        nthread: int = 0,
        device: str | None = None,
        nconmax: int | None = None,
        njmax: int | None = None,
    ) -> None:
        if int(num_worlds) < 1:
            raise ValueError(f"num_worlds must be >= 1, got {num_worlds}")
        if int(nthread) < 0:
            raise ValueError(f"nthread must be >= 0 (0: all cores), got {nthread}")
        device = default_device() if device is None else str(device)
        try:
            self._wp_device = wp.get_device(device)
        except (RuntimeError, ValueError) as e:
            raise ValueError(
                f"Warp device '{device}' is not available; valid: "
                f"{', '.join(d.alias for d in wp.get_devices())}"
            ) from e
        self.model = model
        self.num_worlds = int(num_worlds)
        self.nthread = 1  # Warp's CPU device is single-threaded; a GPU ignores it
        self.device = torch.device(wp.device_to_torch(self._wp_device))
        self.nconmax = 32 if nconmax is None else int(nconmax)
        self.njmax = constraint_rows(model, self.nconmax) if njmax is None else int(njmax)
        with wp.ScopedDevice(self._wp_device):
            try:
                self.wmodel = mjw.put_model(model)
            except NotImplementedError as e:
                raise NotImplementedError(
                    f"MuJoCo Warp {mjw.__version__} cannot simulate this model: {e} "
                    "(use backend 'cpu')"
                ) from e
            self.wmodel.opt.warn_overflow = 0  # no printf per world per substep; see step()
            self.data = mjw.make_data(
                model, nworld=self.num_worlds, nconmax=self.nconmax, njmax=self.njmax
            )
            self._reset_mask_t = torch.zeros(self.num_worlds, dtype=torch.bool, device=self.device)
            self._reset_mask = wp.from_torch(self._reset_mask_t, dtype=wp.bool)
        for name in _STATE + _DERIVED + ("time",):
            if name == "act" and model.na == 0:
                continue
            t = wp.to_torch(getattr(self.data, name))
            if name == "site_xmat":  # [N, nsite, 3, 3] -> [N, nsite, 9], as mujoco lays it out
                t = t.view(self.num_worlds, model.nsite, 9)
            setattr(self, name, t)
        self._overflow = wp.to_torch(self.data.overflow)
        self._derived = [getattr(self, n) for n in _DERIVED]
        self._graphs: dict[int, object] = {}
        self._warned: set[int] = set()
        self.unstable_count = 0
        self.overflow_count = 0
        with self._scope():
            mjw.reset_data(self.wmodel, self.data)
        self.time[:] = _T0

    # ------------------------------------------------------------------------------ helpers
    def _scope(self):
        """Run Warp work on our device, ordered after torch's pending work there."""
        if self._wp_device.is_cuda:
            torch.cuda.synchronize(self.device)
        return wp.ScopedDevice(self._wp_device)

    def _done(self) -> None:
        if self._wp_device.is_cuda:
            wp.synchronize_device(self._wp_device)

    def _ids(self, ids) -> torch.Tensor:
        return torch.as_tensor(ids, dtype=torch.long).reshape(-1).to(self.device)

    def _step_eager(self, nstep: int) -> None:
        for _ in range(nstep):
            mjw.step(self.wmodel, self.data)

    def _step_graph(self, nstep: int) -> None:
        """On CUDA: capture ``nstep`` substeps once as a CUDA graph, then replay it."""
        graph = self._graphs.get(nstep)
        if graph is None:
            if not self._graphs:  # kernels must be loaded before a capture
                self._step_eager(nstep)
                self._graphs[-1] = None
                return
            try:
                with wp.ScopedCapture(self._wp_device) as cap:
                    self._step_eager(nstep)
            except Exception as e:  # noqa: BLE001 - fall back to launching kernels one by one
                warnings.warn(
                    f"CUDA graph capture failed ({e}); stepping without graphs",
                    RuntimeWarning,
                    stacklevel=3,
                )
                self._graphs[nstep] = False
                self._step_eager(nstep)
                return
            graph = self._graphs[nstep] = cap.graph
        if graph is False:
            self._step_eager(nstep)
        else:
            wp.capture_launch(graph)

    # ------------------------------------------------------------------------------ Sim
    def step(self, nstep: int) -> torch.Tensor:
        nstep = int(nstep)
        if nstep < 1:
            raise ValueError(f"nstep must be >= 1, got {nstep}")
        with self._scope():
            self._overflow.zero_()
            if self._wp_device.is_cuda:
                self._step_graph(nstep)
            else:
                self._step_eager(nstep)
            self._done()
        bad = ~(torch.isfinite(self.qpos).all(1) & torch.isfinite(self.qvel).all(1))
        flags = self._overflow
        bad |= (flags & _WORLD_OVERFLOW) != 0
        batch_flags = 0
        if bool((flags != 0).any()):
            for bit in mjw.OverflowType:
                if bit & (_WORLD_OVERFLOW | _BATCH_OVERFLOW) and bool(
                    ((flags & int(bit)) != 0).any()
                ):
                    batch_flags |= int(bit)
        if batch_flags:
            self.overflow_count += 1
            self._warn_overflow(batch_flags)
        self.unstable_count += int(bad.sum())
        return bad

    def _warn_overflow(self, flags: int) -> None:
        for bit, what in (
            (
                mjw.OverflowType.NEFC,
                f"constraint rows overflowed njmax={self.njmax}; those "
                "worlds are reported unstable; raise njmax",
            ),
            (
                mjw.OverflowType.NJMAX_NNZ,
                "constraint Jacobian overflowed njmax_nnz; those "
                "worlds are reported unstable; raise njmax",
            ),
            (
                mjw.OverflowType.BROADPHASE,
                f"contact candidates overflowed nconmax="
                f"{self.nconmax} per world; contacts were dropped; raise nconmax",
            ),
            (
                mjw.OverflowType.NARROWPHASE,
                f"contacts overflowed nconmax={self.nconmax} per "
                "world; contacts were dropped; raise nconmax",
            ),
            (mjw.OverflowType.CCD, "convex-collision contacts overflowed; raise nconmax"),
        ):
            if flags & int(bit) and int(bit) not in self._warned:
                self._warned.add(int(bit))
                warnings.warn(f"MuJoCo Warp: {what}", RuntimeWarning, stacklevel=3)

    def reset(self, ids: torch.Tensor) -> None:
        idx = self._ids(ids)
        if not idx.numel():
            return
        with self._scope():
            self._reset_mask_t.zero_()
            self._reset_mask_t[idx] = True
            mjw.reset_data(self.wmodel, self.data, reset=self._reset_mask)
            self._done()
        self.time[idx] = _T0

    def forward(self, ids: torch.Tensor | None = None) -> None:
        if ids is None:
            with self._scope():
                mjw.forward(self.wmodel, self.data)
                self._done()
            return
        idx = self._ids(ids)
        if not idx.numel():
            return
        keep = torch.ones(self.num_worlds, dtype=torch.bool, device=self.device)
        keep[idx] = False
        saved = [t[keep] for t in self._derived] if keep.any() else None
        with self._scope():
            mjw.forward(self.wmodel, self.data)
            self._done()
        if saved is not None:
            for t, s in zip(self._derived, saved):
                t[keep] = s

    def get_data(self, world: int) -> mujoco.MjData:
        """World ``world`` as an MjData (float64) with derived fields computed (for rendering)."""
        world = int(world)
        if not 0 <= world < self.num_worlds:
            raise IndexError(f"world {world} out of range [0, {self.num_worlds})")
        data = mujoco.MjData(self.model)
        # only the state: derived fields are recomputed on the host by mj_forward
        for name in ("qpos", "qvel", "ctrl", "mocap_pos", "mocap_quat", "act"):
            if name == "act" and self.model.na == 0:
                continue
            getattr(data, name)[:] = getattr(self, name)[world].detach().cpu().numpy()
        data.time = float(self.time[world])
        mujoco.mj_forward(self.model, data)
        return data


__all__ = ["WarpSim", "constraint_rows", "default_device"]
