"""Setter-Solver: the conditional RealNVP (inverse and log-density against autograd), the numpy
sampler, the losses and Adam steps, the update schedule, reproducibility and exact state round trips."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from teacher_service.state import pack_state, state_digest, unpack_state  # noqa: E402
from teacher_service.teachers import HyperparameterError  # noqa: E402
from teacher_service.teachers import torch_utils as tu  # noqa: E402
from teacher_service.teachers.registry import UnsupportedLevelError  # noqa: E402
from teacher_service.teachers.setter_solver import (  # noqa: E402
    SetterSolver, build_judge, build_setter, coupling_plan, module_state, numpy_setter_forward, setter_forward,
    setter_inverse, setter_layers, setter_solver_step)
from teacher_service.testing import build_teacher, drive_binary  # noqa: E402


def build(level="low", seed=7, **hp) -> SetterSolver:
    return build_teacher("setter_solver", level=level, seed=seed, **{"n_hidden": 32, **hp})


def test_defaults_are_table_2_values_and_levels_need_the_mastery_range():
    hp = SetterSolver.validate_hyperparameters({})
    assert (hp["n"], hp["delta"], hp["n_hidden"], hp["lr"]) == (100, 0.05, 128, 3e-4)
    assert hp["monitor_feasibility"] == 0.5 and hp["train_lag"] == 10
    with pytest.raises(UnsupportedLevelError):
        build(level="none")


@pytest.mark.parametrize("bad", [{"n": 0}, {"delta": 2.0}, {"n_hidden": 1}, {"train_lag": 100},
                                 {"monitor_feasibility": 1.0}, {"judge_hidden": 64}, {"lr": True}])
def test_invalid_hyperparameters_are_rejected(bad):
    with pytest.raises(HyperparameterError):
        build(**bad)


# --- the flow -----------------------------------------------------------------------------------


@pytest.mark.parametrize("ndim,couplings", [(1, 6), (2, 9), (3, 9), (5, 9)])
def test_three_blocks_of_three_couplings_transform_every_position(ndim, couplings):
    plan = coupling_plan(ndim)
    assert len(plan) == couplings  # for one dimension the right-to-left coupling has nothing to move
    for cond, trans in plan:
        assert trans and not set(cond) & set(trans) and sorted(cond + trans) == list(range(ndim))


def flow(ndim: int, seed: int = 0):
    return build_setter(ndim, 16, tu.make_generator(seed)).double()


@pytest.mark.parametrize("ndim", [1, 2, 3])
def test_inverse_undoes_the_forward_map_and_both_give_the_same_density(ndim):
    setter = flow(ndim)
    z = torch.randn(64, ndim, dtype=torch.float64, generator=tu.make_generator(1))
    f = torch.rand(64, 1, dtype=torch.float64, generator=tu.make_generator(2))
    with torch.no_grad():
        u, log_p = setter_forward(setter, z, f)
        z_back, log_p_back = setter_inverse(setter, u, f)
    assert torch.all((u > 0) & (u < 1))
    torch.testing.assert_close(z_back, z, atol=1e-8, rtol=1e-8)
    torch.testing.assert_close(log_p_back, log_p, atol=1e-8, rtol=1e-8)


@pytest.mark.parametrize("ndim", [1, 2, 3])
def test_log_density_matches_the_autograd_jacobian(ndim):
    setter = flow(ndim, seed=3)
    gen = tu.make_generator(4)
    for _ in range(5):
        z = torch.randn(ndim, dtype=torch.float64, generator=gen)
        f = torch.rand(1, 1, dtype=torch.float64, generator=gen)
        jacobian = torch.autograd.functional.jacobian(lambda v: setter_forward(setter, v[None], f)[0][0], z)
        _, log_det = torch.linalg.slogdet(jacobian)
        base = -0.5 * float(z @ z) - 0.5 * ndim * math.log(2 * math.pi)
        with torch.no_grad():
            _, log_p = setter_forward(setter, z[None], f)
        assert float(log_p[0]) == pytest.approx(base - float(log_det), abs=1e-9)
        # the inverse map's Jacobian is the inverse matrix: its log-det is the opposite
        u = setter_forward(setter, z[None], f)[0][0].detach()
        inverse_jacobian = torch.autograd.functional.jacobian(lambda v: setter_inverse(setter, v[None], f)[0][0], u)
        assert float(torch.linalg.slogdet(inverse_jacobian)[1]) == pytest.approx(-float(log_det), abs=1e-7)


def test_the_numpy_sampler_matches_the_torch_flow():
    setter = build_setter(2, 32, tu.make_generator(5))
    layers = setter_layers(module_state(setter), 2)
    rng = np.random.default_rng(0)
    for _ in range(10):
        z, f = rng.standard_normal(2).astype(np.float32), float(rng.uniform(0.01, 1.0))
        with torch.no_grad():
            expected = setter_forward(setter, torch.from_numpy(z[None]), torch.full((1, 1), f))[0][0].numpy()
        np.testing.assert_allclose(numpy_setter_forward(layers, z, f), expected, rtol=1e-5, atol=1e-6)


# --- training -----------------------------------------------------------------------------------


def test_judge_and_setter_steps_learn_feasibility():
    """On a fixed batch where low tasks succeed, repeated steps make the judge right and the setter
    put its high-feasibility tasks on the easy side."""
    ndim = 2
    gen = tu.make_generator(0)
    nets = {"setter": module_state(build_setter(ndim, 32, gen)), "judge": module_state(build_judge(ndim, gen)),
            "setter_opt": [], "judge_opt": []}
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 1, (100, ndim))
    batch = {"u": u, "f": rng.uniform(1e-8, 1.0, 100), "z": rng.standard_normal((100, ndim)),
             "success": (u[:, 0] < 0.4).astype(np.float64)}
    first = setter_solver_step(nets, ndim, 32, 1e-2, 0.05, batch, 0)
    result = first
    for i in range(30):
        result = setter_solver_step(result["nets"], ndim, 32, 1e-2, 0.05, batch, i)
    assert result["info"]["judge_loss"] < first["info"]["judge_loss"] and result["info"]["judge_accuracy"] > 0.85
    assert result["info"]["setter_loss"] < first["info"]["setter_loss"]
    layers = setter_layers(result["nets"]["setter"], ndim)
    easy = np.mean([numpy_setter_forward(layers, rng.standard_normal(ndim), 0.95)[0] for _ in range(200)])
    hard = np.mean([numpy_setter_forward(layers, rng.standard_normal(ndim), 0.05)[0] for _ in range(200)])
    assert easy < hard


def test_a_step_every_n_episodes_used_train_lag_episodes_later():
    teacher = build(n=20, train_lag=5)
    drive_binary(teacher, 20)
    assert teacher.describe()["step_pending"] and teacher.updates == 0 and teacher.batch == []
    before = {k: v.copy() for k, v in teacher._nets["setter"].items()}
    drive_binary(teacher, 4, start=20)
    assert teacher.updates == 0 and all(np.array_equal(before[k], teacher._nets["setter"][k]) for k in before)
    drive_binary(teacher, 1, start=24)
    assert teacher.updates == 1 and not np.array_equal(before["0.0.weight"], teacher._nets["setter"]["0.0.weight"])
    info = teacher.describe()["last_step"]
    assert info["batch_size"] == 20 and 0.0 <= info["judge_accuracy"] <= 1.0
    assert set(info) >= {"judge_loss", "setter_loss", "feasibility_loss", "validity_loss", "coverage_loss"}


def test_tasks_stay_in_bounds_and_each_remembers_its_noise_and_feasibility():
    teacher = build()
    tasks = [teacher.sample_task() for _ in range(100)]
    assert all(teacher.space.contains(t) for t in tasks)
    assert sum(len(rows) for rows in teacher.pending.values()) == 100
    task = tasks[0]
    row = teacher.pending[task.tobytes()][0]
    u, f, z = row[:2], row[2], row[3:]
    assert 0.0 < f < 1.0
    np.testing.assert_allclose(teacher.space.low_array + u * teacher.space.range_array, task)
    np.testing.assert_allclose(numpy_setter_forward(teacher._setter_layers, z.astype(np.float32), f), u)
    teacher.episodic_update(task, 0.0, True)
    assert teacher.batch[0][-1] == 1.0 and np.array_equal(teacher.batch[0][:-1], row)


def test_same_seed_same_run_and_another_seed_another():
    a, b, c = build(seed=1, n=10, train_lag=0), build(seed=1, n=10, train_lag=0), build(seed=2, n=10, train_lag=0)
    assert np.array_equal(np.array(drive_binary(a, 60)), np.array(drive_binary(b, 60)))
    assert state_digest(a.state_dict()) == state_digest(b.state_dict())
    other = build(seed=1, n=10, train_lag=0)
    assert not np.array_equal(np.array(drive_binary(c, 60)), np.array(drive_binary(other, 60)))


def test_a_teacher_restored_mid_run_with_a_pending_step_continues_bit_for_bit():
    original = build(n=10, train_lag=6)
    drive_binary(original, 23)  # the step of episode 20 is pending until 26; tasks 21-23 await results
    original.sample_task()
    assert original.describe()["step_pending"] and original.describe()["tasks_awaiting_results"] == 1
    restored = build(n=10, train_lag=6, seed=99)
    restored.load_state_dict(unpack_state(pack_state(original.state_dict())))
    assert state_digest(restored.state_dict()) == state_digest(original.state_dict())
    key = next(iter(original.pending))
    for teacher in (original, restored):
        teacher.episodic_update(np.frombuffer(key), 0.0, True)
    assert np.array_equal(np.array(drive_binary(original, 60, 24)), np.array(drive_binary(restored, 60, 24)))
    assert state_digest(original.state_dict()) == state_digest(restored.state_dict())
    assert original.updates == 7 and original.describe()["step_pending"]  # steps at 10..80, the last due at 86


def test_non_exploratory_samples_use_the_monitoring_feasibility_and_leave_the_state_unchanged():
    teacher = build(n=10, train_lag=0, monitor_feasibility=0.9)
    drive_binary(teacher, 35)
    before = state_digest(teacher.state_dict())
    rng = np.random.default_rng(0)
    samples = [teacher.non_exploratory_sample(rng) for _ in range(50)]
    assert state_digest(teacher.state_dict()) == before
    z = np.random.default_rng(0).standard_normal(2)
    u = numpy_setter_forward(teacher._setter_layers, z, 0.9)
    np.testing.assert_allclose(samples[0], teacher.space.low_array + u * teacher.space.range_array)
    assert all(teacher.space.contains(s) for s in samples)
