"""Search an open-loop finger gait that twirls the upright pen (the ``GAITS`` of
``dexrl.eval.pen_spin``), and score a gait's robustness to action noise.

    python bench/pen_spin_gait_search.py --hand shadow_hand --rounds 3            # the search
    python bench/pen_spin_gait_search.py --hand shadow_hand --score-only --noise 0 0.05 0.1 0.2

A gait is action_i(t) = a_i · sin(2π f t + φ_i) on the task's 7 key actuators (0 = the grasp).
The search is a plain evolution strategy: ``--population`` random gaits (f ∈ ``--freqs`` Hz,
a_i ∈ [0, ``--max-amp``], φ_i ∈ [0, 2π)), each scored on ``--episodes`` episodes of
``--steps`` control steps, then ``--rounds`` rounds of ``--population`` perturbations of the
best ``--elite`` (f kept, a_i ± 0.1, φ_i ± 0.5 rad). Score of an episode: the rotation reached
(rad, forwards) if the pen is still held, else that rotation − 3; a success (≥ 2.9 rad held
upright) scores 3 + 0.001 · the steps it saved. All gaits of a round run side by side as the
worlds of one batched env (one world per gait and episode), so a round costs one batch of
episodes.

``--noise`` adds Gaussian action noise of that std to every step, with ``--score-only``
scoring the hand's stored gait under each noise level: it measures how much exploration noise
the gait survives (docs/tasks/pen-spin.md "Evaluation").
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch


def rollout(env, amp: np.ndarray, freq: np.ndarray, phase: np.ndarray, steps: int,
            noise: float, seed: int) -> dict[str, np.ndarray]:  # fmt: skip
    """One episode per world of ``env`` (W worlds), world w driven by gait (amp[w], freq[w],
    phase[w]) plus N(0, noise²) action noise; → per world: rotation, held (not dropped by the
    end), success, length."""
    rng = np.random.default_rng(seed)
    env.seed(seed)
    env.reset()
    w = env.num_envs
    dt = env.task.control_dt
    active = np.ones(w, dtype=bool)
    rotation, success = np.zeros(w), np.zeros(w, dtype=bool)
    dropped, length = np.zeros(w, dtype=bool), np.zeros(w, dtype=np.int64)
    for t in range(steps):
        a = amp * np.sin(2 * np.pi * freq[:, None] * t * dt + phase)
        if noise > 0:
            a = a + noise * rng.standard_normal(a.shape)
        _, _, term, trunc, extras = env.step(
            torch.as_tensor(np.clip(a, -1, 1), dtype=torch.float32)
        )
        m = {k: v.cpu().numpy() for k, v in extras["metrics"].items()}
        rotation[active] = m["rotation"][active]
        success[active] = m["is_success"][active] > 0
        dropped[active] = m["dropped"][active] > 0
        length[active] += 1
        active &= ~(term | trunc).cpu().numpy()
        if not active.any():
            break
    return {"rotation": rotation, "held": ~dropped, "success": success, "length": length}


def score(r: dict[str, np.ndarray], steps: int) -> np.ndarray:
    """Per-world score (see the module doc)."""
    s = np.where(r["held"], r["rotation"], r["rotation"] - 3.0)
    return np.where(r["success"], 3.0 + 0.001 * (steps - r["length"]), s)


def evaluate(env, gaits: list[tuple[float, np.ndarray, np.ndarray]], episodes: int, steps: int,
             noise: float, seed: int) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(mean score, success rate) per gait; ``env`` has len(gaits) · episodes worlds."""
    freq = np.repeat([g[0] for g in gaits], episodes)
    amp = np.repeat(np.stack([g[1] for g in gaits]), episodes, 0)
    phase = np.repeat(np.stack([g[2] for g in gaits]), episodes, 0)
    r = rollout(env, amp, freq, phase, steps, noise, seed)
    s = score(r, steps).reshape(len(gaits), episodes)
    return s.mean(1), r["success"].reshape(len(gaits), episodes).mean(1)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--hand", default=None, help="default: the task's (shadow_hand if present)")
    p.add_argument("--population", type=int, default=64)
    p.add_argument("--elite", type=int, default=8)
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--episodes", type=int, default=1, help="episodes per gait")
    p.add_argument("--steps", type=int, default=500, help="control steps per episode (10 s)")
    p.add_argument("--freqs", type=float, nargs="+", default=[0.5, 1.0, 2.0, 4.0])
    p.add_argument("--max-amp", type=float, default=0.8)
    p.add_argument("--noise", type=float, nargs="+", default=[0.0])
    p.add_argument("--score-only", action="store_true", help="score the stored gait only")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    for name in ("population", "elite", "rounds", "episodes", "steps"):
        if getattr(a, name) < 1:
            p.error(f"--{name} must be >= 1, got {getattr(a, name)}")
    if a.elite > a.population or not 0 < a.max_amp <= 1:
        p.error("--elite must be <= --population and --max-amp in (0, 1]")
    from dexrl import registry
    from dexrl.eval import pen_spin as ev

    hand = a.hand or registry.default_hand("pen-spin")
    if a.score_only:
        env = registry.make_env("pen-spin", a.episodes, hand, nthread=1)
        stored = ev.GAITS[ev.task.hand_key(env.task.hand)]
        g = [(stored.frequency, np.array(stored.amplitude), np.array(stored.phase))]
        for noise in a.noise:
            t = time.time()
            s, won = evaluate(env, g, a.episodes, a.steps, noise, a.seed)
            print(f"{hand} stored gait, noise std {noise}: score {s[0]:.2f}, success "
                  f"{won[0]:.2f} over {a.episodes} episodes ({time.time() - t:.0f} s)", flush=True)  # fmt: skip
        return 0
    rng = np.random.default_rng(a.seed)
    env = registry.make_env("pen-spin", a.population * a.episodes, hand, nthread=1)
    dim = env.task.num_actions
    gaits = [(float(rng.choice(a.freqs)), rng.uniform(0, a.max_amp, dim),
              rng.uniform(0, 2 * np.pi, dim)) for _ in range(a.population)]  # fmt: skip
    noise = a.noise[0]
    best: list[tuple[float, float, tuple]] = []
    for rnd in range(a.rounds + 1):
        t = time.time()
        s, won = evaluate(env, gaits, a.episodes, a.steps, noise, a.seed + rnd)
        best = sorted([*best, *zip(s.tolist(), won.tolist(), gaits, strict=True)],
                      key=lambda x: -x[0])[: a.elite]  # fmt: skip
        top = best[0]
        print(f"round {rnd}: best score {top[0]:.2f} (success {top[1]:.2f}), round mean "
              f"{s.mean():.2f}, {time.time() - t:.0f} s", flush=True)  # fmt: skip
        parents = [b[2] for b in best]
        gaits = []
        for i in range(a.population):
            f, amp, ph = parents[i % len(parents)]
            gaits.append((f, np.clip(amp + rng.uniform(-0.1, 0.1, dim), 0, a.max_amp),
                          np.mod(ph + rng.uniform(-0.5, 0.5, dim), 2 * np.pi)))  # fmt: skip
    f, amp, ph = best[0][2]
    print(f"best gait of {hand} (score {best[0][0]:.2f}, success {best[0][1]:.2f}):")
    print(
        f"    Gait({f}, {tuple(np.round(amp, 3).tolist())},\n         "
        f"{tuple(np.round(ph, 3).tolist())})"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
