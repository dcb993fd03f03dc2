"""Tests of the SAC / RLPD core (dexrl.learners.rlpd_core): config, buffer, networks, the
multi-head gradient stopping, IAW, learning on a bandit, pre-training and exact resume."""

from __future__ import annotations

import copy
import io
import math

import numpy as np
import pytest
import torch

from dexrl.learners.rlpd_core import (
    EnsembleCritic,
    ReplayBuffer,
    RLPDAgent,
    RLPDConfig,
    sample_mixed,
    subsample_min,
)

torch.set_num_threads(1)

SMALL = dict(hidden_dims=(64, 64), num_critics=2, utd_ratio=2, batch_size=64)
HIFUN_DIMS = {"nav": (0, 1, 2, 3, 4, 5), "mod": (6,)}


def _fill(buf: ReplayBuffer, n: int, rng: np.random.Generator, marker: float | None = None):
    obs = rng.normal(size=(n, buf.obs_dim)).astype(np.float32)
    if marker is not None:
        obs[:, 0] = marker
    act = rng.uniform(-1, 1, (n, buf.act_dim))
    buf.add(obs, act, rng.normal(size=(n, buf.num_heads)), obs + 1, rng.random(n) < 0.1)
    return obs, act


# ----------------------------------------------------------------------------------- config
@pytest.mark.parametrize(
    "kw, field",
    [
        ({"num_critics": 0}, "num_critics"),
        ({"critic_subsample": 3, "num_critics": 2}, "critic_subsample"),
        ({"utd_ratio": 0}, "utd_ratio"),
        ({"batch_size": 1.5}, "batch_size"),
        ({"offline_ratio": 1.5}, "offline_ratio"),
        ({"gamma": 1.0}, "gamma"),
        ({"tau": 0.0}, "tau"),
        ({"actor_lr": -1.0}, "actor_lr"),
        ({"init_temperature": 0.0}, "init_temperature"),
        ({"iaw_temperature": 0.0}, "iaw_temperature"),
        ({"bc_weight": -0.1}, "bc_weight"),
        ({"grad_clip": 0.0}, "grad_clip"),
        ({"intervention_weighting": "awr"}, "intervention_weighting"),
        ({"heads": ()}, "heads"),
        ({"heads": ("a", "a")}, "heads"),
        ({"hidden_dims": (64, 0)}, "hidden_dims"),
        ({"head_action_dims": {"nav": (0,)}}, "head_action_dims"),
        ({"head_action_dims": {"nav": (0,), "mod": ()}}, "head_action_dims"),
        ({"head_action_dims": {"nav": (0, 0), "mod": (1,)}}, "head_action_dims"),
    ],
)
def test_config_errors_name_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        RLPDConfig(**kw)


def test_config_defaults_and_normalisation():
    cfg = RLPDConfig()
    assert (cfg.num_critics, cfg.critic_subsample, cfg.utd_ratio, cfg.offline_ratio) == (
        10, 2, 20, 0.5
    )  # fmt: skip
    cfg = RLPDConfig(hidden_dims=[32], head_action_dims={"nav": [0, 1], "mod": [2]})
    assert cfg.hidden_dims == (32,) and cfg.head_action_dims == {"nav": (0, 1), "mod": (2,)}
    with pytest.raises(ValueError, match="head_action_dims"):  # index checked against A
        RLPDAgent(4, 2, RLPDConfig(head_action_dims={"nav": (0,), "mod": (2,)}))


# ----------------------------------------------------------------------------------- buffer
def test_buffer_add_single_and_batched():
    buf = ReplayBuffer(3, 2, 2, capacity=10)
    buf.add(np.ones(3), np.zeros(2), [1.0, 2.0], np.ones(3) * 2, True, intervened=True)
    assert len(buf) == 1
    buf.add(torch.zeros(4, 3), np.zeros((4, 2)), np.ones((4, 2)), np.zeros((4, 3)), False)
    assert len(buf) == 5 and buf.ptr == 5
    np.testing.assert_array_equal(buf.rewards[0], [1.0, 2.0])
    assert buf.terminal[0] and buf.intervened[0] and not buf.terminal[1:5].any()
    b = buf.sample(8, np.random.default_rng(0))
    assert b["obs"].shape == (8, 3) and b["rewards"].shape == (8, 2)
    assert b["obs"].dtype == torch.float32 and b["terminal"].dtype == torch.float32
    assert b["intervened"].dtype == torch.bool
    with pytest.raises(ValueError, match="rewards"):
        buf.add(np.ones(3), np.zeros(2), [1.0], np.ones(3), False)


