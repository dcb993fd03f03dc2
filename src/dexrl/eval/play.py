"""``dexrl play`` for the tasks trained on the batched rsl_rl env (reorientation, rotation):
roll a trained, random or zero policy in one world and write a video (MP4 with
imageio-ffmpeg, else GIF) or open MuJoCo's viewer. The evaluation config of the run is used
(no training curriculum)."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import torch

from dexrl.pretrained import eval_task_config, open_target
from dexrl.runtime import CheckpointError


def make_actor(run, policy: str, env, seed: int, checkpoint: str | None = None):
    """The trained actor of ``run`` (``policy="trained"``) or a random / zero baseline."""
    from dexrl.eval.reorient import PolicyActor, RandomActor, ZeroActor

    if policy == "random":
        return RandomActor(env.num_actions, seed)
    if policy == "zero":
        return ZeroActor(env.num_actions)
    return PolicyActor(run.learner_module().load_actor(run, env, checkpoint))


def play_main(target: str, argv: list[str], *, metric: str, label: str,
              default_steps: int = 300) -> int:  # fmt: skip
    """Parse ``argv`` and play; the last line reports ``metric`` (a task metric) as ``label``."""
    p = argparse.ArgumentParser(prog="dexrl play RUN", description="roll out; video or viewer")
    p.add_argument("--steps", type=int, default=default_steps, help="control steps")
    p.add_argument("--seed", type=int, default=42)
    p.add_argument("--out", default=None, help="video file (.mp4 or .gif)")
    p.add_argument("--viewer", action="store_true", help="open mujoco.viewer (needs a display)")
    p.add_argument("--width", type=int, default=480)
    p.add_argument("--height", type=int, default=352)  # a multiple of 16 for H.264
    p.add_argument("--camera", default="side")
    p.add_argument("--policy", default="trained", choices=["trained", "random", "zero"])
    args = p.parse_args(argv)
    if args.steps < 1:
        print("dexrl play: --steps must be >= 1", file=sys.stderr)
        return 2
    if not args.viewer and not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")
    from dexrl.learners import rsl_ppo

    try:
        run, out_dir = open_target(target)
        cfg = eval_task_config(run.cfg.task)
        env = rsl_ppo.make_env(run, 1, args.seed, threads=1, task_cfg=cfg)
        actor = make_actor(run, args.policy, env, args.seed)
    except CheckpointError as e:
        print(f"dexrl play: {e}", file=sys.stderr)
        return 2
    actor.reset(None)
    obs = env.get_observations()
    if args.viewer:
        import mujoco.viewer

        with mujoco.viewer.launch_passive(env.model, env.sim.get_data(0)) as v:
            while v.is_running():
                t = time.time()
                with torch.inference_mode():
                    obs, _, done, _ = env.step(actor(obs))
                    actor.reset(done)
                v.sync()
                time.sleep(max(0.0, env.control_dt - (time.time() - t)))
        return 0
    frames, value = [], 0.0
    for _ in range(args.steps):
        frames.append(env.render(0, width=args.width, height=args.height, camera=args.camera))
        with torch.inference_mode():
            obs, _, done, extras = env.step(actor(obs))
            actor.reset(done)
        m = extras["final_metrics"] if bool(done[0]) else extras["metrics"]
        value = float(m[metric][0])
    stem = out_dir / "videos" / f"play_{args.policy}_{args.seed}"
    path = write_video(frames, env.control_dt, args.out, stem)
    env.close()
    print(f"dexrl: wrote {path} ({len(frames)} frames; {label} {value:.2f})")
    return 0


def write_video(frames, control_dt: float, out: str | None, default_stem: Path) -> Path:
    """Frames → MP4 when imageio-ffmpeg is installed, else GIF; returns the path written."""
    import importlib.util

    import imageio.v2 as imageio

    ext = ".mp4" if importlib.util.find_spec("imageio_ffmpeg") else ".gif"
    path = Path(out) if out else default_stem.with_suffix(ext)
    path.parent.mkdir(parents=True, exist_ok=True)
    fps = round(1.0 / control_dt)
    try:
        imageio.mimsave(path, frames, fps=fps)
    except Exception as e:  # noqa: BLE001 - no ffmpeg backend: fall back to a GIF
        path = path.with_suffix(".gif")
        print(f"dexrl play: mp4 unavailable ({type(e).__name__}); writing {path}")
        imageio.mimsave(path, frames, duration=1000 / fps)
    return path
