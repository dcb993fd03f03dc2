"""The paper's evaluation protocol for reorientation (docs/tasks/reorient.md "Evaluation").

100 episodes for each of seeds 42, 663, 9049; average consecutive successes, average steps per
episode, episodes ended by drop and by timeout. Episodes run in parallel envs; each env has a
fixed quota of episodes (its first ones count), so short episodes are not over-sampled. The
object's position (palm frame) is recorded along the way for the KDE plots.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch

from dexrl.runs.common import atomic_write_text
from dexrl.tasks.rotations import turn_between

PAPER_SEEDS = (42, 663, 9049)
PAPER_EPISODES = 100
COLUMNS = (
    "consecutive_successes",
    "episode_steps",
    "ended_by_drop",
    "ended_by_timeout",
    "ended_by_finished",
    "ended_by_time_limit",
)


class PolicyActor:
    """An rsl_rl model as an evaluation policy: mean actions (sampled ones with
    ``deterministic=False``), LSTM reset at ends."""

    def __init__(self, model: torch.nn.Module, deterministic: bool = True) -> None:
        self.model, self.deterministic = model.eval(), deterministic

    def reset(self, dones: torch.Tensor | None = None) -> None:
        if dones is None:
            self.model.reset(None)
        else:
            self.model.reset(dones)

    def __call__(self, obs) -> torch.Tensor:
        return self.model(obs, stochastic_output=not self.deterministic)


class RandomActor:
    """Uniform actions in [−1, 1] (a baseline), seeded."""

    def __init__(self, num_actions: int, seed: int = 0) -> None:
        self.num_actions = num_actions
        self.g = torch.Generator().manual_seed(seed)

    def reset(self, dones=None) -> None:
        pass

    def __call__(self, obs) -> torch.Tensor:
        n = obs.batch_size[0]
        return torch.rand((n, self.num_actions), generator=self.g) * 2 - 1


class ZeroActor:
    """All-zero actions: every joint target at mid-range (a baseline)."""

    def __init__(self, num_actions: int) -> None:
        self.num_actions = num_actions

    def reset(self, dones=None) -> None:
        pass

    def __call__(self, obs) -> torch.Tensor:
        return torch.zeros((obs.batch_size[0], self.num_actions))


def run_episodes(env, actor, episodes: int, *, record_every: int = 2) -> dict:
    """Roll ``actor`` in ``env`` until ``episodes`` episodes ended → per-episode arrays.

    Returns ``consecutive_successes`` [E], ``episode_steps`` [E], ``end_reason`` [E] (int,
    see :class:`dexrl.envs.core.EndReason`), ``first_target_angle`` [E] (rad) and
    ``first_target_axis`` [E, 3] (world frame): the shortest turn from the cube at the reset
    to the episode's first target (None where the task has no ``target_quat``), and
    ``positions`` [P, 3] (object, palm frame).
    """
    n = env.num_envs
    quota = torch.full((n,), episodes // n, dtype=torch.long)
    quota[: episodes % n] += 1
    count = torch.zeros(n, dtype=torch.long)
    cs, steps, reason, pos, first_angle, first_axis = [], [], [], [], [], []
    o = env.task.obj_qadr
    actor.reset(None)
    obs = env.get_observations()

    def first_turn():  # from each world's cube to its target, read just after a reset
        return turn_between(env.sim.qpos[:, o + 3 : o + 7].float(), env.task.target_quat.float())

    track = hasattr(env.task, "target_quat")
    start = first_turn() if track else None
    t = 0
    while (count < quota).any():
        active = count < quota
        with torch.inference_mode():
            a = actor(obs)
        if t % record_every == 0:
            pos.append(env.sim.qpos[active, o : o + 3].float().clone())
        obs, _, done, ex = env.step(a)
        t += 1
        ended = (done & active).nonzero().flatten()
        if ended.numel():
            cs.append(ex["final_metrics"]["consecutive_successes"][ended])
            steps.append(ex["final_episode_length"][ended])
            reason.append(ex["end_reason"][ended].long())
            if track:
                first_angle.append(start[0][ended].clone())
                first_axis.append(start[1][ended].clone())
                now = first_turn()  # the next episodes' first targets, drawn at their resets
                start[0][ended], start[1][ended] = now[0][ended], now[1][ended]
            count[ended] += 1
        with torch.inference_mode():
            actor.reset(done)
    return {
        "consecutive_successes": torch.cat(cs).float().numpy(),
        "episode_steps": torch.cat(steps).float().numpy(),
        "end_reason": torch.cat(reason).numpy(),
        "first_target_angle": torch.cat(first_angle).numpy() if first_angle else None,
        "first_target_axis": torch.cat(first_axis).numpy() if first_axis else None,
        "positions": torch.cat(pos).numpy() if pos else np.zeros((0, 3), np.float32),
    }


ANGLE_BANDS = (0.0, math.pi / 3, 2 * math.pi / 3, math.pi)
"""Bands of the first target's angle (rad) in which the protocol's report counts the share
of first targets reached: uniform SO(3) targets fall in them 6 %, 33 % and 61 % of the time."""


def in_band(angle: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``lo`` ≤ angle < ``hi`` (≤ ``hi`` for the last band, which ends at π)."""
    return (angle >= lo) & ((angle < hi) if hi < math.pi else (angle <= hi + 1e-6))


