"""rsl_rl PPO Config → rsl_rl wiring, the pieces dexrl adds around rsl_rl's PPO maths, and the
loop's bookkeeping."""

from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from dexrl import config as config_mod
from dexrl.learners.rsl_ppo import PRESETS, Config, make_ppo, train_cfg

PPOConfig = Config


def preset(name):
    if name not in PRESETS:
        raise KeyError(f"unknown preset '{name}'; valid presets: {', '.join(PRESETS)}")
    return PRESETS[name]


def config_from_dict(d):
    return config_mod.from_dict(Config, d)


def test_every_field_documented():
    import ast
    import inspect

    import dexrl.learners.rsl_ppo as mod

    tree = ast.parse(inspect.getsource(mod))
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Config")
    body = cls.body
    documented = {
        b.target.id
        for b, nxt in zip(body, body[1:])
        if isinstance(b, ast.AnnAssign) and isinstance(nxt, ast.Expr)
    }
    assert documented == {f.name for f in fields(PPOConfig)}


def test_paper_preset_is_spec():
    p = preset("paper")
    assert (p.num_envs, p.num_steps_per_env, p.max_iterations) == (4096, 24, 5000)
    assert (p.rnn_type, p.rnn_hidden_dim, p.actor_hidden_dims) == ("lstm", 1024, (512,))
    assert (p.learning_rate, p.clip_param, p.entropy_coef, p.lam, p.gamma) == (
        3e-4, 0.2, 0.01, 0.95, 0.99,
    )  # fmt: skip
    assert p.activation == "relu"
    with pytest.raises(KeyError, match="valid presets: paper, cpu"):
        preset("gpu")


def test_config_validation_and_roundtrip():
    with pytest.raises(ValueError, match="rnn_type"):
        PPOConfig(rnn_type="rnn")
    with pytest.raises(ValueError, match="num_mini_batches"):
        PPOConfig(num_envs=4, num_mini_batches=8)
    import json
    from dataclasses import asdict

    for p in PRESETS.values():
        assert config_from_dict(json.loads(json.dumps(asdict(p)))) == p


class _FakeEnv:
    """Just what PPO.construct_algorithm reads: observations, num_envs, num_actions."""

    num_envs, num_actions = 6, 3

    def get_observations(self):
        return TensorDict(
            {"policy": torch.randn(6, 5), "critic": torch.randn(6, 9)}, batch_size=[6]
        )


def test_asymmetric_lstm_actor_critic():
    cfg = replace(
        preset("cpu"), num_envs=6, rnn_hidden_dim=12, actor_hidden_dims=(8,),
        critic_hidden_dims=(10,), num_mini_batches=2, num_steps_per_env=4,
    )  # fmt: skip
    tc = train_cfg(cfg)
    assert tc["obs_groups"] == {"actor": ["policy"], "critic": ["critic"]}
    assert tc["actor"]["class_name"] == "RNNModel" and tc["actor"]["rnn_type"] == "lstm"
    alg = make_ppo(_FakeEnv(), cfg)
    assert alg.actor.is_recurrent and not alg.critic.is_recurrent
    assert alg.actor.obs_dim == 5 and alg.critic.obs_dim == 9
    assert alg.actor.rnn.rnn.hidden_size == 12
    crit = make_ppo(_FakeEnv(), replace(cfg, critic_rnn=True))
    assert crit.critic.is_recurrent and crit.critic.obs_dim == 9


def test_timeouts_bootstrap_and_gae():
    """rsl_rl's GAE on dexrl's extras: a truncated step is bootstrapped, a terminal one not."""
    cfg = replace(
        preset("cpu"), num_envs=2, num_steps_per_env=3, rnn_hidden_dim=4,
        actor_hidden_dims=(4,), critic_hidden_dims=(4,), num_mini_batches=1,
        obs_normalization=False,
    )  # fmt: skip

    class Env(_FakeEnv):
        num_envs, num_actions = 2, 3

        def get_observations(self):
            return TensorDict(
                {"policy": torch.zeros(2, 5), "critic": torch.zeros(2, 9)}, batch_size=[2]
            )

    env = Env()
    alg = make_ppo(env, cfg)
    torch.nn.init.zeros_(alg.critic.mlp[-1].weight)
    torch.nn.init.constant_(alg.critic.mlp[-1].bias, 2.0)  # V ≡ 2
    obs = env.get_observations()
    r = torch.tensor([1.0, 1.0])
    dones = [torch.tensor([False, False]), torch.tensor([True, True]), torch.tensor([False, False])]
    touts = [
        torch.tensor([False, False]),
        torch.tensor([True, False]),
        torch.tensor([False, False]),
    ]
    with torch.inference_mode():
        for d, t in zip(dones, touts):
            alg.act(obs)
            alg.process_env_step(obs, r, d, {"time_outs": t})
        alg.compute_returns(obs)
    g, lam, v = cfg.gamma, cfg.lam, 2.0
    ret = alg.storage.returns[:, :, 0]
    # env 0 step 1: truncated → reward bootstrapped: r + γV, then no next-state term
    # env 1 step 1: terminated → r only
    a2 = 1 + g * v - v  # last step bootstraps from the final value
    a1 = np.array([1 + g * v - v, 1 - v])
    a0 = 1 + g * v - v + g * lam * a1
    expected = torch.tensor(np.array([a0 + v, a1 + v, [a2 + v, a2 + v]]), dtype=torch.float32)
    assert torch.allclose(ret, expected, atol=1e-5)


