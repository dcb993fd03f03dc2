"""Does a Visual Dexterity policy stop at its target, and does its student say so in time?

    python bench/visual_done.py RUN [--objects held-out] [--margins 0 0.1 0.2] [--hold 1000000]

Runs the evaluation of ``dexrl eval`` (3 seeds × ``--episodes``, uniform SO(3) targets) and
prints, per setting, the success, the share of episodes within the tolerance of their first
target at some moment, and the control steps they spent within it ("dwell"):

- ``--margins M …`` (a student with ``done_action``): its done output shifted by +M before
  the env reads its sign, so that it says done at a predicted error below 0.4 + M rad. A
  student that passes through its target in a step or two gains nothing from a looser
  threshold; one that stops there can.
- ``--hold K`` (a teacher): the run's ``success_hold_steps`` set to K for the evaluation.
  With a K that is never reached (10⁶) no new target replaces the first, so the dwell is how
  long the policy stays at its target of its own accord.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import torch

from dexrl.eval import play
from dexrl.eval.visual_reorient_cli import evaluate
from dexrl.learners import rsl_ppo
from dexrl.pretrained import eval_task_config, open_target


class _Shifted:
    """An actor whose last output (the done entry) is shifted by ``margin``."""

    def __init__(self, actor, margin: float) -> None:
        self.actor, self.margin = actor, margin

    def reset(self, done) -> None:
        self.actor.reset(done)

    def __call__(self, obs):
        out = self.actor(obs).clone()
        out[:, -1] += self.margin
        return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--objects", default="held-out", choices=("train", "held-out", "all"))
    p.add_argument("--episodes", type=int, default=30, help="episodes per seed")
    p.add_argument("--num-envs", type=int, default=10)
    p.add_argument("--margins", type=float, nargs="*", default=[])
    p.add_argument("--hold", type=int, default=None, help="success_hold_steps for the eval")
    a = p.parse_args(argv)
    if a.hold is not None and a.hold < 1:
        p.error(f"--hold must be >= 1, got {a.hold}")
    torch.set_num_threads(1)
    run, _ = open_target(a.run)
    cfg = replace(eval_task_config(run.cfg.task), objects=a.objects)
    if a.hold is not None:
        cfg = replace(cfg, success_hold_steps=a.hold)
    margins = a.margins or [0.0]
    if any(m != 0 for m in margins) and not cfg.done_action:
        p.error(f"--margins needs a student with done_action; {a.run} has none")
    print(f"bench: {a.run}, {a.objects} objects, 3 seeds × {a.episodes} episodes"
          + (f", success_hold_steps {a.hold}" if a.hold is not None else ""))  # fmt: skip
    print("| done margin | success | within tolerance at some moment | dwell (steps) | "
          "timeouts / 100 | drops / 100 |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for m in margins:
        res = evaluate(
            lambda s: rsl_ppo.make_env(run, a.num_envs, s, threads=1, task_cfg=cfg),
            lambda env, s, m=m: _Shifted(play.make_actor(run, "trained", env, s, None), m),
            episodes=a.episodes,
            progress=False,
        )["all"]
        print(f"| {m:g} | {res['success']:.3f} | {res['reached_any']:.2f} | {res['dwell']:.1f} | "
              f"{res['timeouts_per_100']:.1f} | {res['drops_per_100']:.1f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
