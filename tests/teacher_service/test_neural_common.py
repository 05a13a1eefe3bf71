"""What the neural teachers share: torch as an optional extra, seeded torch randomness without global
side effects, weights and optimiser state as numpy, off-path training steps whatever executes them,
and each teacher served by the daemon with an exactly replayable log."""

from __future__ import annotations

import builtins
import multiprocessing
import subprocess
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)  # tiny tensors: torch's thread pool only slows them down (see torch_utils)

from protocol import InvalidConfig, TeacherClient  # noqa: E402
from protocol.messages import CreateSpec  # noqa: E402
from teacher_service.curriculum import Curriculum, CurriculumConfigError  # noqa: E402
from teacher_service.local import LocalTeacher  # noqa: E402
from teacher_service.state import pack_state, state_digest, unpack_state  # noqa: E402
from teacher_service.store import DaemonStore  # noqa: E402
from teacher_service.testing import SlowExecutor
from teacher_service.teachers import TEACHERS  # noqa: E402
from teacher_service.teachers import torch_utils as tu  # noqa: E402
from teacher_service.teachers.torch_utils import TorchUnavailableError  # noqa: E402
from teacher_service.testing import build_teacher, drive_binary  # noqa: E402

NEURAL = ("goal_gan", "setter_solver", "spdl")
SMALL = {  # level, small hyperparameters (the Table 2 defaults train for seconds)
    "goal_gan": ("high", {"n": 10, "train_iters": 10, "pretrain_iters": 10, "pretrain_samples": 64, "train_lag": 4}),
    "setter_solver": ("low", {"n": 10, "n_hidden": 16, "train_lag": 3}),
    "spdl": ("none", {"n_offset": 300, "n_step": 300, "train_lag": 2, "value_wait": 0}),
}
ROOT = Path(__file__).resolve().parents[2]


def small(name: str, seed: int = 7):
    level, hp = SMALL[name]
    return build_teacher(name, level=level, seed=seed, **hp)


# --- torch is optional --------------------------------------------------------------------------


def test_the_neural_teachers_are_registered_and_say_they_need_torch():
    for name in NEURAL:
        assert TEACHERS[name].requires == ("torch",)
    assert TEACHERS["spdl"].needs_steps and not TEACHERS["goal_gan"].needs_steps
    assert TEACHERS["adr"].requires == ()


@pytest.fixture
def no_torch(monkeypatch):
    """``import torch`` fails, as where the extra is not installed (torch may already be loaded here)."""
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("No module named 'torch'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)


@pytest.mark.parametrize("name", NEURAL)
def test_without_torch_creating_one_is_a_clear_invalid_config_error(no_torch, name):
    level = SMALL[name][0]
    message = f"teacher '{name}' needs torch: pip install .[torch]"
    with pytest.raises(TorchUnavailableError) as info:
        build_teacher(name, level=level)
    assert str(info.value) == message
    with pytest.raises(CurriculumConfigError) as info:
        Curriculum("c", CreateSpec(name, "stump_tracks", level))
    assert str(info.value) == message and not info.value.unknown_teacher  # INVALID_CONFIG, not UNKNOWN_TEACHER
    with pytest.raises(InvalidConfig, match=r"needs torch: pip install \.\[torch\]"):
        LocalTeacher(name, "stump_tracks", level)
    LocalTeacher("random", "stump_tracks", level)  # the other teachers are unaffected


def test_the_teacher_service_imports_and_lists_the_neural_teachers_without_torch():
    script = """
import sys
class NoTorch:
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("No module named 'torch'")
sys.meta_path.insert(0, NoTorch())
from teacher_service.cli import cmd_list
import argparse
cmd_list(argparse.Namespace(json=False))
from teacher_service.local import LocalTeacher
LocalTeacher("alp_gmm", "stump_tracks", "low").sample_task()
assert "torch" not in sys.modules
"""
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    for name in NEURAL:
        assert f"{name}: " in out.stdout
    assert out.stdout.count("requires: torch") == 3


# --- seeded randomness, state as numpy ----------------------------------------------------------


def test_torch_global_rng_is_never_used():
    before = torch.random.get_rng_state().clone()
    for name in NEURAL:
        teacher = small(name)
        drive_binary(teacher, 60)
        teacher.non_exploratory_sample(np.random.default_rng(0))
    assert torch.equal(torch.random.get_rng_state(), before)


def test_mlp_weights_come_from_the_given_generator():
    def weights(seed):
        return tu.module_state(tu.mlp([3, 8, 2], "tanh", generator=tu.make_generator(seed)))
    a, b, c = weights(1), weights(1), weights(2)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["0.weight"], c["0.weight"])
    assert np.all(a["0.bias"] == 0.0)  # Glorot weights, zero biases


