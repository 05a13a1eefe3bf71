"""PPO: GAE and the clipped objective against hand computations, normalisation, truncation, checkpoints."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from student_service.ppo import PPOAgent, PPOConfig, RunningMeanStd, compute_gae, ppo_loss  # noqa: E402


def test_gae_against_a_hand_computation():
    # gamma 0.9, lambda 0.8; the episode ends after step 1, the rollout is cut after step 2
    adv, ret = compute_gae(np.array([1.0, 0.0, 2.0]), np.array([0.5, 0.2, 0.1]), np.array([0, 1, 0]),
                           last_value=0.3, gamma=0.9, lam=0.8)
    a2 = 2.0 + 0.9 * 0.3 - 0.1                 # 2.17, bootstrapped from last_value
    a1 = 0.0 - 0.2                             # terminal: no bootstrap, no carry
    a0 = (1.0 + 0.9 * 0.2 - 0.5) + 0.9 * 0.8 * a1
    assert adv.tolist() == pytest.approx([a0, a1, a2])
    assert ret.tolist() == pytest.approx([a0 + 0.5, a1 + 0.2, a2 + 0.1])


def three_samples(**cfg):
    config = PPOConfig(normalize_advantages=False, **cfg)
    t = lambda *v: torch.tensor(v, dtype=torch.float32)  # noqa: E731
    return dict(logp=torch.log(t(1.5, 0.5, 1.0)), old_logp=t(0.0, 0.0, 0.0), advantages=t(1.0, -1.0, 2.0),
                values=t(1.0, 0.0, 0.5), old_values=t(0.5, 0.5, 0.5), returns=t(2.0, 0.0, 0.0),
                entropy=t(1.0, 2.0, 3.0), cfg=config)


def test_clipped_objective_on_a_three_sample_batch():
    losses = ppo_loss(**three_samples())
    # ratios 1.5, 0.5, 1.0 -> clipped 1.2, 0.8, 1.0; min(r A, clip(r) A) = 1.2, -0.8, 2.0
    assert losses.policy.item() == pytest.approx(-(1.2 - 0.8 + 2.0) / 3)
    # value: unclipped errors 1, 0, 0.25; clipped predictions 0.7, 0.3, 0.5 -> 1.69, 0.09, 0.25
    assert losses.value.item() == pytest.approx(0.5 * (1.69 + 0.09 + 0.25) / 3)
    assert losses.total.item() == pytest.approx(losses.policy.item() + 0.5 * losses.value.item())
    assert losses.clip_fraction.item() == pytest.approx(2 / 3)


def test_entropy_coefficient_value_clipping_and_advantage_normalisation():
    with_entropy = ppo_loss(**three_samples(ent_coef=0.1, clip_value=False))
    assert with_entropy.value.item() == pytest.approx(0.5 * (1.0 + 0.0 + 0.25) / 3)
    assert with_entropy.total.item() == pytest.approx(with_entropy.policy.item() + 0.5 * with_entropy.value.item() - 0.2)
    args = three_samples()
    args["cfg"].normalize_advantages = True
    a = np.array([1.0, -1.0, 2.0])
    a = (a - a.mean()) / (a.std(ddof=1) + 1e-8)
    r, c = np.array([1.5, 0.5, 1.0]), np.array([1.2, 0.8, 1.0])
    assert ppo_loss(**args).policy.item() == pytest.approx(-np.mean(np.minimum(r * a, c * a)), rel=1e-5)


def test_running_mean_std_matches_numpy():
    rng = np.random.default_rng(0)
    data = rng.normal(3.0, 2.0, size=(500, 4))
    rms = RunningMeanStd((4,))
    for chunk in np.array_split(data, 37):
        rms.update(chunk)
    assert np.allclose(rms.mean, data.mean(0), atol=1e-5)
    assert np.allclose(rms.var, data.var(0), rtol=1e-3)


def small_agent(**overrides) -> PPOAgent:
    cfg = PPOConfig(**{"hidden_sizes": (16,), "rollout_steps": 16, "batch_size": 8, "epochs": 2, **overrides})
    return PPOAgent(3, 2, -1.0, 1.0, cfg, seed=3, device="cpu")


def feed(agent, n, rng=None, truncate_every=7):
    rng = rng or np.random.default_rng(0)
    updates = 0
    for i in range(n):
        obs = rng.normal(size=3)
        action = agent.act(obs)
        assert np.all(np.abs(action) <= 1.0)
        updates += agent.observe(obs, action, float(rng.normal()), rng.normal(size=3), False, (i + 1) % truncate_every == 0)
    return updates


def test_updates_every_rollout_and_evaluation_does_not_touch_statistics():
    agent = small_agent()
    assert feed(agent, 40) == 2 and agent.updates == 2 and agent.rollout.ptr == 8
    mean, count = agent.obs_rms.mean.copy(), agent.obs_rms.count
    agent.act_deterministic(np.ones((5, 3)))
    agent.value(np.ones((5, 3)))
    assert np.array_equal(agent.obs_rms.mean, mean) and agent.obs_rms.count == count
    agent.act(np.ones(3))
    assert agent.obs_rms.count == count + 1


def test_truncation_is_bootstrapped_and_termination_is_not():
    agent = small_agent(normalize_reward=False, normalize_obs=False)
    obs, last = np.zeros(3), np.ones(3)
    v_last = float(agent.value(last[None])[0])
    agent.observe(obs, agent.act(obs), 1.0, last, False, True)
    agent.observe(obs, agent.act(obs), 1.0, last, True, False)
    assert agent.rollout.reward[:2].tolist() == pytest.approx([1.0 + 0.99 * v_last, 1.0], rel=1e-5)
    assert agent.rollout.done[:2].tolist() == [1.0, 1.0]


def test_reward_scaling_divides_by_the_return_std_and_resets_at_episode_ends():
    agent = small_agent()
    scaled = [agent._scale_reward(r, d) for r, d in [(1.0, False), (1.0, True), (1.0, False)]]
    assert agent._ret == 1.0  # reset by the episode end, then one reward
    rms = RunningMeanStd(())
    for ret in (1.0, 1.99, 1.0):
        rms.update(np.array([ret]))
    assert scaled[-1] == pytest.approx(min(10.0, 1.0 / math.sqrt(rms.var + 1e-8)))


def test_state_dict_round_trip_continues_identically():
    a = small_agent()
    feed(a, 21)
    b = small_agent()
    b.load_state_dict(a.state_dict())
    feed(a, 30, np.random.default_rng(9))
    feed(b, 30, np.random.default_rng(9))
    for pa, pb in zip(a.net.state_dict().values(), b.net.state_dict().values()):
        assert torch.equal(pa, pb)
    assert np.array_equal(a.obs_rms.var, b.obs_rms.var) and a._ret == b._ret


def test_reset_parameters_forgets_everything_but_the_step_count():
    agent = small_agent()
    feed(agent, 20)
    agent.reset_parameters()
    assert agent.rollout.ptr == 0 and agent.updates == 0 and agent.steps == 20
    assert agent.obs_rms.count == pytest.approx(1e-4) and len(agent.opt.state) == 0
