"""The pen-spinning evaluation protocol and its baselines (SPEC.md §4).

Every row — the scripted finger gait, the random policy and any trained PPO run — is evaluated
the same way: ``episodes`` episodes for each of 3 evaluation seeds, metrics averaged per seed,
then reported as mean ± std over the seeds. Metrics: final rotation angle about the pen axis
(rad), episode reward, touch accuracy (share of finger–pen contacts made in the phase that
expects them), episode length, success rate (rotation > 2.9 rad).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexrl.envs.pen_spin import PenSpinEnv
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
"""(observation, step in episode) → action in [−1, 1]."""


@dataclass(frozen=True)
class EvalConfig:
    """The evaluation protocol (SPEC.md §4)."""

    seeds: tuple[int, ...] = (0, 1, 2)
    """Evaluation seeds; metrics are mean ± std over them (SPEC.md §4: 3 seeds)."""
    episodes: int = 5
    """Episodes per seed."""
    max_steps: int | None = None
    """Cap on episode length (None: the env's own 1000 steps)."""


# ---------------------------------------------------------------------------------------------
# Baselines
# ---------------------------------------------------------------------------------------------

_FINGER_CODES = {"TH": "thumb", "FF": "index", "MF": "middle", "RF": "ring", "LF": "little"}


def _finger(actuator: str) -> str | None:
    for code, finger in _FINGER_CODES.items():
        if code in actuator:
            return finger
    return None


def scripted_gait(actuators: Sequence[str], max_steps: int = 1000, num_phases: int = 5) -> Policy:
    """An open-loop, phase-timed finger gait that rolls the pen towards the wrist.

    The phases follow SPEC.md §4's order (index, thumb, middle, ring, little). In its phase a
    finger sweeps from the zero-action pose to full flexion (its proximal J3 and, for the
    index, the distal J2/J0 too), pushing the pen across the palm, and then stays flexed, so
    that the fingers flexed so far hold the pen while the next one pushes; the thumb
    opposes (THJ5) and flexes (THJ4) onto the pen in its phase. Actions for other joints
    stay 0 (the zero-action pose).

    It was designed against a start state in which the pen had not finished settling (it
    still rolled −1.3 rad under a zero action). From the settled start state (see
    ``PenSpinEnv._settle``) the index's sweep pushes the pen towards the fingertips and the
    gait rolls it *backwards* (≈ −0.9 rad); no choice of flex/extend sign per finger fixes
    that. :func:`wave_gait` is the scripted baseline that does turn the pen forwards.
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
        return a

    return policy


def wave_gait(
    actuators: Sequence[str], frequency: float = 1.0, dt: float = 0.02, direction: int = -1
) -> Policy:
    """An open-loop travelling wave through the fingers: the strongest scripted baseline found.

    Each driven actuator follows ``sin(2π f t + direction · 2π k / 5)``, k its finger's place
    in SPEC.md §4's phase order (index, thumb, middle, ring, little), over the full action
    range. Found by a small search (f ∈ {0.5, 1, 2, 4} Hz, both wave directions, amplitude,
    with or without the thumb) on the settled start state; 1 Hz, direction −1 was the most
    reliable (success on every evaluation episode). The phase-timed :func:`scripted_gait` is
    what the issue asks for; this one is reported next to it so that the PPO rows are
    compared with the best open-loop gait we know, not only with a weak one.
    """
    order = [f for f, _ in task.PHASES]
    k = np.array([order.index(f) if f else 0 for f in map(_finger, actuators)], dtype=np.float64)
    offset = direction * 2 * np.pi * k / len(order)

    def policy(obs: np.ndarray, step: int) -> np.ndarray:
        return np.sin(2 * np.pi * frequency * step * dt + offset).astype(np.float32)

    return policy


def random_policy(action_dim: int, seed: int = 0) -> Policy:
    """Uniform random actions in [−1, 1]."""
    rng = np.random.default_rng(seed)
    return lambda obs, step: rng.uniform(-1.0, 1.0, action_dim).astype(np.float32)


def zero_policy(action_dim: int) -> Policy:
    """The zero action: the hand holds its start pose."""
    return lambda obs, step: np.zeros(action_dim, dtype=np.float32)


def sb3_policy(
    model, deterministic: bool = True, obs_norm: Callable[[np.ndarray], np.ndarray] | None = None
) -> Policy:
    """A Stable-Baselines3 model: its mean action, or (``deterministic=False``) sampled ones.

    ``obs_norm`` scales each observation first (the VecNormalize statistics of a run trained
    with ``normalize``; see :func:`dexrl.runs.pen_spin.load_obs_norm`).
    """
    norm = obs_norm or (lambda obs: obs)
    return lambda obs, step: model.predict(norm(obs), deterministic=deterministic)[0]


# ---------------------------------------------------------------------------------------------
# Protocol
# ---------------------------------------------------------------------------------------------


def run_episode(
    env: PenSpinEnv, policy: Policy, seed: int, max_steps: int | None = None, record: bool = False
) -> dict:
    """One episode → metrics (and, with ``record``, per-step touch [T, 8] and contacts)."""
    obs, info = env.reset(seed=seed)
    total, touches, contacts, phases = 0.0, [], [], []
    steps = 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs, steps))
        steps += 1
        total += reward
        contacts.append(info["contacts"])
        phases.append(info["phase"])
        if record:
            touches.append(list(info["touch"].values()))
        if terminated or truncated or (max_steps is not None and steps >= max_steps):
            break
    out = {
        "rotation": info["rotation"],
        "reward": total,
        "touch_accuracy": task.touch_accuracy(np.array(contacts), np.array(phases)),
        "length": steps,
        "success": float(info["rotation"] > env.cfg.task.success_metric_angle),
    }
    if record:
        out["touch"] = np.array(touches)
        out["contacts"] = np.array(contacts)
        out["phases"] = np.array(phases)
    return out


def evaluate(
    make_env: Callable[[], PenSpinEnv],
    make_policy: Callable[[PenSpinEnv, int], Policy],
    cfg: EvalConfig | None = None,
) -> dict[str, tuple[float, float]]:
    """metric → (mean, std) over the evaluation seeds of the per-seed episode means."""
    cfg = cfg or EvalConfig()
    env = make_env()
    per_seed = {k: [] for k in METRICS}
    try:
        for seed in cfg.seeds:
            policy = make_policy(env, seed)
            eps = [
                run_episode(env, policy, seed * 1000 + e, cfg.max_steps)
                for e in range(cfg.episodes)
            ]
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