def test_buffer_ring_wraps():
    buf = ReplayBuffer(1, 1, 1, capacity=5)
    for i in range(7):
        buf.add([i], [0.0], i, [i], False)
    assert len(buf) == 5 and buf.ptr == 2
    assert sorted(buf.obs[:, 0].tolist()) == [2, 3, 4, 5, 6]
    buf.add(np.arange(12.0)[:, None], np.zeros((12, 1)), np.zeros(12), np.zeros((12, 1)), False)
    assert len(buf) == 5 and sorted(buf.obs[:, 0].tolist()) == [7, 8, 9, 10, 11]


def test_mixed_batch_is_half_offline():
    rng = np.random.default_rng(0)
    online, offline = ReplayBuffer(3, 2, 2, 100), ReplayBuffer(3, 2, 2, 100)
    _fill(online, 50, rng, marker=0.0)
    _fill(offline, 50, rng, marker=1.0)
    b = sample_mixed(online, offline, 64, 0.5, rng)
    from_offline = b["obs"][:, 0] == 1.0
    assert int(from_offline.sum()) == 32
    assert torch.equal(from_offline, b["offline"])
    assert bool(sample_mixed(ReplayBuffer(3, 2, 2, 10), offline, 16, 0.5, rng)["offline"].all())
    assert not bool(sample_mixed(online, None, 16, 0.5, rng)["offline"].any())
    assert not bool(sample_mixed(online, ReplayBuffer(3, 2, 2, 10), 16, 0.5, rng)["offline"].any())


def test_buffer_state_dict_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    buf = ReplayBuffer(3, 2, 2, capacity=40)
    _fill(buf, 55, rng)
    for restored in (ReplayBuffer(3, 2, 2, capacity=40), None):
        if restored is None:
            buf.save(str(tmp_path / "buf.npz"))
            restored = ReplayBuffer.from_file(str(tmp_path / "buf.npz"))
        else:
            restored.load_state_dict(buf.state_dict())
        assert (len(restored), restored.ptr) == (len(buf), buf.ptr)
        a = buf.sample(16, np.random.default_rng(5))
        b = restored.sample(16, np.random.default_rng(5))
        assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(3, 2, 2, capacity=41).load_state_dict(buf.state_dict())


# --------------------------------------------------------------------------------- networks
def test_ensemble_critic_shape_and_diversity():
    torch.manual_seed(0)
    critic = EnsembleCritic(5, 3, (32, 32), num_critics=4, num_heads=2, layer_norm=True)
    q = critic(torch.randn(7, 5), torch.rand(7, 3))
    assert q.shape == (4, 7, 2)
    assert not torch.allclose(q[0], q[1])  # members initialised independently
    assert len(critic.ln_weights) == 2
    assert len(EnsembleCritic(5, 3, (32, 32), 4, 2, layer_norm=False).ln_weights) == 0


def test_critic_layer_norm_makes_hidden_layer_scale_free():
    """With LayerNorm after the first linear layer (biases zeroed), scaling the input leaves Q
    unchanged; without it Q changes."""
    obs, act = torch.randn(6, 5), torch.rand(6, 3)
    for layer_norm in (True, False):
        torch.manual_seed(0)
        critic = EnsembleCritic(5, 3, (32, 32), 3, 2, layer_norm=layer_norm)
        with torch.no_grad():
            critic.biases[0].zero_()
            same = torch.allclose(critic(obs, act), critic(10 * obs, 10 * act), atol=1e-4)
        assert same == layer_norm


def test_target_critic_polyak_update():
    cfg = RLPDConfig(**{**SMALL, "utd_ratio": 1}, tau=0.1)
    agent = RLPDAgent(3, 2, cfg)
    buf = ReplayBuffer(3, 2, 2, 100)
    _fill(buf, 50, np.random.default_rng(0))
    before = [p.detach().clone() for p in agent.target_critic.parameters()]
    agent.update(buf, None, np.random.default_rng(0))
    for old, new, online in zip(
        before, agent.target_critic.parameters(), agent.critic.parameters()
    ):
        torch.testing.assert_close(new, 0.9 * old + 0.1 * online.detach())
        assert not torch.equal(new, online)


