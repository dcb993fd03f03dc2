"""The pen-spinning evaluation protocol and its baselines (docs/tasks/pen-spin.md "Evaluation").

Every row — the scripted finger gaits, the random policy and any trained PPO run — is evaluated
the same way: ``episodes`` episodes for each of 3 evaluation seeds (run side by side, one world
each, on a :class:`dexrl.envs.core.BatchEnv`), metrics averaged per seed, then reported as
mean ± std over the seeds. Metrics: final rotation angle about the pen axis (rad), episode
reward, touch accuracy (share of finger–pen contacts made in the phase that expects them),
episode length, success rate (the task's success: rotation ≥ 2.9 rad forwards with the pen
upright and held, which ends the episode).

A policy is ``policy(obs [N, O], step) -> actions [N, A]`` on the observation group
``policy`` (numpy, float32), ``step`` the control step of the (synchronous) episodes.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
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


@dataclass(frozen=True)
class Gait:
    """An open-loop finger gait: action_i(t) = amplitude_i · sin(2π · frequency · t + phase_i)
    for the task's key actuators (in :data:`dexrl.tasks.pen_spin.KEY_ACTUATORS` order), 0 being
    the grasp."""

    frequency: float
    amplitude: tuple[float, ...]
    phase: tuple[float, ...]


GAITS: dict[str, Gait] = {
    "shadow_hand": Gait(0.5, (0.621, 0.591, 0.527, 0.525, 0.354, 0.187, 0.407),
                        (1.143, 1.353, 4.410, 0.386, 2.954, 3.911, 4.348)),
    "shadow-like": Gait(4.0, (0.512, 0.053, 0.059, 0.194, 0.346, 0.800, 0.300),
                        (0.707, 4.656, 1.953, 5.285, 6.085, 0.391, 4.639)),
}  # fmt: skip
"""Each hand's gait, used by both gait baselines: the one that twirled the pen furthest
forwards in 10 s, with the pen still held, in a small search from the settled grasp (64 random
gaits, one episode each, then rounds of 64 perturbations of the best 8: 3 rounds on
``shadow_hand``, 6 on ``shadow-like``; f ∈ {0.5, 1, 2, 4} Hz, amplitudes in [0, 0.8]).
docs/tasks/pen-spin.md "Evaluation" gives its protocol figures."""


_FINGER_CODES = {"TH": "thumb", "FF": "index", "MF": "middle", "RF": "ring", "LF": "little"}


def _finger(actuator: str) -> str | None:
    for code, finger in _FINGER_CODES.items():
        if code in actuator.split("A_")[-1]:
            return finger
    return None


def _rows(a: np.ndarray, obs: np.ndarray) -> np.ndarray:
    return np.broadcast_to(a, (obs.shape[0], a.shape[-1])).astype(np.float32)


def phased_gait(gait: Gait, actuators, max_steps: int = 1000, num_phases: int = 5,
                dt: float = 0.02) -> Policy:  # fmt: skip
    """A manual, phase-timed script (the paper's "manual script": predefined and rigid): the
    fingers join in in the task's phase order (index, thumb, middle, ring, little), one more
    per phase, each moving its key actuators as ``gait`` does; fingers yet to join hold the
    grasp. (With one finger at a time, as a first version had it, the pen did not turn.)"""
    order = [f for f, _ in task.PHASES]
    owner = np.array([order.index(f) if f else -1 for f in map(_finger, actuators)])
    full = searched_gait(gait, dt)
    phase_len = max(1, max_steps // num_phases)

    def policy(obs: np.ndarray, step: int) -> np.ndarray:
        phase = min(step // phase_len, num_phases - 1)
        return full(obs, step) * ((owner >= 0) & (owner <= phase))

    return policy


def searched_gait(gait: Gait, dt: float = 0.02) -> Policy:
    """The open-loop :class:`Gait` as a policy (control period ``dt``): all key actuators at
    once."""
    amp = np.asarray(gait.amplitude, dtype=np.float64)
    phase = np.asarray(gait.phase, dtype=np.float64)

    def policy(obs: np.ndarray, step: int) -> np.ndarray:
        return _rows(amp * np.sin(2 * np.pi * gait.frequency * step * dt + phase), obs)

    return policy


def random_policy(action_dim: int, seed: int = 0) -> Policy:
    """Uniform random actions in [−1, 1]."""
    rng = np.random.default_rng(seed)
    return lambda obs, step: rng.uniform(-1.0, 1.0, (obs.shape[0], action_dim)).astype(np.float32)


def zero_policy(action_dim: int) -> Policy:
    """The zero action: the hand holds its grasp."""
    return lambda obs, step: np.zeros((obs.shape[0], action_dim), dtype=np.float32)


def baseline(name: str, env, seed: int = 0) -> Policy:
    """A baseline row's policy for ``env`` (a BatchEnv of the task)."""
    t = env.task
    if name in ("scripted gait", "searched gait"):
        key = task.hand_key(t.hand)
        if tuple(t.actuators) != task.KEY_ACTUATORS[key]:
            raise ValueError(
                f"the {name} drives the key actuators {task.KEY_ACTUATORS[key]}, "
                f"this env drives {t.actuators}"
            )
        if name == "searched gait":
            return searched_gait(GAITS[key], dt=t.control_dt)
        return phased_gait(GAITS[key], t.actuators, t.max_episode_steps, t.cfg.num_phases,
                           t.control_dt)  # fmt: skip
    if name == "random":
        return random_policy(t.num_actions, seed)
    if name == "zero":
        return zero_policy(t.num_actions)
    raise KeyError(f"unknown baseline '{name}'; valid: {', '.join(BASELINES)}, zero")


BASELINES = ("scripted gait", "searched gait", "random")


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
    success = np.zeros(n)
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
        success[active] = m["is_success"][active]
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
    eps = []
    for i in range(n):
        ep = {
            "rotation": float(rotation[i]),
            "reward": float(reward[i]),
            "touch_accuracy": float(n_expected[i] / n_contacts[i]) if n_contacts[i] else 0.0,
            "length": int(length[i]),
            "success": float(success[i]),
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
