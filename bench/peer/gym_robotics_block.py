#!/usr/bin/env python
"""Peer throughput measurement: Gymnasium-Robotics Shadow hand block env.

Run with the peer venv's python (see setup_peer_venv.sh), not the project venv:
gymnasium-robotics 1.4.2 needs mujoco 3.x.

Measures HandManipulateBlockRotateXYZ-v1 at its defaults with random actions:
  (a) single env via gymnasium.make, reset on terminated/truncated;
  (b) gymnasium.vector.SyncVectorEnv with N copies (default autoreset);
  (c) raw mujoco.mj_step on the env's own model/data, one thread.
Prints ONE JSON object on the last line of stdout; everything else goes to stderr.
"""

import os

# One thread everywhere (mujoco's mj_step is single-threaded anyway; this just
# keeps numpy/BLAS from spawning pools). Must be set before numpy is imported.
for _v in (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
):
    os.environ.setdefault(_v, "1")
# No rendering is done; skip GL setup entirely so it runs headless.
os.environ.setdefault("MUJOCO_GL", "disable")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

ENV_ID = "HandManipulateBlockRotateXYZ-v1"


def _log(*a):
    print(*a, file=sys.stderr, flush=True)


def _import_stack():
    warnings.filterwarnings("ignore")
    # gymnasium_robotics prints an Adroit reward-version notice on import; keep
    # stdout clean for the JSON line.
    with contextlib.redirect_stdout(io.StringIO()) as buf:
        import gymnasium as gym
        import gymnasium_robotics
        import mujoco
        import numpy as np

        gym.register_envs(gymnasium_robotics)
    if buf.getvalue().strip():
        _log(buf.getvalue().strip())
    from importlib.metadata import version

    versions = {
        "gymnasium": version("gymnasium"),
        "gymnasium-robotics": version("gymnasium-robotics"),
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
    }
    return gym, mujoco, np, versions


def _sim_s_per_step(env):
    u = env.unwrapped
    n_sub = getattr(u, "n_substeps", None) or getattr(u, "frame_skip", None)
    dt = float(u.model.opt.timestep) * int(n_sub)
    return dt, float(u.model.opt.timestep), int(n_sub)


def _timed_loop(step_fn, seconds, warmup_s, on_start=None):
    """Call step_fn() (returns #env-steps done) for warmup_s, then for `seconds`."""
    t_end = time.perf_counter() + warmup_s
    while time.perf_counter() < t_end:
        step_fn()
    if on_start is not None:
        on_start()
    n = 0
    t0 = time.perf_counter()
    t_end = t0 + seconds
    while True:
        n += step_fn()
        t = time.perf_counter()
        if t >= t_end:
            return n, t - t0


def measure_single(gym, seconds, warmup_s, seed):
    env = gym.make(ENV_ID)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    dt, timestep, n_sub = _sim_s_per_step(env)
    stats = {"resets": 0}

    def step():
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
            stats["resets"] += 1
        return 1

    steps, wall = _timed_loop(step, seconds, warmup_s, on_start=lambda: stats.update(resets=0))
    env.close()
    sps = steps / wall
    return {
        "steps_per_s": round(sps, 1),
        "sim_s_per_step": dt,
        "sim_s_per_wall_s": round(sps * dt, 2),
        "steps": steps,
        "wall_s": round(wall, 3),
        "episodes_reset": stats["resets"],
        "max_episode_steps": env.spec.max_episode_steps,
        "model_timestep": timestep,
        "n_substeps": n_sub,
    }


def measure_sync_vector(gym, np, num_envs, seconds, warmup_s, seed):
    venv = gym.vector.SyncVectorEnv([lambda: gym.make(ENV_ID) for _ in range(num_envs)])
    venv.reset(seed=seed)
    venv.action_space.seed(seed)
    dt, _, _ = _sim_s_per_step(venv.envs[0])
    mode = getattr(getattr(venv, "autoreset_mode", None), "name", "NEXT_STEP")
    # In NEXT_STEP mode (gymnasium default) the call after an episode ends
    # resets that sub-env instead of stepping it: count those separately so the
    # simulated-time figure only counts real physics steps.
    st = {"done": np.zeros(num_envs, dtype=bool), "reset_calls": 0}

    def step():
        _, _, term, trunc, _ = venv.step(venv.action_space.sample())
        if mode == "NEXT_STEP":
            st["reset_calls"] += int(st["done"].sum())
        st["done"] = np.logical_or(term, trunc)
        return num_envs

    steps, wall = _timed_loop(step, seconds, warmup_s, on_start=lambda: st.update(reset_calls=0))
    venv.close()
    physics_steps = steps - st["reset_calls"]
    sps = steps / wall
    return {
        "num_envs": num_envs,
        "steps_per_s": round(sps, 1),
        "sim_s_per_step": dt,
        "sim_s_per_wall_s": round(physics_steps * dt / wall, 2),
        "steps": steps,
        "autoreset_reset_calls": st["reset_calls"],
        "wall_s": round(wall, 3),
        "autoreset_mode": mode,
    }


