"""The pen-spinning evaluation protocol and its baselines (docs/tasks/pen-spin.md "Evaluation").

Every row — the scripted finger gaits, the random policy and any trained PPO run — is evaluated
the same way: ``episodes`` episodes for each of 3 evaluation seeds (run side by side, one world
each, on a :class:`dexrl.envs.core.BatchEnv`), metrics averaged per seed, then reported as
mean ± std over the seeds. Metrics: final rotation angle about the pen axis (rad), episode
reward, touch accuracy (share of finger–pen contacts made in the phase that expects them),
episode length, success rate (rotation > 2.9 rad).

A policy is ``policy(obs [N, O], step) -> actions [N, A]`` on the observation group
``policy`` (numpy, float32), ``step`` the control step of the (synchronous) episodes.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from dexrl.tasks import pen_spin as task

METRICS = ("rotation", "reward", "touch_accuracy", "length", "success")
METRIC_LABELS = {
    "rotation": "final rotation (rad)",
    "reward": "episode reward",
    "touch_accuracy": "touch accuracy",
    "length": "episode length",
    "success": "success rate",
}
Policy = Callable[[np.ndarray, int], np.ndarray]
"""(observations [N, O], step in episode) → actions [N, A] in [−1, 1]."""


@dataclass(frozen=True)
class EvalConfig:
    """The evaluation protocol (docs/tasks/pen-spin.md)."""

    seeds: tuple[int, ...] = (0, 1, 2)
    """Evaluation seeds; metrics are mean ± std over them (3 seeds)."""
    episodes: int = 5
    """Episodes per seed."""
    max_steps: int | None = None
    """Cap on episode length (None: the task's own 1000 steps)."""


# ---------------------------------------------------------------------------------------------
# Baselines
# ---------------------------------------------------------------------------------------------

_FINGER_CODES = {"TH": "thumb", "FF": "index", "MF": "middle", "RF": "ring", "LF": "little"}


def _finger(actuator: str) -> str | None:
    for code, finger in _FINGER_CODES.items():
        if code in actuator:
            return finger
    return None


def _rows(a: np.ndarray, obs: np.ndarray) -> np.ndarray:
    return np.broadcast_to(a, (obs.shape[0], a.shape[-1])).astype(np.float32)


def scripted_gait(actuators: Sequence[str], max_steps: int = 1000, num_phases: int = 5) -> Policy:
    """An open-loop, phase-timed finger gait that rolls the pen towards the wrist.

    The phases follow the task's order (index, thumb, middle, ring, little). In its phase a
    finger sweeps from the zero-action pose to full flexion (its proximal J3 and, for the
    index, the distal J2/J0 too) and then stays flexed, so that the fingers flexed so far
    hold the pen while the next one pushes; the thumb opposes (THJ5) and flexes (THJ4) onto
    the pen in its phase. Actions for other joints stay 0 (the zero-action pose).

    From the settled start state the index's sweep pushes the pen towards the fingertips and
    the gait rolls it *backwards* (≈ −0.9 rad); :func:`wave_gait` is the scripted baseline
    that turns the pen forwards.
    """
    order = [f for f, _ in task.PHASES]
    fingers = [_finger(a) for a in actuators]
    phase_len = max_steps // num_phases

    def policy(obs: np.ndarray, step: int) -> np.ndarray:
        phase = min(step // phase_len, num_phases - 1)
        into = (step - phase * phase_len) / phase_len  # 0 → 1 through the phase
        a = np.zeros(len(actuators), dtype=np.float32)
        for i, f in enumerate(fingers):
            if f is None:
                continue
            p = order.index(f)
            if p < phase:
                a[i] = 1.0
            elif p == phase:
                a[i] = min(1.0, 2.0 * into)  # sweep in the first half of the phase, then hold
        return _rows(a, obs)

    return policy


def wave_gait(
    actuators: Sequence[str], frequency: float = 1.0, dt: float = 0.02, direction: int = -1
) -> Policy:
    """An open-loop travelling wave through the fingers: the strongest scripted baseline found.

    Each driven actuator follows ``sin(2π f t + direction · 2π k / 5)``, k its finger's place
    in the phase order (index, thumb, middle, ring, little), over the full action range. Found
    by a small search (f ∈ {0.5, 1, 2, 4} Hz, both directions, amplitude, with or without the
    thumb) on the settled start state; 1 Hz, direction −1 was the most reliable. Reported next
    to the phase-timed :func:`scripted_gait` so that the PPO rows are compared with the best
    open-loop gait known.
    """
    order = [f for f, _ in task.PHASES]
    k = np.array([order.index(f) if f else 0 for f in map(_finger, actuators)], dtype=np.float64)
    offset = direction * 2 * np.pi * k / len(order)

    def policy(obs: np.ndarray, step: int) -> np.ndarray:
        return _rows(np.sin(2 * np.pi * frequency * step * dt + offset), obs)

    return policy


def random_policy(action_dim: int, seed: int = 0) -> Policy:
    """Uniform random actions in [−1, 1]."""
    rng = np.random.default_rng(seed)
    return lambda obs, step: rng.uniform(-1.0, 1.0, (obs.shape[0], action_dim)).astype(np.float32)


def zero_policy(action_dim: int) -> Policy:
    """The zero action: the hand holds its start pose."""
    return lambda obs, step: np.zeros((obs.shape[0], action_dim), dtype=np.float32)


def baseline(name: str, env, seed: int = 0) -> Policy:
    """A baseline row's policy for ``env`` (a BatchEnv of the task)."""
    t = env.task
    if name == "scripted gait":
        return scripted_gait(t.actuators, t.max_episode_steps, t.cfg.num_phases)
    if name == "scripted wave gait":
        return wave_gait(t.actuators, dt=t.control_dt)
    if name == "random":
        return random_policy(t.num_actions, seed)
    if name == "zero":
        return zero_policy(t.num_actions)
    raise KeyError(
        f"unknown baseline '{name}'; valid: scripted gait, scripted wave gait, random, zero"
    )


BASELINES = ("scripted gait", "scripted wave gait", "random")


# ---------------------------------------------------------------------------------------------
# Protocol
# ---------------------------------------------------------------------------------------------


def run_episodes(env, policy: Policy, seed: int | None = None, max_steps: int | None = None,
                 record: bool = False) -> list[dict]:  # fmt: skip
    """One episode in every world of ``env`` (a BatchEnv), from a reset with ``seed``.

    → per world: rotation, reward, touch_accuracy, length, success (and, with ``record``,
    per-step ``touch`` [T, 8], ``contacts`` [T, 5, 3] and ``phases`` [T]). A world that ends
    keeps running (autoreset) but no longer counts.
    """
    if seed is not None:
        env.seed(seed)
    obs = env.reset()["policy"]
    n = env.num_envs
    active = np.ones(n, dtype=bool)
    reward, length = np.zeros(n), np.zeros(n, dtype=np.int64)
    rotation, n_contacts, n_expected = np.zeros(n), np.zeros(n), np.zeros(n)
    touch, contacts, phases = [], [], []
    step = 0
    while active.any() and (max_steps is None or step < max_steps):
        actions = policy(obs.detach().cpu().numpy(), step)
        out, rew, terminated, truncated, extras = env.step(torch.as_tensor(actions))
        obs = out["policy"]
        m = {k: v.detach().cpu().numpy() for k, v in extras["metrics"].items()}
        reward[active] += rew.detach().cpu().numpy()[active]
        length[active] += 1
        rotation[active] = m["rotation"][active]
        n_contacts[active] += m["num_contacts"][active]
        n_expected[active] += m["num_expected_contacts"][active]
        if record:
            st = env.task.last_state
            touch.append(st.touch.cpu().numpy())
            contacts.append(st.contacts.cpu().numpy())
            phases.append(env.task.last_phase.cpu().numpy())
            # rows that ended: their later (next-episode) steps are cut off below
        active &= ~(terminated | truncated).cpu().numpy()
        step += 1
    angle = env.task.cfg.success_metric_angle
    eps = []
    for i in range(n):
        ep = {
            "rotation": float(rotation[i]),
            "reward": float(reward[i]),
            "touch_accuracy": float(n_expected[i] / n_contacts[i]) if n_contacts[i] else 0.0,
            "length": int(length[i]),
            "success": float(rotation[i] > angle),
        }
        if record:
            t = int(length[i])
            ep["touch"] = np.array([x[i] for x in touch[:t]])
            ep["contacts"] = np.array([x[i] for x in contacts[:t]])
            ep["phases"] = np.array([x[i] for x in phases[:t]])
        eps.append(ep)
    return eps


def run_episode(env, policy: Policy, seed: int | None = None, max_steps: int | None = None,
                record: bool = False) -> dict:  # fmt: skip
    """The episode of world 0 (see :func:`run_episodes`)."""
    return run_episodes(env, policy, seed, max_steps, record)[0]


def evaluate(make_env: Callable[[int], object], make_policy: Callable[[object, int], Policy],
             cfg: EvalConfig | None = None) -> dict[str, tuple[float, float]]:  # fmt: skip
    """metric → (mean, std) over the evaluation seeds of the per-seed episode means.

    ``make_env(n)`` builds a BatchEnv of n worlds (one per episode of a seed);
    ``make_policy(env, seed)`` the row's policy for a seed.
    """
    cfg = cfg or EvalConfig()
    env = make_env(cfg.episodes)
    per_seed: dict[str, list[float]] = {k: [] for k in METRICS}
    try:
        for seed in cfg.seeds:
            eps = run_episodes(env, make_policy(env, seed), seed, cfg.max_steps)
            for k in METRICS:
                per_seed[k].append(float(np.mean([ep[k] for ep in eps])))
    finally:
        env.close()
    return {k: (float(np.mean(v)), float(np.std(v))) for k, v in per_seed.items()}


def table_rows(results: dict[str, dict[str, tuple[float, float]]]) -> list[dict[str, str]]:
    rows = []
    for name, res in results.items():
        row = {"row": name}
        for k in METRICS:
            row[f"{k}_mean"] = f"{res[k][0]:.4g}"
            row[f"{k}_std"] = f"{res[k][1]:.4g}"
        rows.append(row)
    return rows


def to_csv(results: dict[str, dict[str, tuple[float, float]]]) -> str:
    rows = table_rows(results)
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=list(rows[0]) if rows else ["row"])
    w.writeheader()
    w.writerows(rows)
    return out.getvalue()


def to_markdown(results: dict[str, dict[str, tuple[float, float]]]) -> str:
    head = "| row | " + " | ".join(METRIC_LABELS[k] for k in METRICS) + " |"
    sep = "|---|" + "---|" * len(METRICS)
    lines = [head, sep]
    for name, res in results.items():
        cells = [f"{res[k][0]:.3g} ± {res[k][1]:.2g}" for k in METRICS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_tables(results: dict, out_dir: str | Path, stem: str = "eval") -> tuple[Path, Path]:
    from dexrl.runs.common import atomic_write_text

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c, m = out / f"{stem}.csv", out / f"{stem}.md"
    atomic_write_text(c, to_csv(results))
    atomic_write_text(m, to_markdown(results))
    return c, m