def test_subsample_min_uses_distinct_members():
    q = torch.arange(10.0).view(10, 1, 1).expand(10, 3, 2) * torch.tensor([1.0, -1.0])
    g = torch.Generator().manual_seed(0)
    seen = set()
    for _ in range(50):
        m, idx = subsample_min(q, 2, g)
        assert idx.numel() == 2 and idx[0] != idx[1]
        seen.update(idx.tolist())
        torch.testing.assert_close(m, q[idx].min(0).values)
        # the min is per head: head 0 takes the smaller member, head 1 the larger
        assert m[0, 0] == idx.min() and m[0, 1] == -idx.max()
    assert seen == set(range(10))


def test_actor_log_prob_matches_torch_distributions():
    agent = RLPDAgent(4, 3, RLPDConfig(hidden_dims=(16,)))
    obs = torch.randn(6, 4)
    state = agent.generator.get_state()
    a, logp = agent.actor.sample(obs, agent.generator)
    agent.generator.set_state(state)
    mean, log_std = agent.actor(obs)
    u = mean + log_std.exp() * torch.randn(mean.shape, generator=agent.generator)
    ref = torch.distributions.Normal(mean, log_std.exp()).log_prob(u)
    ref = (ref - torch.log(1 - torch.tanh(u) ** 2)).sum(-1)
    torch.testing.assert_close(a, torch.tanh(u))
    torch.testing.assert_close(logp, ref, rtol=1e-4, atol=1e-4)


def test_td_target_keeps_heads_separate():
    cfg = RLPDConfig(**SMALL, heads=("nav", "mod"))
    agent = RLPDAgent(3, 2, cfg)
    buf = ReplayBuffer(3, 2, 2, 100)
    rng = np.random.default_rng(0)
    _fill(buf, 50, rng)
    b = buf.sample(32, rng)
    b["terminal"][:] = 1.0
    torch.testing.assert_close(agent.td_target(b), b["rewards"])  # no bootstrap, per head
    b["terminal"][:] = 0.0
    b["rewards"][:] = 0.0
    t = agent.td_target(b)
    assert t.shape == (32, 2) and not torch.allclose(t[:, 0], t[:, 1])


# ------------------------------------------------------------------------ gradient stopping
def test_head_gradient_stopping():
    """nav's Q gets gradient only through Δx (dims 0–5), mod's only through α (dim 6)."""
    cfg = RLPDConfig(hidden_dims=(32, 32), num_critics=3, head_action_dims=HIFUN_DIMS)
    agent = RLPDAgent(5, 7, cfg)
    obs = torch.randn(8, 5)
    mean = agent.actor(obs)[0].detach().requires_grad_(True)  # pre-tanh mean
    for h, (on, off) in enumerate([(slice(0, 6), slice(6, 7)), (slice(6, 7), slice(0, 6))]):
        action = torch.tanh(mean)
        term = agent.actor_q_terms(obs, action)[:, h].sum()
        (g,) = torch.autograd.grad(term, mean)
        assert torch.all(g[:, off] == 0), f"head {h} leaks gradient into dims {off}"
        assert torch.all(g[:, on].abs().sum(0) > 0), f"head {h} gets no gradient on {on}"
    # the values are those of the un-stopped action: only the gradient paths differ
    action = torch.tanh(mean)
    full = agent.critic(obs, action).mean(0)
    torch.testing.assert_close(agent.actor_q_terms(obs, action), full)
    # without head_action_dims every head gets gradient through every dim
    plain = RLPDAgent(5, 7, RLPDConfig(hidden_dims=(32, 32), num_critics=3))
    a = torch.rand(8, 7, requires_grad=True)
    (g,) = torch.autograd.grad(plain.actor_q_terms(obs, a)[:, 0].sum(), a)
    assert torch.all(g.abs().sum(0) > 0)


# ---------------------------------------------------------------------------------------- IAW
class _KnownQ(torch.nn.Module):
    """A stand-in target ensemble: Q_{i,h}(s, a) = −‖a − 0.3‖² / H − i (member i lower by i)."""

    def __init__(self, e: int, h: int) -> None:
        super().__init__()
        self.e, self.h = e, h

    def forward(self, obs, action):
        q = -((action - 0.3) ** 2).sum(-1) / self.h
        return q.expand(self.e, self.h, -1).permute(0, 2, 1) - torch.arange(self.e).view(-1, 1, 1)