def test_eval_quota_is_unbiased():
    """Each env contributes its first episodes only, so short episodes are not over-counted."""
    from dexrl.eval.reorient import run_episodes, summarise

    class Env:
        num_envs, num_actions = 2, 1

        def __init__(self):
            self.t = 0
            self.task = type("T", (), {"obj_qadr": 0})()
            self.sim = type("S", (), {"qpos": torch.zeros(2, 7, dtype=torch.float64)})()

        def get_observations(self):
            return TensorDict({}, batch_size=[2])

        def step(self, a):
            self.t += 1
            # env 0 ends every step (1-step episodes), env 1 every 5 steps
            done = torch.tensor([True, self.t % 5 == 0])
            ex = {
                "final_metrics": {"consecutive_successes": torch.tensor([0.0, 3.0])},
                "final_episode_length": torch.tensor([1, 5]),
                "end_reason": torch.tensor([1, 2], dtype=torch.int8),
            }
            return TensorDict({}, batch_size=[2]), torch.zeros(2), done, ex

    from dexrl.eval.reorient import ZeroActor

    ep = run_episodes(Env(), ZeroActor(1), 4)
    s = summarise(ep)
    assert s["episodes"] == 4 and s["ended_by_drop"] == 2 and s["ended_by_timeout"] == 2
    assert s["consecutive_successes"] == 1.5 and s["episode_steps"] == 3.0


def test_eval_first_target_angle_per_episode():
    """Each episode is credited with the turn from the cube to its first target as they
    were at its reset (not when it ended, after a success drew another target), and the
    bands count the share of first targets reached."""
    import math

    from dexrl.eval.reorient import ZeroActor, by_first_angle, run_episodes, summarise

    def about_z(angle):
        return torch.tensor([[math.cos(angle / 2), 0.0, 0.0, math.sin(angle / 2)]])

    starts = [0.5, 0.6, 2.5]  # each episode's first target, turned about z from the cube

    class Env:
        num_envs, num_actions = 1, 1

        def __init__(self):
            self.t = 0
            self.task = type("T", (), {"obj_qadr": 0, "target_quat": about_z(starts[0])})()
            qpos = torch.zeros(1, 7, dtype=torch.float64)
            qpos[0, 3] = 1.0  # the cube at the identity
            self.sim = type("S", (), {"qpos": qpos})()

        def get_observations(self):
            return TensorDict({}, batch_size=[1])

        def step(self, a):
            self.t += 1
            done = torch.tensor([self.t % 2 == 0])  # 2-step episodes
            # mid-episode a new target is drawn; a reset draws the next episode's first one
            k = self.t // 2
            self.task.target_quat = about_z(3.0 if not done[0] else starts[min(k, 2)])
            ex = {
                "final_metrics": {"consecutive_successes": torch.tensor([float(self.t < 3)])},
                "final_episode_length": torch.tensor([2]),
                "end_reason": torch.tensor([2], dtype=torch.int8),
            }
            return TensorDict({}, batch_size=[1]), torch.zeros(1), done, ex

    ep = run_episodes(Env(), ZeroActor(1), 3)
    assert ep["first_target_angle"] == pytest.approx(starts, abs=1e-6)
    assert abs(ep["first_target_axis"][:, 2]).tolist() == pytest.approx([1.0] * 3)
    bands = summarise(ep)["first_target_by_angle"]
    assert [b["episodes"] for b in bands] == [2, 0, 1]
    assert bands[0]["reached"] == 0.5 and math.isnan(bands[1]["reached"])
    assert bands[2]["reached"] == 0.0
    assert by_first_angle({"first_target_angle": None}) == []


def test_step_logger_bookkeeping():
    from dexrl.envs.core import EndReason
    from dexrl.learners.logger import StepLogger

    log = StepLogger(2)
    for t in range(4):
        done = torch.tensor([t == 1, t == 3])
        extras = {
            "log": {"reward/x": torch.tensor(1.0)},
            "end_reason": torch.tensor([EndReason.DROP, EndReason.TIMEOUT], dtype=torch.int8),
            "final_episode_length": torch.tensor([2, 4]),
            "final_metrics": {"consecutive_successes": torch.tensor([1.0, 3.0])},
        }
        log.process_env_step(torch.tensor([1.0, 2.0]), done, extras)
    s = log.summary()
    assert s["reward"] == 1.5 and s["reward/x"] == 1.0 and s["episodes_ended"] == 2
    assert s["episode_reward"] == (2.0 + 8.0) / 2 and s["episode_steps"] == 3.0
    assert s["final/consecutive_successes"] == 2.0
    assert s["ended_by_drop"] == 0.5 and s["ended_by_timeout"] == 0.5
    # an iteration where nothing ended repeats the episode figures
    log.process_env_step(torch.zeros(2), torch.tensor([False, False]), extras)
    assert log.summary()["episode_reward"] == 5.0


def test_progress_line_eta_never_negative():
    """A --minutes budget overrun by the last iteration's length prints ETA 0m00s, not a
    negative time; an unknown remaining time prints '?'."""
    from dexrl.learners.rsl_loop import _progress

    row = {"iteration": 3, "env_steps": 8192, "steps_per_s": 70.0, "reward": 0.5}
    assert _progress(row, 10, -163.0, "").endswith("ETA 0m00s")
    assert _progress(row, 10, 125.0, "").endswith("ETA 2m05s")
    assert _progress(row, 10, float("nan"), "").endswith("ETA ?")
