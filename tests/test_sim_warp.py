"""The ``warp`` sim backend (MuJoCo Warp) against the ``cpu`` one, on Warp's CPU device.

Skipped when ``mujoco_warp`` is not installed (``pip install -e .[warp]``). The first run
compiles Warp kernels (a minute or more on a small CPU); later runs use ~/.cache/warp.
"""

from __future__ import annotations

import math

import mujoco
import pytest
import torch

pytest.importorskip(
    "mujoco_warp",
    reason="mujoco_warp not installed (the optional 'warp' extra: pip install -e .[warp])",
)

import dexrl.sim as sim_mod  # noqa: E402
from dexrl.models import hands, scenes  # noqa: E402
from dexrl.sim.cpu import CpuSim  # noqa: E402
from dexrl.sim.warp import WarpSim  # noqa: E402

N = 4
SUBSTEPS = 16
_VIEWS = (
    "qpos",
    "qvel",
    "ctrl",
    "mocap_pos",
    "mocap_quat",
    "xpos",
    "xquat",
    "site_xpos",
    "site_xmat",
    "sensordata",
)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    # 16 substeps of 2.08 ms: one control step ends before the cube lands on the palm, so the
    # first comparison below is free of contacts
    cfg = scenes.ReorientSceneConfig(substeps=SUBSTEPS)
    return scenes.compile_scene(scenes.reorient_scene(hands.get("svh-like"), cfg))


@pytest.fixture()
def pair(model):
    """A warp sim and a cpu sim in the same state, with the same ctrl, forwarded."""
    w = WarpSim(model, N, device="cpu")
    c = CpuSim(model, N, nthread=1)
    g = torch.Generator().manual_seed(0)
    lo, hi = (torch.from_numpy(model.actuator_ctrlrange[:, i]) for i in (0, 1))
    ctrl = lo + (hi - lo) * torch.rand(N, model.nu, generator=g, dtype=torch.float64)
    w.ctrl[:] = ctrl
    c.ctrl[:] = ctrl
    w.forward()
    c.forward()
    return w, c


def test_views_match_cpu_layout_and_are_live(pair):
    w, c = pair
    assert w.num_worlds == N and w.device == torch.device("cpu") and w.nthread == 1
    for name in _VIEWS:
        a, b = getattr(w, name), getattr(c, name)
        assert a.shape == b.shape, name
        assert a.dtype == torch.float32, name
    # zero-copy: a write through the tensor is what the simulator sees, and back
    w.qpos[2, 0] = 0.25
    assert w.data.qpos.numpy()[2, 0] == pytest.approx(0.25)
    before = {n: getattr(w, n) for n in _VIEWS}
    w.step(2)
    w.reset(torch.tensor([1]))
    w.forward(torch.tensor([1]))
    assert all(getattr(w, n) is t for n, t in before.items())
    # the env's writes: advanced indexing with float32 values
    ids = torch.tensor([0, 3])
    cols = torch.tensor([0, 1])
    w.qpos[ids[:, None], cols[None, :]] = torch.full((2, 2), 0.1)
    assert torch.allclose(torch.from_numpy(w.data.qpos.numpy()[[0, 3]][:, :2]), torch.tensor(0.1))


def test_forward_matches_cpu(pair):
    w, c = pair
    for name in ("xpos", "xquat", "site_xpos", "site_xmat", "sensordata"):
        torch.testing.assert_close(getattr(w, name).double(), getattr(c, name), atol=1e-5, rtol=0)


def test_step_matches_cpu(pair, model):
    w, c = pair
    q0 = c.qpos.clone()
    w_bad, c_bad = w.step(SUBSTEPS), c.step(SUBSTEPS)
    assert not w_bad.any() and not c_bad.any()
    assert w_bad.dtype == torch.bool and w_bad.shape == (N,)
    # one control step (before contacts matter): float32 agreement
    torch.testing.assert_close(w.qpos.double(), c.qpos, atol=1e-5, rtol=0)
    torch.testing.assert_close(w.qvel.double(), c.qvel, atol=1e-3, rtol=0)
    for _ in range(3):
        assert not w.step(SUBSTEPS).any()
        c.step(SUBSTEPS)
    moved = (c.qpos - q0).abs().max()
    assert moved > 0.1  # the hand really moved...
    # ...and the two backends agree to well under a percent of that (the cube's contacts
    # are computed by different collision code in float32, so not bit for bit)
    torch.testing.assert_close(w.qpos.double(), c.qpos, atol=2e-3, rtol=0)
    torch.testing.assert_close(w.time.double(), c.time, atol=1e-5, rtol=0)
    assert w.unstable_count == 0