def test_iaw_weights_rank_interventions_by_q():
    agent = RLPDAgent(4, 2, RLPDConfig(**SMALL, iaw_temperature=0.5))
    agent.target_critic = _KnownQ(2, 2)
    obs = torch.randn(1, 4).expand(5, 4)  # one state: the π̄(s) baseline is shared
    dist = torch.tensor([0.0, 0.2, 0.5, 0.8, 1.2])  # distance from the best action 0.3
    actions = 0.3 + dist[:, None] * torch.tensor([1.0, -0.5])
    w = agent.iaw_weights(obs, actions)
    assert torch.all((w > 0) & (w < 1))
    assert torch.all(w[:-1] > w[1:]), w  # higher Q̂ → higher weight
    # standardised: a constant shift of Q̂ (e.g. another state's baseline) changes nothing
    assert abs(float(torch.logit(w).mean())) < 1e-4
    assert agent.iaw_weights(obs[:1], actions[:1]).item() == pytest.approx(0.5)
    uniform = RLPDAgent(4, 2, RLPDConfig(**SMALL, intervention_weighting="uniform"))
    assert torch.equal(uniform.iaw_weights(obs, actions), torch.ones(5))


@pytest.mark.parametrize("weighting", ["iaw", "uniform", "none"])
def test_update_reports_intervention_term(weighting):
    rng = np.random.default_rng(0)
    cfg = RLPDConfig(**SMALL, intervention_weighting=weighting, bc_weight=1.0)
    agent = RLPDAgent(3, 2, cfg)
    online, offline = ReplayBuffer(3, 2, 2, 100), ReplayBuffer(3, 2, 2, 100)
    _fill(online, 40, rng)
    obs, act = _fill(offline, 40, rng)
    offline.add(obs, act, np.zeros((40, 2)), obs, False, intervened=True)
    stats = agent.update(online, offline, rng)
    assert all(math.isfinite(v) for v in stats.values())
    assert stats["offline_frac"] == 0.5 and stats["bc_loss"] > 0
    assert {"critic_loss", "actor_loss", "temperature", "entropy", "q_nav", "q_mod"} <= set(stats)
    assert ("iaw_weight_mean" in stats) == (weighting != "none")
    if weighting == "uniform":
        assert stats["iaw_weight_mean"] == 1.0
    assert agent.num_updates == cfg.utd_ratio


# ------------------------------------------------------------------------------- learning
def _bandit_reward(obs: np.ndarray, act: np.ndarray) -> np.ndarray:
    """r = −‖a − 0.8·obs‖², split: nav on dims 0–1, mod on dim 2."""
    d = (act - 0.8 * obs) ** 2
    return np.stack([-d[:, :2].sum(1), -d[:, 2]], 1)


def _bandit_return(policy) -> float:
    obs = np.random.default_rng(123).uniform(-1, 1, (1000, 3)).astype(np.float32)
    return float(_bandit_reward(obs, policy(obs)).sum(1).mean())


def test_learns_contextual_bandit():
    """A 1-step bandit: 200 online updates must bring the deterministic action's reward above
    −0.1. For scale: a uniform random policy gets ≈ −1.57, the zero action ≈ −0.63 (what an
    entropy-maximising actor that ignores the critic would drift to), the optimum 0."""
    cfg = RLPDConfig(
        **SMALL, actor_lr=1e-3, critic_lr=1e-3, temp_lr=1e-3, init_temperature=0.1,
        head_action_dims={"nav": (0, 1), "mod": (2,)},
    )  # fmt: skip
    agent = RLPDAgent(3, 3, cfg, seed=0)
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(3, 3, 2, 5000)
    obs = rng.uniform(-1, 1, (256, 3)).astype(np.float32)
    act = rng.uniform(-1, 1, (256, 3))
    buf.add(obs, act, _bandit_reward(obs, act), obs, True)
    random_return = _bandit_return(lambda o: rng.uniform(-1, 1, o.shape))
    assert _bandit_return(lambda o: agent.act(o, deterministic=True)) < -0.3  # not yet solved
    for _ in range(200):
        o = rng.uniform(-1, 1, (1, 3)).astype(np.float32)
        a = agent.act(o)
        buf.add(o, a, _bandit_reward(o, a), o, True)
        agent.update(buf, None, rng)
    learned = _bandit_return(lambda o: agent.act(o, deterministic=True))
    assert random_return < -1.3
    assert learned > -0.1, f"learned {learned:.3f}, random {random_return:.3f}"
    # each head has learned its own stream, not the sum
    b = buf.sample(512, rng)
    q = agent.critic(b["obs"], b["action"]).mean(0).detach()
    for h in range(2):
        corr = np.corrcoef(q[:, h].numpy(), b["rewards"][:, h].numpy())[0, 1]
        assert corr > 0.95, f"head {h}: corr {corr:.2f}"


