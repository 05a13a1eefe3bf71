"""The daemon and the client SDK together over real zenoh sessions on loopback."""

from __future__ import annotations

import time

import numpy as np
import pytest
import zenoh

from protocol import (CurriculumExists, InvalidConfig, TeacherClient, TeacherUnavailable, UnknownCurriculum,
                      UnknownTask, UnknownTeacher)
from protocol import SessionOptions
from protocol.errors import InternalError
from teacher_service.launcher import free_tcp_port
from teacher_service.daemon import TeacherDaemon
from teacher_service.local import LocalTeacher


def client_for(daemon, name: str, **kw) -> TeacherClient:
    return TeacherClient(name, connect=daemon.endpoint, namespace=daemon.options.namespace, **kw)


def drive(teacher, episodes: int) -> list[list[float]]:
    seen = []
    for _ in range(episodes):
        task = teacher.sample_task()
        seen.append(task.params.tolist())
        teacher.report_episode(task, 250.0 if task.params[0] < 0.5 else -20.0, length=5)
    teacher.flush()
    return seen


@pytest.mark.parametrize("batch, prefetch", [(1, 0), (8, 0), (4, 16)])
def test_remote_and_in_process_teachers_give_identical_runs(daemon_in_process, batch, prefetch):
    with client_for(daemon_in_process, f"eq-{batch}-{prefetch}", report_batch_size=batch, prefetch=prefetch,
                    client_id="same") as remote:
        remote.wait_until_ready(10)
        remote.create("adr", "stump_tracks", "high", hyperparameters={"m": 4}, seed=21)
        remote_tasks = drive(remote, 300)
        remote_digest = remote.snapshot()
    local = LocalTeacher("adr", "stump_tracks", "high", hyperparameters={"m": 4}, seed=21,
                         name=f"eq-{batch}-{prefetch}", client_id="same", report_batch_size=batch, prefetch=prefetch)
    local_tasks = drive(local, 300)
    assert remote_tasks == local_tasks
    assert local.snapshot() == remote_digest
    assert local.describe()["teacher"]["state"]["bound_moves"] > 0


def test_tasks_carry_ids_named_params_and_the_space_names(daemon_in_process):
    with client_for(daemon_in_process, "named") as client:
        client.wait_until_ready(10)
        client.create("random", {"dims": [{"name": "speed", "low": 1, "high": 2},
                                          {"name": "mass", "low": -5, "high": 5}]}, "low", seed=0)
        tasks = client.sample_tasks(10)
        assert [t.id for t in tasks] == list(range(10))
        for t in tasks:
            assert isinstance(t.params, np.ndarray) and t.params.shape == (2,)
            assert set(t.named) == {"speed", "mass"} and 1 <= t.named["speed"] <= 2
        client.report_episode(tasks[0], 1.0)
        with pytest.raises(UnknownTask, match="not awaiting"):
            client.report_episode(tasks[0], 1.0)
        with pytest.raises(ValueError, match="finite"):
            client.report_episode(tasks[1], float("nan"))
        assert client.stats()["pending"] == 9


def test_client_errors_are_precise_exceptions(daemon_in_process):
    with client_for(daemon_in_process, "errs") as client:
        client.wait_until_ready(10)
        with pytest.raises(UnknownCurriculum):
            client.sample_task()
        with pytest.raises(UnknownTeacher, match="registered"):
            client.create("gpt", "stump_tracks")
        with pytest.raises(InvalidConfig, match="cannot run at expert knowledge 'none'"):
            client.create("adr", "stump_tracks", "none")
        client.create("random", "stump_tracks", seed=1)
        with pytest.raises(CurriculumExists):
            client.create("random", "stump_tracks", seed=2)
        with pytest.raises(CurriculumExists):
            client.create("random", "stump_tracks", seed=1, exist_ok=False)
        assert client.create("random", "stump_tracks", seed=1)["created"] is False
        with pytest.raises(UnknownTask) as info:
            client.report_episode(12345, 0.0)
        assert [r.task_id for r in info.value.reports] == [12345]
        assert client.buffered_reports == 0  # the rejected batch is not re-sent forever


