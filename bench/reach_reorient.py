"""Can exploration reach the cube? Fingertips on the cube under random actions, per hand.

    python bench/reach_reorient.py [--worlds 32] [--steps 150] [--pictures docs/img]

For each hand, two settings of the reorientation task: the paper's (flat reset posture κ = 0.2,
absolute joint targets + EMA, 30 Hz) and the ``cpu`` preset's (grasp posture, relative targets,
20 Hz). Random actions drive every world; from step 20 on, the script counts, per control step,
how many fingertip touch sensors (a sphere around each fingertip) feel the cube. It prints the
share of steps with ≥ 1 and ≥ 2 fingertips on the cube, the drops, and the cube's mean height
and distance from the target position, and writes a picture of the start state of each hand
(``--pictures``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from dexrl import registry
from dexrl.envs.adapters import RslVecEnv


def measure(hand: str, preset: str, worlds: int, steps: int, seed: int = 0) -> dict:
    env = RslVecEnv(registry.make_env("reorient", worlds, hand, registry.preset("reorient", preset),
                                      seed=seed, nthread=1))  # fmt: skip
    g = torch.Generator().manual_seed(seed)
    task = env.task
    counts, drops, height, dist = [], 0, [], []
    for t in range(steps):
        a = torch.rand((worlds, env.num_actions), generator=g) * 2 - 1
        _, _, done, extras = env.step(a)
        drops += int((extras["end_reason"] == 1).sum())
        if t >= 20:
            st = env.state()
            counts.append((st.touch > 1e-3).sum(-1).float())
            height.append(st.obj_pos[:, 2])
            dist.append((st.obj_pos - task.target_pos).norm(dim=-1))
    c = torch.stack(counts)
    out = {
        "hand": hand,
        "preset": preset,
        "tips>=1": float((c >= 1).float().mean()),
        "tips>=2": float((c >= 2).float().mean()),
        "drops": drops,
        "z": float(torch.stack(height).mean()),
        "dist": float(torch.stack(dist).mean()),
        "target": [round(float(x), 4) for x in task.target_pos],
    }
    env.close()
    return out


def picture(hand: str, out_dir: Path) -> Path:
    import imageio.v2 as imageio

    env = RslVecEnv(registry.make_env("reorient", 1, hand, registry.preset("reorient", "cpu"),
                                      seed=1, nthread=1))  # fmt: skip
    for _ in range(10):  # let the cube settle into the grasp
        env.step(torch.zeros((1, env.num_actions)))
    import mujoco

    cam = mujoco.MjvCamera()
    cam.lookat[:] = env.task.target_pos.tolist()
    cam.distance, cam.azimuth, cam.elevation = 0.28, 135.0, -35.0
    with mujoco.Renderer(env.model, height=360, width=480) as renderer:
        renderer.update_scene(env.sim.get_data(0), camera=cam)
        img = renderer.render()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"reorient_start_{hand}.png"
    imageio.imwrite(path, img)
    env.close()
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hands", nargs="+", default=["shadow-like", "bice-like", "svh-like"])
    p.add_argument("--worlds", type=int, default=32)
    p.add_argument("--steps", type=int, default=150)
    p.add_argument("--pictures", default=None, help="folder for start-state pictures")
    a = p.parse_args(argv)
    print("| hand | preset | steps with ≥ 1 fingertip on the cube | ≥ 2 | drops | mean z (m) "
          "| mean distance to target (m) | target (m) |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for hand in a.hands:
        for preset in ("paper", "cpu"):
            r = measure(hand, preset, a.worlds, a.steps)
            print(f"| {hand} | {preset} | {r['tips>=1']:.2f} | {r['tips>=2']:.2f} | {r['drops']} "
                  f"| {r['z']:.3f} | {r['dist']:.3f} | {r['target']} |", flush=True)  # fmt: skip
        if a.pictures:
            print(f"wrote {picture(hand, Path(a.pictures))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