def test_module_optimizer_and_generator_states_round_trip_exactly():
    gen = tu.make_generator(5)
    net = tu.mlp([2, 16, 1], "relu", generator=gen, init="uniform")
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    x = torch.randn(32, 2, generator=gen)

    def step(module, optimizer):
        loss = (module(x) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    step(net, opt)
    saved = unpack_state(pack_state({"net": tu.module_state(net), "opt": tu.optimizer_state(opt),
                                     "gen": tu.generator_state(gen)}))
    copy = tu.mlp([2, 16, 1], "relu")
    tu.load_module_state(copy, saved["net"])
    copy_opt = torch.optim.Adam(copy.parameters(), lr=1e-2)
    tu.load_optimizer_state(copy_opt, saved["opt"])
    step(net, opt)
    step(copy, copy_opt)
    assert all(torch.equal(p, q) for p, q in zip(net.parameters(), copy.parameters()))
    other = tu.make_generator(0)
    tu.set_generator_state(other, saved["gen"])
    assert torch.equal(torch.randn(4, generator=other), torch.randn(4, generator=gen))


def test_numpy_mlp_matches_the_torch_module():
    net = tu.mlp([3, 32, 32, 2], "relu", "tanh", generator=tu.make_generator(3))
    x = np.random.default_rng(0).standard_normal((5, 3)).astype(np.float32)
    with torch.no_grad():
        expected = net(torch.from_numpy(x)).numpy()
    got = tu.numpy_mlp(tu.linear_layers(tu.module_state(net)), x, "relu", "tanh")
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)


# --- off-path steps (the primitive itself: test_deferred.py) ------------------------------------


def test_runs_do_not_depend_on_where_or_how_fast_the_steps_run():
    inline = {name: small(name) for name in NEURAL}
    inline_tasks = {name: drive_binary(t, 120) for name, t in inline.items()}
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                             initializer=tu.mark_fit_worker) as pool:
        for name in NEURAL:
            pooled = small(name)
            pooled.fit_executor = SlowExecutor(pool, delay_s=0.02)
            assert np.array_equal(np.array(drive_binary(pooled, 120)), np.array(inline_tasks[name])), name
            assert state_digest(pooled.state_dict()) == state_digest(inline[name].state_dict()), name
    assert inline["goal_gan"].trainings >= 1 and inline["setter_solver"].updates >= 10
    assert inline["spdl"].updates >= 5


def test_a_step_gives_the_same_bits_whatever_torch_thread_count():
    from teacher_service.teachers.goal_gan import train_gan
    from teacher_service.teachers.setter_solver import setter_solver_step
    from teacher_service.teachers.spdl import spdl_step

    rng = np.random.default_rng(0)
    gan, setter = small("goal_gan"), small("setter_solver")
    x = rng.uniform(-1, 1, (80, 2)).astype(np.float32)
    u = rng.uniform(0, 1, (40, 2))
    batch = {"u": u, "f": rng.uniform(0.01, 1, 40), "z": rng.standard_normal((40, 2)), "success": u[:, 0] < 0.5}
    contexts = rng.standard_normal((200, 2))
    log_q = -0.5 * (contexts ** 2).sum(1) - np.log(2 * np.pi)
    steps = [lambda: train_gan(gan._nets, x, (x[:, 0] > 0).astype(np.float32), 3, 64, 1e-3, 1),
             lambda: setter_solver_step(setter._nets, 2, 16, 3e-4, 0.05, batch, 2),
             lambda: spdl_step(np.zeros(2), np.eye(2), np.ones(2), np.ones(2), contexts, log_q, contexts[:, 0],
                               1.0, 0.05, 0.8, None, 3)]
    one = [state_digest(step()) for step in steps]
    torch.set_num_threads(2)
    try:
        two = [state_digest(step()) for step in steps]
    finally:
        torch.set_num_threads(1)
    assert one == two


# --- served by the daemon -----------------------------------------------------------------------


def test_each_neural_teacher_runs_behind_the_daemon_and_its_log_replays_exactly(daemon_in_process):
    store = DaemonStore(Path(daemon_in_process.store.root))
    for name in NEURAL:
        level, hp = SMALL[name]
        with TeacherClient(f"nn-{name}", connect=daemon_in_process.endpoint,
                           namespace=daemon_in_process.options.namespace, client_id="student") as client:
            client.wait_until_ready(10)
            created = client.create(name, "stump_tracks", level, hyperparameters=hp, seed=3)
            assert created["teacher"]["name"] == name and created["teacher"]["hyperparameters"]["train_lag"] >= 2
            for i in range(60):
                task = client.sample_task()
                if name == "spdl":
                    client.report_steps([{"task_id": task.id, "reward": 1.0, "done": k == 9,
                                          "obs": [0.0, 1.0] if k == 0 else None} for k in range(10)])
                success = bool(np.random.default_rng(i).random() < 1.0 - task.params[0] / 1.5)
                client.report_episode(task, 250.0 if success else 0.0, success=success, length=10)
            deadline = time.monotonic() + 20  # step records are published, not acknowledged: let them land
            while name == "spdl" and client.stats()["step_records"] < 600:
                assert time.monotonic() < deadline
                time.sleep(0.05)
            state = client.describe()["teacher"]["state"]
            digest = client.snapshot()
        events = store.curriculum(f"nn-{name}").all_events()
        replayed = Curriculum(f"nn-{name}", CreateSpec.from_wire(store.curriculum(f"nn-{name}").read_config()))
        for event in events:
            replayed.apply(event)
        assert replayed.digest() == digest, name
        if name == "goal_gan":
            assert state["pretrained"] and state["trainings"] + state["skipped_trainings"] >= 1
        elif name == "setter_solver":
            assert state["updates"] >= 4
        else:
            assert state["updates"] >= 1 and state["steps_from_records"] == 600
            assert state["value_source"].startswith("fallback")


