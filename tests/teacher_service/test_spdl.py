"""SPDL: Gaussian KL and densities against closed forms, the conjugate-gradient step, the KL-bounded
natural-gradient update, alpha, step counting from records or lengths, value requests and their
fallback, the truncated target, reproducibility and exact state round trips."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from torch.distributions import MultivariateNormal, kl_divergence  # noqa: E402

from protocol.messages import CreateSpec, EpisodeReport  # noqa: E402
from teacher_service.curriculum import Curriculum  # noqa: E402
from teacher_service.state import pack_state, state_digest, unpack_state  # noqa: E402
from teacher_service.teachers import HyperparameterError  # noqa: E402
from teacher_service.teachers.spdl import (SPDL, conjugate_gradient, gaussian_kl, gaussian_log_density,  # noqa: E402
                                           kl_to_target, spdl_step)
from teacher_service.testing import build_teacher, drive  # noqa: E402

FAST = {"n_offset": 1000, "n_step": 1000, "train_lag": 0, "value_wait": 0}


def build(level="high", seed=7, **hp) -> SPDL:
    return build_teacher("spdl", level=level, seed=seed, **{**FAST, **hp})


def lower_triangular(rng, d):
    m = np.tril(rng.standard_normal((d, d)))
    np.fill_diagonal(m, np.abs(np.diag(m)) + 0.5)
    return m


def t64(x):
    return torch.as_tensor(np.asarray(x, dtype=np.float64))


def test_defaults_are_table_2_values_and_it_runs_at_every_level():
    hp = SPDL.validate_hyperparameters({})
    assert {k: hp[k] for k in ("n_offset", "n_step", "k_alpha", "zeta", "epsilon")} == \
        {"n_offset": 200_000, "n_step": 100_000, "k_alpha": 0, "zeta": 0.05, "epsilon": 0.8}
    assert (hp["discount"], hp["truncated_target"], hp["value_wait"], hp["train_lag"]) == (0.99, False, 10, 10)
    for level in ("none", "low", "high"):
        assert build(level=level).describe()["mean"]


@pytest.mark.parametrize("bad", [{"n_step": 0}, {"epsilon": 0.0}, {"zeta": -1.0}, {"discount": 1.5},
                                 {"truncated_target": 1}, {"k_alpha": 0.5}, {"sigma_lb": 0.1}])
def test_invalid_hyperparameters_are_rejected(bad):
    with pytest.raises(HyperparameterError):
        build(**bad)


# --- Gaussian pieces and the solver ------------------------------------------------------------


@pytest.mark.parametrize("d", [1, 2, 4])
def test_kl_and_log_density_match_closed_forms(d):
    rng = np.random.default_rng(d)
    m0, m1 = rng.standard_normal(d), rng.standard_normal(d)
    l0, l1 = lower_triangular(rng, d), lower_triangular(rng, d)
    p, q = MultivariateNormal(t64(m0), scale_tril=t64(l0)), MultivariateNormal(t64(m1), scale_tril=t64(l1))
    kl = float(gaussian_kl(t64(m0), t64(l0), t64(m1), t64(l1)))
    assert kl == pytest.approx(float(kl_divergence(p, q)), rel=1e-10)
    s0, s1 = l0 @ l0.T, l1 @ l1.T  # the textbook formula, with explicit inverses
    inv = np.linalg.inv(s1)
    log_det_ratio = np.log(np.linalg.det(s1) / np.linalg.det(s0))
    textbook = 0.5 * (np.trace(inv @ s0) + (m1 - m0) @ inv @ (m1 - m0) - d + log_det_ratio)
    assert kl == pytest.approx(textbook, rel=1e-9)
    assert float(gaussian_kl(t64(m0), t64(l0), t64(m0), t64(l0))) == pytest.approx(0.0, abs=1e-12)
    x = rng.standard_normal((7, d))
    torch.testing.assert_close(gaussian_log_density(t64(x), t64(m0), t64(l0)), p.log_prob(t64(x)))
    assert kl_to_target(m0, l0, m1, np.ones(d)) == pytest.approx(
        float(kl_divergence(p, MultivariateNormal(t64(m1), scale_tril=torch.eye(d, dtype=torch.float64)))), rel=1e-10)


def test_conjugate_gradient_solves_a_small_linear_system():
    rng = np.random.default_rng(0)
    m = rng.standard_normal((6, 6))
    a = t64(m @ m.T + 6 * np.eye(6))
    b = t64(rng.standard_normal(6))
    x = conjugate_gradient(lambda v: a @ v, b, iters=10, tol=1e-30)
    np.testing.assert_allclose(x.numpy(), np.linalg.solve(a.numpy(), b.numpy()), rtol=1e-8, atol=1e-10)


def step(values_fn, mean=(0.0, 0.0), std=(1.0, 1.0), n=400, zeta=0.0, perf=0.0, epsilon=0.5, seed=0,
         truncation=None):
    rng = np.random.default_rng(seed)
    mean, chol = np.array(mean), np.diag(std)
    contexts = mean + rng.standard_normal((n, 2)) @ chol.T
    log_q = gaussian_log_density(t64(contexts), t64(mean), t64(chol)).numpy()
    return spdl_step(mean, chol, np.array([3.0, 3.0]), np.array([1.0, 1.0]), contexts, log_q,
                     values_fn(contexts), perf, zeta, epsilon, truncation, seed)


def test_the_step_moves_toward_higher_values_within_the_trust_region():
    result = step(lambda c: c[:, 0], epsilon=0.5)  # value grows with the first coordinate
    assert result["accepted"] and result["objective_after"] > result["objective_before"]
    assert result["kl_step"] <= 0.5 + 1e-9 and result["kl_step"] > 0.1  # a full natural-gradient step
    assert result["mean"][0] > 0.3 and abs(result["mean"][1]) < 0.2
    old = (t64([0.0, 0.0]), torch.eye(2, dtype=torch.float64))
    assert float(gaussian_kl(*old, t64(result["mean"]), t64(result["chol"]))) == pytest.approx(result["kl_step"])


def test_alpha_is_zeta_times_performance_over_the_kl_and_pulls_toward_the_target():
    result = step(lambda c: np.full(len(c), 10.0), zeta=0.5, perf=10.0)
    kl_before = kl_to_target(np.zeros(2), np.eye(2), np.array([3.0, 3.0]), np.ones(2))
    assert result["alpha"] == pytest.approx(0.5 * 10.0 / kl_before)
    assert result["kl_target"] < result["kl_target_before"] == pytest.approx(kl_before)
    assert step(lambda c: np.full(len(c), 10.0), zeta=0.5, perf=-3.0)["alpha"] == 0.0  # max(perf, 0)


def test_a_step_that_cannot_improve_keeps_the_distribution():
    result = step(lambda c: np.zeros(len(c)))  # zero gradient
    assert not result["accepted"] and np.array_equal(result["mean"], [0.0, 0.0])


# --- the teacher: schedule, returns, values ----------------------------------------------------


def records(task_id, rewards, obs=(0.5, -0.5)):
    return [{"task_id": task_id, "reward": r, "done": k == len(rewards) - 1,
             "obs": list(obs) if k == 0 else None} for k, r in enumerate(rewards)]


def test_steps_come_from_records_or_lengths_whichever_counts_more():
    teacher = build(n_offset=10**9)
    teacher.step_update(records(0, [1.0] * 30))
    teacher.observe_episode(0, 20)
    teacher.episodic_update(teacher.sample_task(), 1.0, False)
    assert (teacher.steps, teacher.record_steps, teacher.length_steps) == (30, 30, 20)
    teacher.observe_episode(1, 50)  # no records for this one
    teacher.episodic_update(teacher.sample_task(), 1.0, False)
    assert teacher.steps == 70


def test_returns_are_discounted_from_records_when_an_episode_has_them():
    teacher = build(n_offset=10**9, discount=0.5)
    task = teacher.sample_task()
    teacher.step_update(records(4, [1.0, 2.0, 4.0]))
    teacher.observe_episode(4, 3)
    teacher.episodic_update(task, 7.0, False)
    other = teacher.sample_task()
    teacher.observe_episode(5, 3)
    teacher.episodic_update(other, 7.0, False)  # no records: the reported return
    (c0, _, r0, obs0, t0), (_, _, r1, obs1, _) = teacher.buffer
    assert r0 == 1.0 + 0.5 * 2.0 + 0.25 * 4.0 and r1 == 7.0
    assert obs0.tolist() == [0.5, -0.5] and obs1 is None and np.array_equal(t0, task)
    assert not teacher.open_episodes


def test_updates_happen_after_n_offset_steps_then_every_n_step():
    teacher = build(n_offset=1000, n_step=500)
    drive(teacher, 9, episode_length=100)
    assert teacher.updates == 0
    drive(teacher, 1, start=9, episode_length=100)  # 1000 steps
    assert teacher.updates == 1 and teacher.next_update_at == 1500
    drive(teacher, 10, start=10, episode_length=100)  # 2000 steps
    assert teacher.updates == 3
    drive(teacher, 1, start=20, episode_length=1200)  # jumps past two points: one update, then the next point
    assert teacher.updates == 4 and teacher.next_update_at == 3500
    assert teacher.describe()["value_source"] == "fallback: value_wait is 0"


def test_an_update_waits_for_value_estimates_and_uses_them():
    teacher = build(n_offset=300, n_step=300, value_wait=5)
    drive(teacher, 3, episode_length=100)
    request = teacher.value_request()
    assert request["update"] == 1 and request["tasks"].shape == (3, 2) and len(request["obs"]) == 3
    mean_before = teacher.mean.copy()
    teacher.value_update(7, [1.0, 2.0, 3.0], "x")  # not the pending request: ignored
    assert teacher.value_request() is not None and teacher.stale_value_answers == 1
    teacher.value_update(1, [100.0, 0.0, 0.0], "student-1")
    info = teacher.describe()
    assert teacher.value_request() is None and info["updates"] == 1
    assert info["value_source"] == "student student-1" and info["values_from_student"] is True
    assert not np.array_equal(teacher.mean, mean_before)


@pytest.mark.parametrize("answer,source", [(None, "fallback: no student answered"),
                                           ([1.0], "fallback: invalid value estimates"),
                                           ([1.0, float("nan"), 2.0], "fallback: invalid value estimates")])
def test_without_a_valid_answer_the_update_falls_back_to_returns(answer, source):
    teacher = build(n_offset=300, n_step=300, value_wait=5)
    drive(teacher, 3, episode_length=100)
    teacher.value_update(1, answer, "s")
    assert teacher.describe()["value_source"] == source and teacher.describe()["values_from_student"] is False


def test_an_unanswered_request_falls_back_after_value_wait_episodes():
    teacher = build(n_offset=300, n_step=10**6, value_wait=4)
    drive(teacher, 3, episode_length=100)
    drive(teacher, 3, start=3, episode_length=100)
    assert teacher.value_request() is not None and teacher.updates == 0
    drive(teacher, 1, start=6, episode_length=100)
    assert teacher.value_request() is None and teacher.updates == 1
    assert teacher.describe()["value_source"] == "fallback: no value estimates within 4 episodes"


def test_a_values_event_replays_exactly_through_the_curriculum():
    spec = CreateSpec("spdl", "stump_tracks", "none", {"n_offset": 200, "n_step": 200, "value_wait": 50,
                                                       "train_lag": 3}, seed=5, rugged_seed=2)
    live, events, params = Curriculum("c", spec), [], {}

    def apply(event):
        events.append(event)
        return live.apply(event)

    for seq in range(12):
        [(task_id, env_params)] = apply({"op": "sample", "client": "a", "seq": seq, "n": 1})
        params[seq] = env_params
        apply({"op": "steps", "client": "a", "seq": seq, "records": records(task_id, [1.0] * 50, obs=(seq, 1.0))})
        apply(live.report_event("a", seq, [EpisodeReport(task_id, 10.0, None, 50)]))
        request = live.value_request()
        if request is not None:
            # the student is asked about the env parameters it ran (rugged here) and their first observations
            seqs = [int(o[0]) for o in request["obs"]]
            assert request["tasks"].tolist() == [params[s] for s in seqs]
            apply({"op": "values", "update": request["update"], "values": list(request["tasks"][:, 0] * 10),
                   "client": "a"})
    assert live.teacher.updates >= 2 and live.teacher.value_source == "student a"
    replayed = Curriculum("c", spec)
    for event in events:
        replayed.apply(event)
    assert replayed.digest() == live.digest()


# --- behaviour ----------------------------------------------------------------------------------


def rising_returns(teacher, episodes, start=0, length=100):
    for i in range(start, start + episodes):
        task = teacher.sample_task()
        teacher.observe_episode(i, length)
        teacher.episodic_update(task, 10.0 + 0.05 * i, False)


def test_the_mean_moves_from_the_initial_toward_the_target_distribution_as_returns_rise():
    teacher = build(level="high", n_offset=20_000, n_step=20_000, zeta=0.25)
    target = np.array(teacher.describe()["target"]["mean"])
    start_distance, start_kl = np.linalg.norm(teacher.mean - target), teacher.kl_target
    rising_returns(teacher, 2000)
    info = teacher.describe()
    assert info["updates"] == 10 and info["alpha"] > 0
    assert np.linalg.norm(teacher.mean - target) < 0.3 * start_distance
    assert info["kl_to_target"] < 0.2 * start_kl


def test_the_truncated_target_is_near_uniform_and_tasks_are_drawn_inside_the_bounds():
    teacher = build(level="high", n_offset=20_000, n_step=20_000, zeta=0.25, truncated_target=True)
    info = teacher.describe()
    assert info["target"]["truncated"] and info["target"]["std"] == [3.0, 6.0]
    # the KL between truncated Gaussians is ~0 for the target itself (its estimate is noisy where
    # most of p lies outside the bounds, as here: 15% inside)
    assert abs(kl_to_target(teacher.target_mean, np.diag(teacher.target_std), teacher.target_mean,
                            teacher.target_std, teacher._truncation, seed=1)) < 0.05
    contexts = [teacher._draw(np.random.default_rng(i)) for i in range(300)]
    assert all(teacher.space.contains(c) for c in contexts)  # rejection, not clipping
    start_kl = teacher.kl_target
    rising_returns(teacher, 1200)
    assert teacher.describe()["updates"] == 6 and teacher.kl_target < 0.5 * start_kl
    assert np.all(np.sqrt(np.diag(teacher.chol @ teacher.chol.T)) > [0.3, 0.6])  # it spread out


def test_same_seed_same_run_and_another_seed_another():
    a, b, c = build(seed=1), build(seed=1), build(seed=2)
    for t in (a, b, c):
        drive(t, 100, episode_length=100)
    assert np.array_equal(a.mean, b.mean) and state_digest(a.state_dict()) == state_digest(b.state_dict())
    assert not np.array_equal(a.mean, c.mean)


def test_a_teacher_restored_while_waiting_for_values_or_with_a_pending_update_continues_bit_for_bit():
    original = build(n_offset=500, n_step=500, value_wait=3, train_lag=4)
    original.step_update(records(999, [1.0] * 5))  # an open episode with records
    drive(original, 6, episode_length=100)  # 600 steps: waiting for values since episode 5
    original.sample_task()
    assert original.value_request() is not None
    for stage in ("waiting", "pending"):
        restored = build(n_offset=500, n_step=500, value_wait=3, train_lag=4, seed=99)
        restored.load_state_dict(unpack_state(pack_state(original.state_dict())))
        assert state_digest(restored.state_dict()) == state_digest(original.state_dict())
        for t in (original, restored):
            drive(t, 3, start=100 + len(stage), episode_length=100)
        assert state_digest(original.state_dict()) == state_digest(restored.state_dict())
        if stage == "waiting":
            assert original.describe()["update_pending"]  # fell back at episode 8, installed at 12
    drive(original, 10, start=200, episode_length=100)
    assert original.updates >= 2


def test_non_exploratory_samples_leave_the_state_unchanged():
    teacher = build()
    drive(teacher, 30, episode_length=100)
    before = state_digest(teacher.state_dict())
    rng = np.random.default_rng(0)
    samples = [teacher.non_exploratory_sample(rng) for _ in range(50)]
    assert state_digest(teacher.state_dict()) == before
    assert all(teacher.space.contains(s) for s in samples)
