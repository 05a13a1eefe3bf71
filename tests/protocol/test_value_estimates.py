"""The student value endpoint: its key, strict decoding of its messages, and the real round trip: a
client serves a value function, an SPDL curriculum in a daemon asks it, the answer is logged and a
replay of the log reproduces the daemon's state without asking anyone."""

from __future__ import annotations

import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

from protocol import TeacherClient
from protocol.errors import BadRequest
from protocol.keys import Keys
from protocol.messages import MAX_BATCH, MAX_OBS, ValueReply, ValueRequest


def raw(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def test_the_value_key_lives_under_the_student():
    assert Keys().student("run-1", "value") == "tma/v1/student/run-1/value"
    with pytest.raises(ValueError):
        Keys().student("a/b", "value")
    with pytest.raises(ValueError):
        Keys().student("a", "policy")


def test_value_messages_round_trip():
    request = ValueRequest("cur", 3, [[0.5, 1.0], [2.0, 3.0]], [[0.1, 0.2, 0.3], None])
    assert ValueRequest.decode(request.encode()) == request
    assert ValueReply.decode(ValueReply([1.5, -2.0]).encode()) == ValueReply([1.5, -2.0])


GOOD = {"v": 1, "curriculum": "c", "update": 1, "tasks": [[1.0, 2.0]], "obs": [None]}


@pytest.mark.parametrize("change, fragment", [
    ({"tasks": []}, "1 to"),
    ({"tasks": [[1.0, 2.0], [1.0]]}, "same number"),
    ({"obs": [None, None]}, "one entry per task"),
    ({"obs": [[float("nan")]]}, "finite"),
    ({"obs": [[0.0] * (MAX_OBS + 1)]}, "items"),
    ({"update": -1}, "outside"),
    ({"curriculum": "a/b"}, "name"),
    ({"extra": 1}, "unknown field"),
    ({"tasks": [[1.0, 2.0]] * (MAX_BATCH + 1), "obs": [None] * (MAX_BATCH + 1)}, "items"),
])
def test_bad_value_requests_are_refused(change, fragment):
    with pytest.raises(BadRequest, match=fragment):
        ValueRequest.decode(raw({**GOOD, **change}))


@pytest.mark.parametrize("body", [{"v": 1, "values": []}, {"v": 1, "values": [1.0, "x"]},
                                  {"v": 1, "values": [float("inf")]}, {"v": 1}])
def test_bad_value_replies_are_refused(body):
    with pytest.raises(BadRequest):
        ValueReply.decode(raw(body))


def train(client: TeacherClient, episodes: int, length: int = 10) -> None:
    for _ in range(episodes):
        task = client.sample_task()
        landed = client.stats()["step_records"] + length
        client.report_steps([{"task_id": task.id, "reward": 1.0, "done": k == length - 1,
                              "obs": [float(task.id), 0.5] if k == 0 else None} for k in range(length)])
        # the step batch (a put, not acknowledged) lands before the report (a query), as with a real
        # student whose episode takes longer than a put; on a loaded machine that needs waiting for
        # (once, with the whole suite beside two busy cores, over 10 s)
        deadline = time.monotonic() + 30
        while client.stats()["step_records"] < landed:
            assert time.monotonic() < deadline, "the step records never reached the daemon"
            time.sleep(0.002)
        client.report_episode(task, 5.0, length=length)


def settled_snapshot(client: TeacherClient, length: int = 10) -> str:
    """The digest once every published step record has landed (they are not acknowledged)."""
    deadline = time.monotonic() + 20
    while (stats := client.stats())["step_records"] < stats["episodes"] * length:
        assert time.monotonic() < deadline, stats
        time.sleep(0.05)
    return client.snapshot()


def train_until_updated(client: TeacherClient, timeout: float = 30.0) -> dict:
    """Keep training until the teacher installed an update (the values come asynchronously)."""
    deadline = time.monotonic() + timeout
    while (state := client.describe()["teacher"]["state"])["updates"] < 1:
        assert time.monotonic() < deadline, state
        train(client, 1)
        time.sleep(0.02)
    return state


def test_a_daemon_asks_the_student_for_values_logs_them_and_replays_exactly(daemon_in_process):
    pytest.importorskip("torch")
    from protocol.messages import CreateSpec
    from teacher_service.curriculum import Curriculum
    from teacher_service.store import DaemonStore

    asked = []

    def value_fn(tasks, obs):
        asked.append((tasks.copy(), obs))
        return 100.0 - 10.0 * tasks[:, 0]

    hp = {"n_offset": 100, "n_step": 10**6, "value_wait": 1000, "train_lag": 2}  # one update: nothing after it
    endpoint, namespace = daemon_in_process.endpoint, daemon_in_process.options.namespace
    with TeacherClient("spdl-values", connect=endpoint, namespace=namespace, client_id="learner") as client, \
            TeacherClient("spdl-silent", connect=endpoint, namespace=namespace, client_id="mute") as silent:
        client.wait_until_ready(10)
        client.serve_value_estimator(value_fn)
        client.create("spdl", "stump_tracks", "high", hyperparameters=hp, seed=4)
        silent.create("spdl", "stump_tracks", "high", hyperparameters=hp, seed=4)
        train(client, 10)  # 100 steps: the first update asks for the values of 9 or 10 episodes
        state = train_until_updated(client)
        assert state["value_source"] == "student learner" and state["values_from_student"] is True
        tasks, obs = asked[0]
        assert tasks.shape[1] == 2 and [int(o[0]) for o in obs] == list(range(len(tasks)))  # initial obs, in order
        train(silent, 10)  # nobody serves "mute": the daemon logs that no answer came, and SPDL falls back
        assert train_until_updated(silent)["value_source"] == "fallback: no student answered"
        digests = {"spdl-values": settled_snapshot(client), "spdl-silent": settled_snapshot(silent)}
    store = DaemonStore(Path(daemon_in_process.store.root))
    for name, digest in digests.items():
        events = store.curriculum(name).all_events()
        values = [e for e in events if e["op"] == "values"]
        assert values and values[0]["update"] == 1
        if name == "spdl-values":
            np.testing.assert_allclose(values[0]["values"], 100.0 - 10.0 * asked[0][0][:, 0])
            assert values[0]["client"] == "learner"
        else:
            assert values[0]["values"] is None and values[0]["client"] is None
        replayed = Curriculum(name, CreateSpec.from_wire(store.curriculum(name).read_config()))
        for event in events:
            replayed.apply(event)
        assert replayed.digest() == digest


def test_a_failing_value_function_is_an_error_reply_and_the_teacher_falls_back(daemon_in_process):
    pytest.importorskip("torch")

    def broken(tasks, obs):
        return [1.0]  # one value for many tasks

    hp = {"n_offset": 50, "n_step": 10**6, "value_wait": 1000, "train_lag": 0}
    with TeacherClient("spdl-broken", connect=daemon_in_process.endpoint,
                       namespace=daemon_in_process.options.namespace, client_id="broken") as client:
        client.wait_until_ready(10)
        client.serve_value_estimator(broken)
        client.create("spdl", "stump_tracks", "none", hyperparameters=hp, seed=1)
        train(client, 8)
        assert train_until_updated(client)["value_source"] == "fallback: no student answered"


def test_a_curriculum_deleted_and_created_again_is_asked_for_values_again(daemon_in_process):
    """The daemon remembers which value request it already asked per curriculum name; a new
    curriculum under a deleted one's name starts afresh (its first update id is the same)."""
    pytest.importorskip("torch")
    asked = []

    def value_fn(tasks, obs):
        asked.append(len(tasks))
        return np.zeros(len(tasks))

    hp = {"n_offset": 50, "n_step": 10**6, "value_wait": 1000, "train_lag": 0}
    with TeacherClient("spdl-again", connect=daemon_in_process.endpoint,
                       namespace=daemon_in_process.options.namespace, client_id="again") as client:
        client.wait_until_ready(10)
        client.serve_value_estimator(value_fn)
        for round_ in (1, 2):
            client.create("spdl", "stump_tracks", "none", hyperparameters=hp, seed=round_)
            train(client, 6)
            state = train_until_updated(client)
            assert state["value_source"] == "student again" and len(asked) == round_
            client.delete()