def measure_raw(gym, mujoco, np, seconds, warmup_s, seed):
    env = gym.make(ENV_ID)
    env.reset(seed=seed)
    u = env.unwrapped
    m, d = u.model, u.data
    dt, timestep, n_sub = _sim_s_per_step(env)
    ep_len = int(env.spec.max_episode_steps or 100)
    qpos0, qvel0, act0 = d.qpos.copy(), d.qvel.copy(), d.act.copy()
    rng = np.random.default_rng(seed)
    lo, hi = m.actuator_ctrlrange[:, 0].copy(), m.actuator_ctrlrange[:, 1].copy()
    chunk = n_sub  # one env-step's worth of mj_step calls per chunk
    st = {"k": 0}

    # Same regime as the env: new random ctrl every n_substeps physics steps,
    # state restored every episode length; only mj_step calls are in the loop
    # body besides that bookkeeping.
    def step():
        d.ctrl[:] = rng.uniform(lo, hi)
        for _ in range(chunk):
            mujoco.mj_step(m, d)
        st["k"] += 1
        if st["k"] % ep_len == 0:
            d.qpos[:], d.qvel[:], d.act[:] = qpos0, qvel0, act0
            mujoco.mj_forward(m, d)
        return chunk

    n, wall = _timed_loop(step, seconds, warmup_s)
    env.close()
    rate = n / wall
    return {
        "mj_step_per_s": round(rate, 1),
        "model_timestep": timestep,
        "env_step_equiv_per_s": round(rate / n_sub, 1),
        "sim_s_per_wall_s": round(rate * timestep, 2),
        "steps": n,
        "wall_s": round(wall, 3),
        "nq": int(m.nq),
        "nv": int(m.nv),
        "nu": int(m.nu),
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--seconds", type=float, default=5.0, help="wall-clock budget per measurement (default 5)"
    )
    p.add_argument("--num-envs", type=int, default=8, help="copies for SyncVectorEnv (default 8)")
    p.add_argument(
        "--warmup",
        type=float,
        default=1.0,
        help="warm-up seconds before each timed run (default 1)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--cpu", type=int, default=None, help="pin the process to this CPU (default: no pinning)"
    )
    a = p.parse_args(argv)

    if a.cpu is not None and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {a.cpu})

    gym, mujoco, np, versions = _import_stack()
    _log(f"peer: {versions}  env={ENV_ID}  seconds={a.seconds} num_envs={a.num_envs}")

    single = measure_single(gym, a.seconds, a.warmup, a.seed)
    _log(f"single: {single['steps_per_s']} steps/s")
    vec = measure_sync_vector(gym, np, a.num_envs, a.seconds, a.warmup, a.seed)
    _log(f"sync_vector[{a.num_envs}]: {vec['steps_per_s']} steps/s")
    raw = measure_raw(gym, mujoco, np, a.seconds, a.warmup, a.seed)
    _log(f"raw mj_step: {raw['mj_step_per_s']} /s")

    out = {
        "peer": f"gymnasium-robotics {versions['gymnasium-robotics']} / mujoco {versions['mujoco']}",
        "env_id": ENV_ID,
        "versions": versions,
        "single": single,
        "sync_vector": vec,
        "raw_mj_step_per_s": raw["mj_step_per_s"],
        "raw_mj_step": raw,
        "threads": 1,
        "cpu_pinned": a.cpu,
        "seconds": a.seconds,
        "warmup_s": a.warmup,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "os_cpu_count": os.cpu_count(),
    }
    sys.stdout.flush()
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
