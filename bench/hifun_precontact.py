"""Where a HiFun hand skill works: success of the task's reference skill (kinesthetic replay)
activated with the grip site held at offsets from its grip target, on a grid in the fixture's
x–z plane (y = 0), with the arm's part of the task done by the demonstrator after the hand has
closed. The region where it succeeds is the pre-contact region the coordination policy must
reach before it activates the skill (the seed: 2.00 cm).

    python bench/hifun_precontact.py --task trigger-press --step 0.01 --half 2
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from dexrl.envs.hifun import HiFunEnv
from dexrl.models.hifun_scene import TASKS
from dexrl.tasks import hifun as hf


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--task", choices=TASKS, default="trigger-press")
    p.add_argument("--step", type=float, default=0.01, help="grid spacing (m)")
    p.add_argument("--half", type=int, default=2, help="grid points on each side of 0")
    a = p.parse_args()
    t0 = time.time()
    offs = a.step * np.arange(-a.half, a.half + 1)
    print(f"{a.task}: success of the reference skill activated at an offset (m) from the grip "
          f"target; rows x (toward the fixture), columns z (up)")  # fmt: skip
    print("x \\ z  " + " ".join(f"{z:+.3f}" for z in offs))
    wins = 0
    for dx in offs:
        row = []
        for dz in offs:
            off = (float(dx), 0.0, float(dz))
            cfg = replace(hf.HiFunConfig(), fixture_noise=(0.0, 0.0), start_lo=off, start_hi=off)
            env = HiFunEnv(a.task, cfg)
            env.reset(seed=0)
            info = {"success": False}
            for _ in range(cfg.max_steps):
                act = hf.demonstrator(env, hf.DemoConfig(activate_within=1.0))
                _, _, term, trunc, info = env.step(act)
                if term or trunc:
                    break
            env.close()
            row.append("  ok  " if info["success"] else "  --  ")
            wins += bool(info["success"])
        print(f"{dx:+.3f} " + " ".join(row), flush=True)
    print(f"{wins} of {len(offs) ** 2} offsets succeed; {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
