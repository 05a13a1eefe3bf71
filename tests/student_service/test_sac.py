"""SAC: losses on hand-checked batches, the update schedule, Polyak averaging, seeding, checkpoints."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from student_service.sac import SACAgent, SACConfig, SACNetworks, sac_losses  # noqa: E402


def constant_nets(q1=1.0, q2=2.0, v=3.0, v_targ=4.0, mean=0.5, log_std_pre=0.0) -> SACNetworks:
    """Networks whose every weight is 0, so each outputs its last bias: known values everywhere."""
    nets = SACNetworks(2, 1, SACConfig(hidden_sizes=(4,)))
    with torch.no_grad():
        for p in nets.parameters():
            p.zero_()
        nets.q1[-1].bias.fill_(q1)
        nets.q2[-1].bias.fill_(q2)
        nets.v[-1].bias.fill_(v)
        nets.v_targ[-1].bias.fill_(v_targ)
        nets.pi.mean.bias.fill_(mean)
        nets.pi.log_std.bias.fill_(log_std_pre)
    return nets


def batch(rew, done):
    n = len(rew)
    return {"obs": torch.zeros(n, 2), "act": torch.zeros(n, 1), "next_obs": torch.zeros(n, 2),
            "rew": torch.tensor(rew, dtype=torch.float32), "done": torch.tensor(done, dtype=torch.float32)}


def test_losses_on_a_hand_checked_batch():
    nets = constant_nets()
    alpha, gamma = 0.005, 0.99
    losses = sac_losses(nets, batch([1.0, 2.0], [0.0, 1.0]), torch.ones(2, 1), alpha, gamma)

    # critic target r + gamma (1 - d) V_targ(o2): V_targ = 4 everywhere
    assert losses.q_target.tolist() == pytest.approx([1.0 + 0.99 * 4.0, 2.0])
    # policy: log_std = -20 + 0.5 * 22 * (tanh(0) + 1) = -9; u = 0.5 + e^-9 * 1; a = tanh(u)
    log_std = -9.0
    u = 0.5 + math.exp(log_std)
    logp = -0.5 - log_std - 0.5 * math.log(2 * math.pi) - math.log(1.0 - math.tanh(u) ** 2)
    assert losses.logp.tolist() == pytest.approx([logp, logp], rel=1e-5)
    # value target min(Q1, Q2) - alpha logp with Q1 = 1, Q2 = 2
    assert losses.v_target.tolist() == pytest.approx([1.0 - alpha * logp] * 2, rel=1e-5)
    qt = np.array([4.96, 2.0])
    assert losses.q.item() == pytest.approx(0.5 * np.mean((1 - qt) ** 2) + 0.5 * np.mean((2 - qt) ** 2), rel=1e-6)
    assert losses.v.item() == pytest.approx(0.5 * (3.0 - (1.0 - alpha * logp)) ** 2, rel=1e-5)
    assert losses.pi.item() == pytest.approx(alpha * logp - 1.0, rel=1e-5)


def test_value_target_takes_the_smaller_q():
    losses = sac_losses(constant_nets(q1=5.0, q2=-1.0), batch([0.0], [0.0]), torch.zeros(1, 1), 0.0, 0.99)
    assert losses.v_target.tolist() == pytest.approx([-1.0])
    assert losses.pi.item() == pytest.approx(-5.0)  # the policy loss uses Q1 only (Spinning Up 0.1.1)


def test_log_prob_matches_torch_distributions():
    torch.manual_seed(0)
    nets = SACNetworks(3, 2, SACConfig(hidden_sizes=(8, 8)))
    obs, noise = torch.randn(5, 3), torch.randn(5, 2)
    action, logp = nets.pi(obs, noise)
    h = nets.pi.trunk(obs)
    mean = nets.pi.mean(h)
    log_std = -20 + 11 * (torch.tanh(nets.pi.log_std(h)) + 1)
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mean, log_std.exp()), [torch.distributions.TanhTransform()])
    expected = dist.log_prob(action.clamp(-1 + 1e-6, 1 - 1e-6)).sum(-1)
    assert torch.allclose(logp, expected, atol=1e-3)


def test_policy_loss_moves_only_the_policy():
    nets = SACNetworks(2, 1, SACConfig(hidden_sizes=(8,)))
    losses = sac_losses(nets, batch([1.0, 0.0], [0.0, 0.0]), torch.randn(2, 1), 0.005, 0.99)
    losses.pi.backward()
    assert all(p.grad is None for p in [*nets.q1.parameters(), *nets.q2.parameters(), *nets.v.parameters()])
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in nets.pi.parameters())


def small_agent(**overrides) -> SACAgent:
    cfg = SACConfig(**{"hidden_sizes": (16, 16), "batch_size": 8, "buffer_size": 1000, "random_steps": 30,
                       "learning_starts": 20, **overrides})
    return SACAgent(3, 2, -2.0, 2.0, cfg, seed=1, device="cpu")


def feed(agent, n, rng=None):
    rng = rng or np.random.default_rng(0)
    updates = 0
    for _ in range(n):
        obs = rng.normal(size=3).astype(np.float32)
        action = agent.act(obs)
        updates += agent.observe(obs, action, float(rng.normal()), rng.normal(size=3), bool(rng.random() < 0.1), False)
    return updates


def test_schedule_random_warm_up_then_one_update_every_train_every_steps():
    agent = small_agent()
    assert feed(agent, 100) == len(range(20, 101, 10))  # from learning_starts on, every 10 steps
    assert agent.updates == 9 and agent.steps == 100
    actions = np.array([agent.act(np.zeros(3, np.float32)) for _ in range(50)])
    assert np.all(np.abs(actions) <= 2.0)  # tanh squashing, scaled to the action bounds


def test_polyak_averages_the_target_value_network():
    agent = small_agent(learning_starts=1000)
    feed(agent, 40)
    before = [p.clone() for p in agent.nets.v_targ.parameters()]
    agent.update()
    for old, new, main in zip(before, agent.nets.v_targ.parameters(), agent.nets.v.parameters()):
        assert torch.allclose(new, 0.995 * old + 0.005 * main, atol=1e-6)


def test_same_seed_same_agent_and_reset_reinitialises():
    a, b = small_agent(), small_agent()
    feed(a, 60)
    feed(b, 60)
    for pa, pb in zip(a.nets.parameters(), b.nets.parameters()):
        assert torch.equal(pa, pb)
    before = [p.clone() for p in a.nets.pi.parameters()]
    a.reset_parameters()
    assert a.buffer.size == 0 and a.updates == 0 and a.steps == 60
    assert any(not torch.equal(x, y) for x, y in zip(before, a.nets.pi.parameters()))
    assert len(a.value_opt.state) == 0


def test_state_dict_round_trip_continues_identically():
    a = small_agent()
    feed(a, 50)
    b = small_agent()
    b.load_state_dict(a.state_dict())
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    feed(a, 50, rng_a)
    feed(b, 50, rng_b)
    for pa, pb in zip(a.nets.state_dict().values(), b.nets.state_dict().values()):
        assert torch.equal(pa, pb)
    obs = np.ones(3, np.float32)
    assert np.array_equal(a.act(obs), b.act(obs))
    assert np.allclose(a.value(np.ones((2, 3))), b.value(np.ones((2, 3))))