def by_first_angle(ep: dict) -> list[dict]:
    """Per band of :data:`ANGLE_BANDS`: the episodes whose first target lay in it and the
    share of those that reached it (one success or more). Empty without the angles."""
    angle = ep.get("first_target_angle")
    if angle is None:
        return []
    reached = ep["consecutive_successes"] >= 1
    rows = []
    for lo, hi in zip(ANGLE_BANDS[:-1], ANGLE_BANDS[1:], strict=True):
        sel = in_band(angle, lo, hi)
        k = int(sel.sum())
        rows.append({"lo": lo, "hi": hi, "episodes": k,
                     "reached": float(reached[sel].mean()) if k else float("nan")})  # fmt: skip
    return rows


def band_cells(bands: list[dict]) -> str:
    """:func:`by_first_angle`'s rows as the reports print them ("lo–hi rad: share of n; …")."""
    return "; ".join(f"{b['lo']:.2f}–{b['hi']:.2f} rad: {b['reached']:.2f} of {b['episodes']}"
                     for b in bands)  # fmt: skip


def summarise(ep: dict) -> dict:
    """Per-episode arrays → the protocol's averages and counts."""
    r = ep["end_reason"]
    return {
        "episodes": int(len(r)),
        "consecutive_successes": float(np.mean(ep["consecutive_successes"])),
        "episode_steps": float(np.mean(ep["episode_steps"])),
        "ended_by_drop": int((r == 1).sum()),
        "ended_by_timeout": int((r == 2).sum()),
        "ended_by_finished": int((r == 3).sum()),
        "ended_by_time_limit": int((r == 4).sum()),
        "first_target_by_angle": by_first_angle(ep),
    }


