"""Keys an ACL can tell apart: administrative ops on their own key, the two roles as allow-lists,
control ops refused on the other key, and wildcard queries refused by every queryable they reach,
against a real daemon over real zenoh sessions."""

from __future__ import annotations

import time

import pytest
import zenoh

from protocol import BadRequest, SessionOptions, TeacherClient, UnknownCurriculum, open_session
from protocol.errors import ErrorCode
from protocol.keys import Keys
from protocol.messages import (ADMIN_OPS, CONTROL_OPS, READ_OPS, ControlRequest, CreateSpec, ErrorReply, StepBatch,
                               StepRecord)

QUERYABLES_PER_CURRICULUM = ("control", "admin", "sample", "report", "release")


def test_each_control_op_has_one_key_and_the_admin_ops_have_their_own():
    assert sorted(ADMIN_OPS + READ_OPS) == sorted(CONTROL_OPS)
    assert {ControlRequest(op).key_op for op in ADMIN_OPS} == {"admin"}
    assert {ControlRequest(op).key_op for op in READ_OPS} == {"control"}
    assert Keys().teacher("c1", "admin") == "tma/v1/teacher/c1/admin"
    assert Keys().teacher_any("admin") == "tma/v1/teacher/*/admin"


def test_the_learner_role_never_reaches_the_admin_key():
    keys = Keys()
    learner = [zenoh.KeyExpr(k) for k in keys.role("learner")]
    admin = [zenoh.KeyExpr(k) for k in keys.role("admin")]
    assert [str(k) for k in admin] == ["tma/v1/teacher/*/admin"]
    assert not any(a.intersects(b) for a in learner for b in admin)
    # every key a learner's client uses is in its role
    used = [keys.teacher("c1", op) for op in ("sample", "report", "release", "step", "control", "monitor")]
    used += [keys.student("me", "value"), keys.alive_teacher("d1"), keys.daemon_info("d1")]
    assert all(any(r.includes(zenoh.KeyExpr(u)) for r in learner) for u in used)
    assert keys.role("learner", "c1", "me")[0] == "tma/v1/teacher/c1/sample"
    with pytest.raises(ValueError):
        keys.role("root")


def _client(daemon, name: str, **kw) -> TeacherClient:
    return TeacherClient(name, connect=daemon.endpoint, namespace=daemon.options.namespace, **kw)


def _session(daemon):
    return open_session(SessionOptions(connect=[daemon.endpoint], namespace=daemon.options.namespace))


def _replies(session, key: str, payload: bytes) -> list:
    return list(session.get(key, payload=payload, timeout=5.0))


def _error(session, key: str, payload: bytes) -> ErrorReply:
    replies = _replies(session, key, payload)
    assert len(replies) == 1 and replies[0].ok is None, replies
    return ErrorReply.decode(replies[0].err.payload.to_bytes())


def test_the_client_sends_admin_ops_to_the_admin_key(daemon_in_process):
    with _client(daemon_in_process, "adm") as client:
        client.wait_until_ready(10)
        assert client.create("random", "stump_tracks", seed=3)["created"] is True
        client.report_episode(client.sample_task(), 1.0)
        assert len(client.snapshot()) > 8 and client.stats()["episodes"] == 1
        client.delete()
        with pytest.raises(UnknownCurriculum):
            client.describe()


def test_a_control_op_on_the_other_key_is_refused_and_names_the_right_key(daemon_in_process):
    keys = Keys()
    with _client(daemon_in_process, "wk") as client, _session(daemon_in_process) as session:
        client.wait_until_ready(10)
        client.create("random", "stump_tracks", seed=3)
        digest = client.snapshot()
        spec = CreateSpec("random", "stump_tracks", seed=4)
        for op, wrong, right in [("create", "control", "admin"), ("delete", "control", "admin"),
                                 ("snapshot", "control", "admin"), ("describe", "admin", "control"),
                                 ("stats", "admin", "control")]:
            request = ControlRequest(op, spec if op == "create" else None)
            error = _error(session, keys.teacher("wk", wrong), request.encode())
            assert error.code is ErrorCode.BAD_REQUEST
            assert keys.teacher("wk", right) in error.message and repr(op) in error.message
        # an old client's create of a new curriculum on the control key creates nothing
        error = _error(session, keys.teacher("wk-new", "control"), ControlRequest("create", spec).encode())
        assert "tma/v1/teacher/wk-new/admin" in error.message
        assert "wk-new" not in daemon_in_process.curricula
        assert client.snapshot() == digest and client.stats()["episodes"] == 0


def test_the_client_raises_the_refusal(daemon_in_process):
    with _client(daemon_in_process, "raise") as client:
        client.wait_until_ready(10)
        client.create("random", "stump_tracks", seed=3)
        with pytest.raises(BadRequest, match="tma/v1/teacher/raise/control"):
            client._request(client.keys.teacher("raise", "admin"), ControlRequest("stats").encode())


@pytest.mark.parametrize("suffix, reached", [
    ("c1/*", QUERYABLES_PER_CURRICULUM),
    ("c1/**", QUERYABLES_PER_CURRICULUM),
    ("**", QUERYABLES_PER_CURRICULUM),
    ("c$*/admin", ("admin",)),
    ("*/control", ("control",)),
])
def test_a_wildcard_query_is_refused_by_every_queryable_it_reaches(daemon_in_process, suffix, reached):
    with _client(daemon_in_process, "c1") as client, _session(daemon_in_process) as session:
        client.wait_until_ready(10)
        client.create("random", "stump_tracks", seed=3)
        client.report_episode(client.sample_task(), 1.0)
        digest = client.snapshot()
        key = f"tma/v1/teacher/{suffix}"
        replies = _replies(session, key, ControlRequest("delete").encode())
        assert len(replies) == len(reached)
        for reply in replies:
            assert reply.ok is None
            error = ErrorReply.decode(reply.err.payload.to_bytes())
            assert error.code is ErrorCode.BAD_REQUEST and "wildcard keys are refused" in error.message
        assert "c1" in daemon_in_process.curricula
        assert client.snapshot() == digest and client.stats()["episodes"] == 1


def test_a_wildcard_info_query_and_a_wildcard_step_batch_are_refused(daemon_in_process):
    with _client(daemon_in_process, "c2") as client, _session(daemon_in_process) as session:
        client.wait_until_ready(10)
        client.create("random", "stump_tracks", seed=3)
        task = client.sample_task()
        error = _error(session, "tma/v1/daemon/*/info", b"")
        assert error.code is ErrorCode.BAD_REQUEST and "wildcard keys are refused" in error.message
        batch = StepBatch("c2-client", 0, [StepRecord(task.id, 1.0, True)]).encode()
        before = daemon_in_process.bad_step_batches
        session.put("tma/v1/teacher/c2/**", batch)
        deadline = time.monotonic() + 5
        while daemon_in_process.bad_step_batches == before and time.monotonic() < deadline:
            time.sleep(0.02)
        assert daemon_in_process.bad_step_batches == before + 1
        assert client.stats()["step_records"] == 0