def test_sigkill_mid_training_and_mid_value_query_then_restart_restores_exactly(daemon_process):
    """kill -9 while a GoalGAN training is pending and while the daemon waits for a student's values:
    the restarted daemon equals a replay of the log, gives the same next tasks, and asks again."""
    from protocol.messages import ControlRequest

    calls = []
    killed = threading.Event()

    def slow_values(tasks, obs):
        calls.append(len(tasks))
        if len(calls) == 1:
            # the daemon is killed while it waits for this answer; the answer then goes nowhere, and
            # the client's zenoh thread is free for the restarted daemon's question (a fixed sleep
            # here made that question wait past the daemon's 2 s value timeout on a loaded machine)
            killed.wait(30)
        return 50.0 - 5.0 * tasks[:, 0]

    def connect(name):
        return TeacherClient(name, connect=daemon_process.endpoint, namespace=daemon_process.namespace,
                             client_id="learner")

    def replay(name):
        store = DaemonStore(daemon_process.state_dir)
        curriculum = Curriculum(name, CreateSpec.from_wire(store.curriculum(name).read_config()))
        for event in store.curriculum(name).all_events():
            curriculum.apply(event)
        return curriculum

    gan_hp = {"n": 10, "train_iters": 20, "pretrain_iters": 20, "pretrain_samples": 64, "train_lag": 19}
    spdl_hp = {"n_offset": 100, "n_step": 10**6, "value_wait": 10**5, "train_lag": 0}
    with connect("k-gan") as gan, connect("k-spdl") as spdl:
        gan.wait_until_ready(20)
        spdl.serve_value_estimator(slow_values)
        gan.create("goal_gan", "stump_tracks", "high", hyperparameters=gan_hp, seed=5)
        spdl.create("spdl", "stump_tracks", "high", hyperparameters=spdl_hp, seed=5)
        for i in range(10):  # 100 steps: the update asks "learner" for values
            task = spdl.sample_task()
            spdl.report_episode(task, 1.0, length=10)
        i = 0
        while not gan.describe()["teacher"]["state"]["training_pending"]:
            task = gan.sample_task()
            success = bool(np.random.default_rng(i).random() < 1.0 - task.params[0] / 1.5)
            gan.report_episode(task, 250.0 if success else 0.0, success=success)
            i += 1
        deadline = time.monotonic() + 10
        while not calls:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        assert spdl.describe()["teacher"]["state"]["waiting_for_values"]
        daemon_process.kill()
        killed.set()
        daemon_process.extra_args += ["--retain", "all"]  # keep every log segment: the test replays the whole log
        daemon_process.start()
        gan.wait_until_ready(20)
        replayed = replay("k-gan")
        assert gan.snapshot() == replayed.digest()
        assert replayed.teacher.describe()["training_pending"]
        next_tasks = gan.sample_tasks(5)
        again = replayed.apply({"op": "sample", "client": "learner", "seq": gan._sample_seq - 1, "n": 5})
        assert [p for _, p in again] == [t.params.tolist() for t in next_tasks]
        assert spdl.describe()["teacher"]["state"]["waiting_for_values"]  # restored waiting
        deadline = time.monotonic() + 30  # the daemon asks again at the curriculum's next event
        while (state := spdl.describe()["teacher"]["state"])["updates"] < 1:
            assert time.monotonic() < deadline, state
            spdl.report_episode(spdl.sample_task(), 1.0, length=10)
            time.sleep(0.1)
        assert state["value_source"] == "student learner" and len(calls) >= 2
        reply = spdl._control(ControlRequest("snapshot"), ("digest", "events"))
        store = DaemonStore(daemon_process.state_dir).curriculum("k-spdl")
        restored = Curriculum("k-spdl", CreateSpec.from_wire(store.read_config()))
        for event in store.all_events()[:reply["events"]]:
            restored.apply(event)
        assert restored.digest() == reply["digest"]