def test_reset_selected_rows_only(pair, model):
    w, _ = pair
    w.step(SUBSTEPS)
    snap = {n: getattr(w, n).clone() for n in ("qpos", "qvel", "ctrl", "mocap_pos", "mocap_quat")}
    ids = torch.tensor([1, 3])
    keep = torch.tensor([0, 2])
    w.reset(ids)
    qpos0 = torch.from_numpy(model.qpos0).float()
    torch.testing.assert_close(w.qpos[ids], qpos0.expand(2, -1))
    assert (w.qvel[ids] == 0).all() and (w.ctrl[ids] == 0).all()
    body = [b for b in range(model.nbody) if model.body_mocapid[b] >= 0]
    for field, default in (("mocap_pos", model.body_pos), ("mocap_quat", model.body_quat)):
        d0 = torch.from_numpy(default[body]).float()
        torch.testing.assert_close(getattr(w, field)[ids], d0.expand(2, -1, -1), msg=field)
    assert torch.allclose(w.time[ids], torch.tensor(1.0))
    for n, t in snap.items():
        torch.testing.assert_close(getattr(w, n)[keep], t[keep], rtol=0, atol=0, msg=n)
    # forward(ids) refreshes rows ids only
    derived = {n: getattr(w, n).clone() for n in ("site_xpos", "sensordata", "xpos")}
    w.forward(ids)
    for n, t in derived.items():
        torch.testing.assert_close(getattr(w, n)[keep], t[keep], rtol=0, atol=0, msg=n)
    ref = CpuSim(model, 1, nthread=1)
    ref.forward()
    torch.testing.assert_close(
        w.site_xpos[ids].double(), ref.site_xpos.expand(2, -1, -1), atol=1e-5, rtol=0
    )
    # an empty id list is a no-op
    w.reset(torch.tensor([], dtype=torch.long))
    w.forward(torch.tensor([], dtype=torch.long))


def test_nan_world_reported_unstable_and_isolated(pair):
    w, c = pair
    w.qvel[2, 0] = math.nan
    bad = w.step(SUBSTEPS)
    assert bad.tolist() == [False, False, True, False]
    assert w.unstable_count == 1
    ok = torch.tensor([0, 1, 3])
    assert torch.isfinite(w.qpos[ok]).all() and torch.isfinite(w.qvel[ok]).all()
    c.step(SUBSTEPS)  # the other worlds are not disturbed by the bad one
    torch.testing.assert_close(w.qpos[ok].double(), c.qpos[ok], atol=1e-5, rtol=0)
    # the caller resets it, and it runs again
    w.reset(torch.tensor([2]))
    w.forward(torch.tensor([2]))
    assert not w.step(SUBSTEPS).any()
    assert torch.isfinite(w.qpos).all()


def test_get_data_for_rendering(pair, model):
    w, _ = pair
    w.step(SUBSTEPS)
    d = w.get_data(3)
    assert isinstance(d, mujoco.MjData)
    torch.testing.assert_close(torch.from_numpy(d.qpos).float(), w.qpos[3], atol=1e-6, rtol=0)
    torch.testing.assert_close(
        torch.from_numpy(d.mocap_quat).float(), w.mocap_quat[3], atol=1e-6, rtol=0
    )
    with pytest.raises(IndexError):
        w.get_data(N)


def test_bad_arguments_and_unsupported_features(model):
    with pytest.raises(ValueError, match="num_worlds"):
        WarpSim(model, 0, device="cpu")
    with pytest.raises(ValueError, match="device"):
        WarpSim(model, 1, device="nosuchdevice")
    pgs = mujoco.MjModel.from_xml_string(
        '<mujoco><option solver="PGS"/><worldbody><body><freejoint/>'
        '<geom size=".1"/></body></worldbody></mujoco>'
    )
    with pytest.raises(NotImplementedError, match="mjSOL_PGS"):
        WarpSim(pgs, 1, device="cpu")


@pytest.mark.skipif(
    "warp" not in sim_mod.BACKENDS, reason="dexrl.sim.make has no 'warp' backend yet"
)
def test_reorient_env_runs_on_warp():
    from dexrl.envs.reorient import ReorientVecEnv

    env = ReorientVecEnv(4, "svh-like", backend="warp", seed=0)
    assert isinstance(env.sim, WarpSim)
    obs = env.get_observations()
    for _ in range(3):
        obs, reward, done, extras = env.step(torch.zeros(4, env.num_actions))
    assert torch.isfinite(obs["policy"]).all() and torch.isfinite(reward).all()
    assert not extras["unstable"].any()
