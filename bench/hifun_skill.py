"""The seed's hand-level test (its Table 3): a trained residual hand skill against kinesthetic
replay of the reference trajectory (δθ = 0), ``--trials`` episodes of the hand-skill level
(:class:`dexrl.envs.hifun.HandSkillEnv`: the demonstrator brings the hand to the grip target
and does the arm's part) at each chuck friction factor of ``--tighten`` (``unscrew``; other
tasks ignore it).

    python bench/hifun_skill.py runs/hifun/S1 --trials 20 --tighten 1 3 6
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import torch

from dexrl.envs.hifun import HandSkillEnv
from dexrl.learners import rlpd
from dexrl.runs.lifecycle import Run


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("run", help="a skill run (dexrl train hifun --stage skill)")
    p.add_argument("--trials", type=int, default=20)
    p.add_argument("--tighten", type=float, nargs="+", default=[1.0, 3.0, 6.0])
    p.add_argument("--seed", type=int, default=5_000_000)
    a = p.parse_args()
    torch.set_num_threads(1)
    run = Run.open(a.run)
    cfg = run.cfg.learner
    if cfg.stage != "skill":
        raise SystemExit(f"{a.run} is a {cfg.stage} run, not a skill run")
    state = rlpd.skill_state(run)
    t0 = time.time()
    print(f"{cfg.task}: success in {a.trials} hand-level trials per friction factor")
    print("| skill | " + " | ".join(f"chuck friction × {f:g}" for f in a.tighten) + " |")
    print("|---|" + "---|" * len(a.tighten))
    for name in ("kinesthetic replay (δθ = 0)", f"residual SAC skill ({run.name})"):
        cells = []
        for f in a.tighten:
            env = HandSkillEnv(cfg.task, run.cfg.task, replace(cfg.skill_env, tighten=(f, f)))
            skill = rlpd.skill_of(state, cfg.task, env.coord.model)
            zero = np.zeros(env.action_space.shape)
            policy = (lambda obs, zero=zero: zero) if name.startswith("kin") else skill.actor
            wins = 0
            for i in range(a.trials):
                obs, _ = env.reset(seed=a.seed + i)
                while True:
                    obs, _, term, trunc, info = env.step(policy(obs))
                    if term or trunc:
                        break
                wins += bool(info["success"])
            env.close()
            cells.append(f"{wins}/{a.trials}")
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    print(f"{time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