def test_no_daemon_is_a_clear_timeout_not_a_hang(namespace):
    with TeacherClient("x", connect=f"tcp/127.0.0.1:{free_tcp_port()}", namespace=namespace,
                       retry_deadline=0.5) as client:
        started = time.monotonic()
        with pytest.raises(TeacherUnavailable, match="no teacher daemon"):
            client.wait_until_ready(0.5)
        with pytest.raises(TeacherUnavailable, match="no daemon answered"):
            client.describe()
        assert time.monotonic() - started < 10


def test_many_curricula_are_independent_and_deletion_is_local(daemon_in_process):
    names = [f"iso{i}" for i in range(4)]
    clients = [client_for(daemon_in_process, n).open() for n in names]
    try:
        clients[0].wait_until_ready(10)
        for i, c in enumerate(clients):
            c.create("adr", "stump_tracks", "high", hyperparameters={"m": 2}, seed=i)
        for i, c in enumerate(clients):
            drive(c, 20 * (i + 1))
        digests = [c.snapshot() for c in clients]
        assert [c.stats()["episodes"] for c in clients] == [20, 40, 60, 80]
        clients[1].delete()
        with pytest.raises(UnknownCurriculum):
            clients[1].stats()
        assert [clients[i].snapshot() for i in (0, 2, 3)] == [digests[i] for i in (0, 2, 3)]
        assert daemon_in_process.store.root.joinpath("deleted").is_dir()
    finally:
        for c in clients:
            c.close()


def test_monitor_stream_and_step_records(daemon_in_process):
    received = []
    with client_for(daemon_in_process, "mon") as client:
        client.wait_until_ready(10)
        client.create("adr", "stump_tracks", "high", seed=0)
        client.subscribe_monitor(received.append)
        task = client.sample_task()
        client.report_steps([{"task_id": task.id, "reward": 0.5, "done": False},
                             {"task_id": task.id, "reward": 1.0, "done": True}])
        client.report_episode(task, 1.5, length=2)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not (received and client.stats()["step_records"] == 2):
            time.sleep(0.05)
        assert client.stats()["step_records"] == 2
        # a full queue makes the put wait, never drop the batch (zenoh's default for a put drops it)
        assert client._step_publisher.congestion_control == zenoh.CongestionControl.BLOCK
    msg = received[-1]
    assert msg["curriculum"] == "mon" and len(msg["samples"]) == 10
    assert all(s == [0.0, 6.0] for s in msg["samples"])  # ADR's bounds are still the easy point
    assert "bounds" in msg["teacher"]


def test_a_damaged_curriculum_does_not_stop_the_daemon(tmp_path, namespace):
    from protocol import SessionOptions
    from teacher_service.daemon import TeacherDaemon

    port = free_tcp_port()
    options = SessionOptions(listen=[f"tcp/127.0.0.1:{port}"], namespace=namespace)
    with TeacherDaemon(options, tmp_path / "state") as daemon:
        daemon.endpoint = f"tcp/127.0.0.1:{port}"
        for name in ("good", "bad"):
            with client_for(daemon, name) as c:
                c.wait_until_ready(10)
                c.create("random", "stump_tracks", seed=0)
                drive(c, 5)
    (tmp_path / "state" / "curricula" / "bad" / "config.msgpack").write_bytes(b"\x93garbage")
    with TeacherDaemon(options, tmp_path / "state") as daemon:
        daemon.endpoint = f"tcp/127.0.0.1:{port}"
        with client_for(daemon, "good") as good, client_for(daemon, "bad") as bad:
            good.wait_until_ready(10)
            assert good.stats()["episodes"] == 5
            with pytest.raises(InternalError, match="could not be restored"):
                bad.stats()
            with pytest.raises(CurriculumExists):
                bad.create("random", "stump_tracks", seed=0)


def test_deleting_curricula_while_monitor_messages_go_out_never_fails(start_daemon_in_process):
    """A delete undeclares the curriculum's monitor publisher while the background thread may be
    publishing on it: zenoh refused that ("Already borrowed", an INTERNAL reply) before the two
    were serialised, and a publisher could be declared again for a curriculum just deleted."""
    daemon = start_daemon_in_process(monitor_interval_s=0.001)
    with client_for(daemon, "churn") as client:
        client.wait_until_ready(10)
        for _ in range(40):
            client.create("random", "stump_tracks", "low", seed=0)
            time.sleep(0.005)  # let a few monitor ticks declare and use its publisher
            client.delete()
    with daemon._publish_lock:
        assert daemon._publishers == {}  # nothing left declared for the deleted curriculum
