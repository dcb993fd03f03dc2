"""Train each pen-spinning PPO variant from scratch on this CPU and evaluate all the rows.

    python bench/learn_pen_spin.py --baselines-only --episodes 10   # the scripted, searched,
                                                                    # random and zero rows only

The paper trains ≥ 200k steps with n_steps 8192 (``--preset paper``). This CPU benchmark
defaults to ``--preset cpu`` (``dexrl.learners.sb3_ppo.PRESETS`` and
``dexrl.tasks.pen_spin.PRESETS``: n_steps 2048, batch 512, log_std_init −1, VecNormalize, the
task's 1 Hz clock observation) and a fixed budget per variant (``--timesteps``). Rows: the
scripted phase-timed gait, the searched open-loop gait (a reference), the random policy,
PPO (full), PPO (sparse reward), PPO (no touch); each evaluated with the same protocol (3 seeds × ``--episodes``
episodes, deterministic = mean actions). ``--stochastic`` adds the PPO rows again with sampled
actions, labelled as such. See docs/tasks/pen-spin.md "Evaluation".

    python bench/learn_pen_spin.py --timesteps 200000 --hand shadow-like --stochastic
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dexrl import cli
from dexrl.eval import pen_spin as ev
from dexrl.eval import pen_spin_cli
from dexrl.learners import sb3_ppo

TASK = "pen-spin"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--timesteps", type=int, default=200_000)
    p.add_argument("--preset", choices=sorted(sb3_ppo.PRESETS), default="cpu")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="overrides")
    p.add_argument("--hand", default=None, help="default: the task's (shadow_hand if present)")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--root", default="runs/bench_pen_spin")
    p.add_argument("--variants", nargs="+", default=list(sb3_ppo.VARIANTS))
    p.add_argument("--stochastic", action="store_true", help="also rows with sampled actions")
    p.add_argument(
        "--baselines-only",
        action="store_true",
        help="evaluate the scripted, searched, random and zero rows only (no training)",
    )
    a = p.parse_args()
    from dexrl import registry

    a.hand = a.hand or registry.default_hand(TASK)
    if a.baselines_only:
        t = time.time()
        cfg = ev.EvalConfig(episodes=a.episodes)
        results = {}
        for name in (*ev.BASELINES, "zero"):
            results[name] = ev.evaluate(
                lambda n: registry.make_env(TASK, n, a.hand, preset_name=a.preset, nthread=1),
                lambda env, seed, name=name: ev.baseline(name, env, seed), cfg)  # fmt: skip
        print(f"{a.hand}, task preset {a.preset}: {len(cfg.seeds)} seeds × {a.episodes} "
              f"episodes per row, {time.time() - t:.0f} s")  # fmt: skip
        print(ev.to_markdown(results))
        return 0
    stamp = time.strftime("%Y%m%d-%H%M%S")
    done: list[str] = []
    t0 = time.time()
    for variant in a.variants:
        t = time.time()
        name = f"{stamp}-{variant}"
        sets = [x for kv in a.set for x in ("--set", kv)]
        rc = cli.main(["train", TASK, "--variant", variant, "--timesteps", str(a.timesteps),
                       "--seed", str(a.seed), "--preset", a.preset, "--hand", a.hand, *sets,
                       "--run-dir", a.root, "--name", name, "--quiet"])  # fmt: skip
        if rc != 0:
            return rc
        done.append(str(Path(a.root) / TASK / name))
        dt = time.time() - t
        print(f"trained {variant}: {dt:.0f} s ({a.timesteps / dt:.0f} steps/s) → {done[-1]}",
              flush=True)  # fmt: skip
    t = time.time()
    cfg = ev.EvalConfig(episodes=a.episodes)
    results = pen_spin_cli.evaluate_rows(done, cfg)
    if a.stochastic:
        results.update(pen_spin_cli.evaluate_rows(done, cfg, deterministic=False, baselines=()))
    out = Path(a.root) / TASK / f"{stamp}-table"
    ev.write_tables(results, out)
    print(f"evaluated in {time.time() - t:.0f} s; total {time.time() - t0:.0f} s; tables in {out}")
    print(ev.to_markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
