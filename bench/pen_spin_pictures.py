"""Pictures of the pen-spinning start state (the settled upright grasp) for the docs.

    MUJOCO_GL=egl python bench/pen_spin_pictures.py [--hands shadow_hand shadow-like] [--out docs/img]

Writes ``pen_spin_grasp_<hand>.png``: the reset state of one world, seen by the scene's
``front`` camera (facing the palm) and ``side`` camera, side by side, and prints the pen's
start pose (palm frame) and its tilt from vertical.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hands", nargs="+", default=["shadow_hand", "shadow-like"])
    p.add_argument("--out", default="docs/img")
    a = p.parse_args()
    import imageio.v2 as imageio

    from dexrl import registry
    from dexrl.tasks import pen_spin as task

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    for hand in a.hands:
        env = registry.make_env("pen-spin", 1, hand, nthread=1, init_noise=0.0)
        env.reset()
        t = env.task
        frames = [env.render(0, camera=c) for c in ("front", "side")]
        path = out / f"pen_spin_grasp_{hand}.png"
        imageio.imwrite(path, np.concatenate(frames, 1))
        q = t.start_qpos[t.pen_qadr : t.pen_qadr + 7].float()
        pos = (q[:3] - t.palm_pos) @ t.palm_rot
        tilt = float(task.tilt_of(task.pen_axis(q[None, 3:]))[0])
        print(f"{hand}: pen centre (palm frame) {np.round(pos.numpy(), 4).tolist()} m, "
              f"tilt {np.degrees(tilt):.1f}°  → {path}")  # fmt: skip
        env.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
