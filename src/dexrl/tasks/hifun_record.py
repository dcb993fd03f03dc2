"""Record a HiFun task's reference hand trajectory, the "kinesthetic" demonstration:

    python -m dexrl.tasks.hifun_record trigger-press [--out FILE]

The scripted demonstrator (:func:`dexrl.tasks.hifun.demonstrator`) does the task once, at the
nominal fixture pose, with its own hand (:class:`~dexrl.tasks.hifun.ScriptedSkill`); what is
recorded per skill step is the hand's *measured* joint angles (the pose a person moving the
fingers would record) and, per fingertip, the peak touch force, which gives the force
thresholds F_max of the skill reward (× ``force_margin``). Replaying the measured angles as
targets squeezes less than the scripted command did: that gap is what the residual skill learns.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

import numpy as np

from dexrl.models import hifun_scene as hs
from dexrl.tasks import hifun as hf


def record(task: str, steps: int = 40, force_margin: float = 1.2, seed: int = 0) -> hf.Reference:
    from dexrl.envs.hifun import HiFunEnv

    cfg = hf.HiFunConfig(fixture_noise=(0.0, 0.0))
    cfg = replace(cfg, start_lo=(-0.08, 0.0, 0.08), start_hi=(-0.08, 0.0, 0.08))
    env = HiFunEnv(task, cfg, skill=None, reference=False)
    env.skill = hf.ScriptedSkill(env.model, task)
    env.reset(seed=seed)
    theta, peak = [], np.zeros(len(hs.FINGERTIPS))
    for _ in range(cfg.max_steps):
        a = hf.demonstrator(env)
        _, _, term, trunc, info = env.step(a)
        if env.skill_step > 0:
            theta.append(env.data.qpos[env.hand_qadr].copy())
            peak = np.maximum(peak, env.data.sensordata[env.touch_adr])
        if term or trunc or len(theta) >= steps:
            break
    if not info["success"] and len(theta) < steps:
        raise RuntimeError(f"the scripted demonstration of '{task}' failed; nothing recorded")
    joints = tuple(hf.hand_joint_names(env.model))
    force = np.maximum(force_margin * peak, 0.5)
    return hf.Reference(task, np.array(theta), force, joints)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("task", choices=hs.TASKS)
    p.add_argument("--out", default=None, help="default: the package's reference file")
    p.add_argument("--steps", type=int, default=40)
    a = p.parse_args(argv)
    ref = record(a.task, a.steps)
    out = Path(a.out) if a.out else hf.reference_path(a.task)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(ref.to_json() + "\n")
    print(f"{a.task}: {len(ref.theta)} steps, F_max {np.round(ref.force_max, 2).tolist()} → {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
