"""Metrics bookkeeping of a training loop, on the device: no host synchronisation per step.

The loop calls :meth:`StepLogger.process_env_step` after every env step with the reward, the
done mask and the env's ``extras``; everything is summed into tensors. :meth:`summary` is
called once per iteration: the only host synchronisation, one ``.tolist()``.

Logged per iteration:
- ``reward``: mean reward per env step; every ``reward/<name>`` and ``metrics/<name>`` of
  ``extras["log"]`` (batch means per step, averaged over the iteration);
- over the episodes that ended in the iteration: ``episode_reward``, ``episode_steps``, the final
  value of every task metric (``final/<name>``, e.g. ``final/consecutive_successes``) and the
  share ended by each reason (``ended_by_<reason>``). With no episode ended, the last values
  are repeated.
"""

from __future__ import annotations

import torch

from dexrl.envs.core import END_REASONS


class StepLogger:
    def __init__(self, num_envs: int, device: torch.device | str = "cpu") -> None:
        self.device = torch.device(device)
        self.episode_return = torch.zeros(num_envs, device=self.device)
        self.last: dict[str, float] = {}
        self._clear()

    def _clear(self) -> None:
        z = torch.zeros((), device=self.device)
        self.steps = 0
        self.reward_sum = z.clone()
        self.log_sums: dict[str, torch.Tensor] = {}
        self.ended = z.clone()
        self.ended_return = z.clone()
        self.ended_length = z.clone()
        self.final_sums: dict[str, torch.Tensor] = {}
        self.reason_counts = torch.zeros(len(END_REASONS), device=self.device)

    def process_env_step(self, reward: torch.Tensor, done: torch.Tensor, extras: dict) -> None:
        self.steps += 1
        self.reward_sum += reward.mean()
        for k, v in extras.get("log", {}).items():
            self.log_sums[k] = self.log_sums.get(k, 0.0) + v.float()
        self.episode_return += reward
        d = done.float()
        self.ended += d.sum()
        self.ended_return += (self.episode_return * d).sum()
        if "final_episode_length" in extras:
            self.ended_length += (extras["final_episode_length"].float() * d).sum()
            for k, v in extras["final_metrics"].items():
                self.final_sums[k] = self.final_sums.get(k, 0.0) + (v.float() * d).sum()
        reason = extras["end_reason"].long().clamp(0, len(END_REASONS) - 1)
        self.reason_counts += torch.bincount(reason, weights=d, minlength=len(END_REASONS))
        self.episode_return *= 1.0 - d

    def summary(self) -> dict[str, float]:
        """The iteration's figures (see the module doc string); resets the sums."""
        n = max(self.steps, 1)
        keys = ["reward", *self.log_sums]
        vals = [self.reward_sum / n, *(v / n for v in self.log_sums.values())]
        ended = self.ended.clamp(min=1)
        ep_keys = ["episode_reward", "episode_steps", *(f"final/{k}" for k in self.final_sums)]
        ep_keys += [f"ended_by_{r}" for r in END_REASONS[1:]]
        ep_vals = [self.ended_return / ended, self.ended_length / ended]
        ep_vals += [v / ended for v in self.final_sums.values()]
        ep_vals += list(self.reason_counts[1:] / ended)
        numbers = torch.stack([torch.as_tensor(v, device=self.device).float()
                               for v in vals + ep_vals + [self.ended]]).tolist()  # fmt: skip
        out = dict(zip(keys, numbers[: len(keys)], strict=True))
        if numbers[-1] > 0:
            self.last = dict(zip(ep_keys, numbers[len(keys) : -1], strict=True))
        out.update(self.last)
        out["episodes_ended"] = numbers[-1]
        self._clear()
        return out