def test_pretrain_behaviour_cloning():
    """SAC + BC on expert data (a = 0.8·obs): 150 offline steps bring the deterministic action
    within 0.05 (mean squared error per row) of the expert's; the untrained actor is at > 0.4."""
    cfg = RLPDConfig(**SMALL, actor_lr=1e-3, critic_lr=1e-3, bc_weight=5.0)
    agent = RLPDAgent(3, 3, cfg, seed=0)
    rng = np.random.default_rng(0)
    offline = ReplayBuffer(3, 3, 2, 2000)
    obs = rng.uniform(-1, 1, (2000, 3)).astype(np.float32)
    act = 0.8 * obs
    offline.add(obs, act, _bandit_reward(obs, act), obs, True)
    test_obs = rng.uniform(-1, 1, (500, 3)).astype(np.float32)

    def err() -> float:
        return float(((agent.act(test_obs, True) - 0.8 * test_obs) ** 2).sum(1).mean())

    assert err() > 0.4
    stats = agent.pretrain(offline, 150, rng)
    assert err() < 0.05 and stats["bc_loss"] < 0.1


def test_bc_on_the_sampled_action_narrows_the_policy():
    """BC on the deterministic action leaves the actor's noise to the entropy bonus; BC on the
    sampled action (``bc_sampled``) also shrinks σ where the data agree."""
    rng = np.random.default_rng(0)
    offline = ReplayBuffer(3, 3, 2, 2000)
    obs = rng.uniform(-1, 1, (2000, 3)).astype(np.float32)
    act = 0.8 * obs
    offline.add(obs, act, _bandit_reward(obs, act), obs, True)
    stds = {}
    for sampled in (False, True):
        cfg = RLPDConfig(**SMALL, actor_lr=1e-3, critic_lr=1e-3, bc_weight=5.0,
                         bc_sampled=sampled, init_temperature=0.05)  # fmt: skip
        agent = RLPDAgent(3, 3, cfg, seed=0)
        agent.pretrain(offline, 150, np.random.default_rng(1))
        with torch.no_grad():
            _, log_std = agent.actor(torch.as_tensor(obs[:256]))
        stds[sampled] = float(log_std.exp().mean())
        assert float(((agent.act(obs[:256], True) - act[:256]) ** 2).sum(1).mean()) < 0.05
    assert stds[True] < 0.5 * stds[False], stds


# --------------------------------------------------------------------------------- resume
def test_state_dict_resumes_exactly():
    cfg = RLPDConfig(**SMALL, bc_weight=0.5, head_action_dims={"nav": (0,), "mod": (1,)})
    rng = np.random.default_rng(0)
    online, offline = ReplayBuffer(3, 2, 2, 200), ReplayBuffer(3, 2, 2, 200)
    _fill(online, 100, rng)
    obs, act = _fill(offline, 100, rng)
    offline.add(obs[:20], act[:20], np.zeros((20, 2)), obs[:20], False, intervened=True)
    agent = RLPDAgent(3, 2, cfg, seed=0)
    for _ in range(3):
        agent.update(online, offline, rng)

    f = io.BytesIO()
    torch.save(agent.state_dict(), f)
    rng_copy = copy.deepcopy(rng)
    o = torch.randn(5, 3)

    expected = (agent.act(o, True), agent.act(o), agent.update(online, offline, rng))
    resumed = RLPDAgent(3, 2, cfg, seed=99)  # different initialisation, overwritten on load
    f.seek(0)
    resumed.load_state_dict(torch.load(f, weights_only=True))
    got = (resumed.act(o, True), resumed.act(o), resumed.update(online, offline, rng_copy))
    assert torch.equal(expected[0], got[0]) and torch.equal(expected[1], got[1])
    assert expected[2] == got[2]
    for p, q in zip(agent.critic.parameters(), resumed.critic.parameters()):
        assert torch.equal(p, q)
    assert resumed.num_updates == agent.num_updates
    with pytest.raises(ValueError, match="heads"):
        RLPDAgent(3, 2, RLPDConfig(**SMALL, heads=("a", "b"))).load_state_dict(agent.state_dict())
