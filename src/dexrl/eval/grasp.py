"""The grasping evaluation protocol (docs/tasks/grasp.md "Evaluation").

A row is a policy ``obs -> (rotation, row, col)``. For each scenario it makes ``trials`` grasp
attempts: scenes are dropped with evaluation seeds (``seed``, ``seed + 1``, ... , never the
training ones, which count from the run's seed), and attempts continue in a scene until it is
empty or truncated, then the next scene is dropped. The success rate is successes / attempts,
which counts every grasp in mixed scenes. Table 1 has one column per scenario and their mean;
the seed's own rows are printed beside ours for comparison.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

Policy = Callable[[dict], tuple[int, int, int]]

TABLE1_SCENARIOS = ("small-sphere", "large-sphere", "cone", "mixed-spheres", "mixed")
"""The seed's Table 1 columns."""
DONE_SCENARIOS = ("small-sphere", "large-sphere", "cone")
"""The scenarios of the issue's bar (their mean)."""
PAPER_ROWS = {
    "seed: its method (three-finger)": (100.0, 100.0, 98.3, 98.8, 61.6),
    "seed: literature three-finger method": (93.8, 100.0, 73.5, 98.1, 57.9),
    "seed: literature two-finger method": (100.0, 0.0, 0.0, 0.0, 0.0),
}
"""The seed's Table 1 (success %, in TABLE1_SCENARIOS order), quoted for comparison."""


@dataclass(frozen=True)
class EvalConfig:
    trials: int = 30
    """Grasp attempts per scenario."""
    seed: int = 10_000
    """First scene seed (training scenes use the run's seed + attempts)."""


def random_policy(threshold: float = 0.01, seed: int = 0) -> Policy:
    """A random wrist angle at a random object cell (the random-grasp baseline)."""
    from dexrl.learners.fcn_q import random_object_action

    rng = np.random.default_rng(seed)
    return lambda obs: random_object_action(obs["depth"], rng, threshold)


def run_trials(env, policy: Policy, trials: int, seed: int) -> dict[str, float]:
    """``trials`` attempts of ``policy`` in ``env`` → success rate, successes and scenes."""
    obs, _ = env.reset(seed=seed)
    scenes, wins = 1, 0
    for i in range(trials):
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        wins += int(reward > 0)
        if (terminated or truncated) and i + 1 < trials:
            obs, _ = env.reset(seed=seed + scenes)
            scenes += 1
    return {"success": wins / trials, "successes": float(wins), "scenes": float(scenes)}


def evaluate(make_env: Callable[[str], object], policies: dict[str, Callable[[object], Policy]],
             scenarios=TABLE1_SCENARIOS, cfg: EvalConfig | None = None,
             log: Callable[[str], None] | None = None) -> dict[str, dict[str, float]]:  # fmt: skip
    """row → scenario → success rate (%), plus ``mean`` and ``bar`` (mean of
    :data:`DONE_SCENARIOS` among those run); ``make_env(scenario)`` builds the env,
    ``policies[row](env)`` the row's policy."""
    cfg = cfg or EvalConfig()
    table: dict[str, dict[str, float]] = {row: {} for row in policies}
    for scenario in scenarios:
        env = make_env(scenario)
        try:
            for row, make_policy in policies.items():
                r = run_trials(env, make_policy(env), cfg.trials, cfg.seed)
                table[row][scenario] = 100.0 * r["success"]
                if log:
                    log(f"{row} / {scenario}: {r['successes']:.0f}/{cfg.trials} "
                        f"({table[row][scenario]:.1f} %) in {r['scenes']:.0f} scenes")  # fmt: skip
        finally:
            env.close()
    for row in table:
        vals = [table[row][s] for s in scenarios]
        table[row]["mean"] = float(np.mean(vals))
        bar = [table[row][s] for s in DONE_SCENARIOS if s in scenarios]
        if bar:
            table[row]["bar"] = float(np.mean(bar))
    return table


def to_markdown(table: dict[str, dict[str, float]], scenarios, with_paper: bool = True) -> str:
    cols = [*scenarios, "mean"]
    lines = ["| row | " + " | ".join(f"{c} (%)" for c in cols) + " |",
             "|---|" + "---|" * len(cols)]  # fmt: skip
    for row, vals in table.items():
        lines.append(
            f"| {row} | " + " | ".join(f"{vals.get(c, float('nan')):.1f}" for c in cols) + " |"
        )
    if with_paper and tuple(scenarios) == TABLE1_SCENARIOS:
        for row, vals in PAPER_ROWS.items():
            lines.append(f"| {row} | " + " | ".join(f"{v:.1f}" for v in vals)
                         + f" | {np.mean(vals):.1f} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def to_csv(table: dict[str, dict[str, float]]) -> str:
    keys = sorted({k for v in table.values() for k in v})
    out = io.StringIO()
    w = csv.writer(out)
    w.writerow(["row", *keys])
    for row, vals in table.items():
        w.writerow([row, *(f"{vals.get(k, float('nan')):.4g}" for k in keys)])
    return out.getvalue()


def epoch_table(rows: list[dict[str, float]], epochs=(1, 10, 20, 30),
                epoch_attempts: int = 100) -> list[tuple[int, float, float, int]]:  # fmt: skip
    """Table 2 from metrics.csv rows: (epoch, mean Huber loss, success rate %, attempts) of the
    attempts in each listed epoch (epoch e = attempts (e−1)·E+1 … e·E) that the run reached."""
    out = []
    for e in epochs:
        lo, hi = (e - 1) * epoch_attempts, e * epoch_attempts
        sel = [r for r in rows if lo < r.get("attempts", 0) <= hi and "loss" in r]
        if sel:
            out.append((e, float(np.mean([r["loss"] for r in sel])),
                        100.0 * float(np.mean([r["success_rate"] for r in sel])),
                        int(max(r["attempts"] for r in sel))))  # fmt: skip
    return out
