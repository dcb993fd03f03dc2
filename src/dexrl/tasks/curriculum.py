"""The target curriculum that the reorientation tasks share (reorient, visual-reorient).

Targets are drawn near the object's orientation first and the range widens as they are
reached: a training device, not the protocol (evaluation sets ``target_max_angle`` = π,
uniform SO(3) targets).
"""

from __future__ import annotations

import math

import torch

from dexrl.tasks.rotations import quat_angle, random_quat, turned_quat


class TargetCurriculum:
    """Mixin of a task with per-target clocks and SO(3) targets. The task sets
    ``target_max_angle``, ``steps_on_target`` [N], ``target_quat`` [N, 4], ``prev_angle`` [N],
    ``num_envs`` and ``device``; its ``cfg``
    has ``success_tolerance``, ``steps_per_target``, ``curriculum_step``,
    ``curriculum_threshold`` and optionally ``curriculum_window`` and ``target_sampling``
    ("upper-half" or "keep-easy"); its metrics have ``targets_reached`` and ``targets_failed``."""

    def sample_targets(self, current: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
        """New targets [n, 4] for objects at orientations ``current`` [n, 4]: uniform on SO(3)
        at ``target_max_angle`` = π, else ``current`` turned about a random axis by
        U(lo, target_max_angle), lo = max(tol + 0.05, θ/2) ("upper-half") or tol + 0.05
        ("keep-easy")."""
        if self.target_max_angle >= math.pi:
            return random_quat(current.shape[0], generator, dtype=torch.float32,
                               device=self.device)  # fmt: skip
        hi = self.target_max_angle
        easiest = self.cfg.success_tolerance + 0.05
        keep_easy = getattr(self.cfg, "target_sampling", "upper-half") == "keep-easy"
        lo = min(hi, easiest if keep_easy else max(easiest, hi / 2))
        return turned_quat(current, lo, hi, generator)

    def remember_angle(self, obj_quat: torch.Tensor, ids: torch.Tensor | None = None) -> None:
        """Store the angle to target of rows ``ids`` (all when None) as the reference of the
        next step's ``progress`` term: at a reset and when a new target is drawn, so that a
        new target never pays (or costs) the jump of the angle."""
        rows = slice(None) if ids is None else ids
        self.prev_angle[rows] = quat_angle(obj_quat, self.target_quat[rows])

    def angle_progress(self, angle: torch.Tensor) -> torch.Tensor:
        """The decrease of the angle to target since the previous step (rad, [N]): the
        ``progress`` reward term, potential-based shaping (Ng et al. 1999, with γ = 1) whose
        signal is the same at every distance from the target, where 1/(|Δθ| + ε) is nearly
        flat beyond 1 rad. Call :meth:`advance_angle` after it."""
        return self.prev_angle - angle

    def advance_angle(self, angle: torch.Tensor, obj_quat: torch.Tensor,
                      hit: torch.Tensor) -> None:  # fmt: skip
        """This step's angle ``angle`` [N] becomes the next step's reference, except in rows
        ``hit`` (long [k]), whose new targets were just drawn: there it is measured again."""
        self.prev_angle = angle.clone()
        if hit.numel():
            self.remember_angle(obj_quat[hit], hit)

    def desynchronise(self, generator: torch.Generator) -> None:
        """Spread the worlds over the per-target clock (training), so that they do not all
        time out together."""
        self.steps_on_target[:] = torch.randint(0, self.cfg.steps_per_target, (self.num_envs,),
                                                generator=generator, device=self.device)  # fmt: skip

    def curriculum(self, stats: dict[str, float],
                   since_reset: int | None = None) -> dict[str, float]:  # fmt: skip
        """Called by the learner once per iteration with the iteration's figures; widens the
        target range when enough targets were reached. Returns what to log: the share of the
        targets that ended (reached, dropped or timed out) that were reached, and the range.

        ``since_reset``: the env steps from the learner's reset of every world (the start or a
        resume) to this iteration's first step. An iteration that starts within
        ``steps_per_target`` of it is logged but not judged: just after the reset every world
        is on a fresh target, so the quick successes of all of them fall in one window, where
        later only the worlds on a fresh target contribute them, and the share read 0.30–0.53
        in those first iterations against ~0.2 after (trials R3, R9, R12, R14 and R15 widened
        on it)."""
        r = stats.get("metrics/targets_reached", 0.0)
        f = stats.get("metrics/targets_failed", 0.0)
        reached = r / (r + f) if r + f > 0 else 0.0
        if since_reset is not None and since_reset < self.cfg.steps_per_target:
            return {"targets_reached": reached, "targets_reached_window": float("nan"),
                    "target_max_angle": self.target_max_angle}  # fmt: skip
        # the criterion: the share over the last curriculum_window iterations at this range
        # (1: this iteration alone), so that the range widens on a trend, not on noise
        window = int(getattr(self.cfg, "curriculum_window", 1))
        hist = getattr(self, "_curriculum_hist", [])
        hist = (hist + [(r, f)])[-window:]
        sr, sf = sum(h[0] for h in hist), sum(h[1] for h in hist)
        judged = sr / (sr + sf) if sr + sf > 0 else 0.0
        step = self.cfg.curriculum_step
        if step > 0 and len(hist) >= window and judged > self.cfg.curriculum_threshold:
            self.target_max_angle = min(math.pi, self.target_max_angle + step)
            hist = []  # the new range is judged on its own iterations
        self._curriculum_hist = hist
        return {"targets_reached": reached, "targets_reached_window": judged,
                "target_max_angle": self.target_max_angle}  # fmt: skip

    def state_dict(self) -> dict:
        """Training state that a checkpoint keeps (the curriculum)."""
        return {"target_max_angle": self.target_max_angle,
                "curriculum_hist": [list(h) for h in getattr(self, "_curriculum_hist", [])]}  # fmt: skip

    def load_state_dict(self, state: dict) -> None:
        self.target_max_angle = float(state.get("target_max_angle", self.target_max_angle))
        self._curriculum_hist = [tuple(h) for h in state.get("curriculum_hist", [])]