def evaluate(
    make_env: Callable[[int], object],
    make_actor: Callable[[object, int], object],
    *,
    seeds=PAPER_SEEDS,
    episodes: int = PAPER_EPISODES,
    progress: bool = True,
) -> dict:
    """The protocol: for each seed, ``episodes`` episodes in ``make_env(seed)``.

    ``make_actor(env, seed)`` gives the policy. Returns ``{"seeds": [row…], "all": row,
    "positions": [P, 3], "target_position": [3]}``.
    """
    rows, allep, positions, target = [], [], [], None
    for s in seeds:
        torch.manual_seed(s)
        env = make_env(int(s))
        target = env.task.target_pos.tolist()
        ep = run_episodes(env, make_actor(env, int(s)), episodes)
        env.close()
        row = {"seed": int(s), **summarise(ep)}
        rows.append(row)
        allep.append(ep)
        positions.append(ep["positions"])
        if progress:
            print(
                f"  seed {s}: {row['episodes']} episodes, consecutive successes "
                f"{row['consecutive_successes']:.2f}, steps {row['episode_steps']:.1f}, "
                f"drop {row['ended_by_drop']}, timeout {row['ended_by_timeout']}",
                flush=True,
            )
    merged = {k: None if allep[0][k] is None else np.concatenate([e[k] for e in allep])
              for k in allep[0] if k != "positions"}  # fmt: skip
    total = {"seed": "all", **summarise(merged)}
    total["consecutive_successes_std"] = float(np.std([r["consecutive_successes"] for r in rows]))
    total["episode_steps_std"] = float(np.std([r["episode_steps"] for r in rows]))
    # the paper's Table 2 counts drops and timeouts per 100 episodes (per seed): the mean
    for k in ("drop", "timeout"):
        per = [100.0 * r[f"ended_by_{k}"] / max(1, r["episodes"]) for r in rows]
        total[f"{k}s_per_100"] = float(np.mean(per))
    return {
        "seeds": rows,
        "all": total,
        "positions": np.concatenate(positions),
        "target_position": target,
    }


def markdown_table(result: dict, title: str = "") -> str:
    head = "| seed | episodes | consecutive successes | steps / episode | drop | timeout |"
    lines = [f"### {title}", ""] if title else []
    lines += [head, "|---|---|---|---|---|---|"]
    for r in [*result["seeds"], result["all"]]:
        lines.append(
            f"| {r['seed']} | {r['episodes']} | {r['consecutive_successes']:.2f} | "
            f"{r['episode_steps']:.1f} | {r['ended_by_drop']} | {r['ended_by_timeout']} |"
        )
    lines.append("")
    a = result["all"]
    if "drops_per_100" in a:
        lines.append(f"Per 100 episodes (mean over seeds): {a['drops_per_100']:.1f} drops, "
                        f"{a['timeouts_per_100']:.1f} timeouts.")  # fmt: skip
    if a.get("first_target_by_angle"):
        lines.append("First target reached, by its angle from the start (all seeds): "
                     + band_cells(a["first_target_by_angle"]) + ".")  # fmt: skip
    return "\n".join(lines) + "\n"


def compare_table(results: dict[str, dict]) -> str:
    """Table 2 style: metrics as rows, one column per labelled result."""
    names = list(results)
    lines = ["| metric | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for key, label in (
        ("consecutive_successes", "avg. consecutive successes"),
        ("episode_steps", "avg. steps per episode"),
        ("drops_per_100", "drop episodes per 100 (mean over seeds)"),
        ("timeouts_per_100", "timeout episodes per 100 (mean over seeds)"),
        ("episodes", "episodes (all seeds)"),
    ):
        cells = []
        for n in names:
            v = results[n]["all"][key]
            cells.append(f"{v:.2f}" if isinstance(v, float) else str(v))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_result(out_dir: Path, name: str, result: dict, title: str = "") -> dict[str, Path]:
    """CSV, Markdown, JSON and positions (``.npz``) of one evaluation under ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    w = csv.DictWriter(
        buf, fieldnames=["seed", "episodes", *COLUMNS, *_STD, *_PER100], extrasaction="ignore"
    )  # the bands are in the JSON and the Markdown
    w.writeheader()
    for r in [*result["seeds"], result["all"]]:
        w.writerow(r)
    paths = {
        "csv": out_dir / f"{name}.csv",
        "md": out_dir / f"{name}.md",
        "json": out_dir / f"{name}.json",
        "positions": out_dir / f"positions_{name}.npz",
    }
    atomic_write_text(paths["csv"], buf.getvalue())
    atomic_write_text(paths["md"], markdown_table(result, title))
    js = {k: v for k, v in result.items() if k != "positions"}
    atomic_write_text(paths["json"], json.dumps(js, indent=2))
    np.savez_compressed(
        paths["positions"],
        positions=result["positions"],
        target_position=np.asarray(result["target_position"]),
    )
    return paths


_STD = ("consecutive_successes_std", "episode_steps_std")
_PER100 = ("drops_per_100", "timeouts_per_100")
