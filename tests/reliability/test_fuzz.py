"""Property-based fuzzing of every request type against a real daemon process.

Random bytes, random msgpack values and near-valid messages (one field dropped, added, retyped,
or the version changed): every request gets an error reply with a protocol error code, the
daemon never dies, and no curriculum's state changes.
"""

from __future__ import annotations

import msgpack
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol import Keys, SessionOptions, TeacherClient, open_session
from protocol.errors import ErrorCode
from protocol.messages import ErrorReply

OPS = ("sample", "report", "control")
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)

ints = st.integers(min_value=-(2**63), max_value=2**64 - 1)  # what msgpack can encode
msgpack_values = st.recursive(
    st.none() | st.booleans() | ints | st.floats()
    | st.text(max_size=20) | st.binary(max_size=20),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
    max_leaves=20,
)

VALID = {
    "sample": {"v": 1, "client": "fuzzer", "seq": 10**9, "n": 2},
    "report": {"v": 1, "client": "fuzzer", "seq": 10**9,
               "reports": [{"task_id": 10**12, "return": 1.0, "success": None, "length": 3}]},
    "control": {"v": 1, "op": "create",
                "create": {"teacher": "random", "space": "stump_tracks", "expert_knowledge": "low",
                           "hyperparameters": {}, "seed": 0}},
}
# values that are certainly wrong for each field (type, bounds or pattern)
WRONG = {
    "client": st.sampled_from(["", "a/b", "*", "$x", "x" * 65]) | ints | st.none() | st.lists(ints),
    "seq": st.integers(min_value=-(2**63), max_value=-1) | st.integers(min_value=2**63, max_value=2**64 - 1) | st.text(max_size=5) | st.floats()
    | st.just(True),
    "n": st.integers(min_value=-(2**63), max_value=0) | st.integers(min_value=4097, max_value=2**64 - 1) | st.text(max_size=5) | st.just(False),
    "reports": st.just([]) | ints | st.lists(ints, min_size=1, max_size=3) | st.text(max_size=5),
    "op": st.text(max_size=10).filter(lambda s: s not in ("create", "describe", "stats", "delete", "snapshot"))
    | ints,
    "create": ints | st.text(max_size=5) | st.none()
    | st.fixed_dictionaries({"teacher": ints}),
    "v": ints.filter(lambda v: v != 1) | st.text(max_size=3) | st.none(),
}


@st.composite
def near_valid(draw):
    op = draw(st.sampled_from(OPS))
    msg = dict(VALID[op])
    field = draw(st.sampled_from(sorted(msg)))
    how = draw(st.sampled_from(["drop", "add", "retype"]))
    if how == "drop":
        del msg[field]
    elif how == "add":
        msg[draw(st.text(min_size=1, max_size=8).filter(lambda k: k not in msg))] = draw(msgpack_values)
    else:
        msg[field] = draw(WRONG[field])
    return op, msgpack.packb(msg, use_bin_type=True)


def _packable(value) -> bytes | None:
    try:
        return msgpack.packb(value, use_bin_type=True)
    except (OverflowError, ValueError, TypeError):
        return None


@pytest.fixture
def wire(daemon_process):
    keys = Keys()
    with TeacherClient("target", connect=daemon_process.endpoint, namespace=daemon_process.namespace) as client:
        client.wait_until_ready(30)
        client.create("adr", "stump_tracks", "high", seed=1)
        for _ in range(20):
            task = client.sample_task()
            client.report_episode(task, 100.0)
        digest = client.snapshot()
        with open_session(SessionOptions(connect=[daemon_process.endpoint],
                                         namespace=daemon_process.namespace)) as session:
            def send(op: str, payload: bytes, curriculum: str = "target") -> ErrorReply:
                replies = list(session.get(keys.teacher(curriculum, op), payload=payload, timeout=5.0))
                assert len(replies) == 1, f"{len(replies)} replies to a fuzzed {op}"
                assert replies[0].ok is None, f"a fuzzed {op} was accepted: {payload[:80]!r}"
                return ErrorReply.decode(replies[0].err.payload.to_bytes())
            yield send
        assert daemon_process.process.poll() is None, "the daemon died"
        assert client.snapshot() == digest, "fuzzing changed the curriculum"
        assert client.stats()["episodes"] == 20


@FUZZ
@given(op=st.sampled_from(OPS), data=st.binary(max_size=200))
def test_random_bytes_get_error_replies(wire, op, data):
    error = wire(op, data)
    assert error.code in (ErrorCode.BAD_REQUEST, ErrorCode.VERSION_MISMATCH)


@FUZZ
@given(op=st.sampled_from(OPS), value=msgpack_values)
def test_random_msgpack_values_get_error_replies(wire, op, value):
    payload = _packable(value)
    if payload is None:
        return
    error = wire(op, payload)
    assert error.code in (ErrorCode.BAD_REQUEST, ErrorCode.VERSION_MISMATCH)


@FUZZ
@given(case=near_valid())
def test_near_valid_messages_get_error_replies(wire, case):
    op, payload = case
    error = wire(op, payload)
    assert error.code in (ErrorCode.BAD_REQUEST, ErrorCode.VERSION_MISMATCH, ErrorCode.UNKNOWN_TASK,
                          ErrorCode.CURRICULUM_EXISTS, ErrorCode.INVALID_CONFIG, ErrorCode.UNKNOWN_TEACHER)
    assert error.message


@FUZZ
@given(op=st.sampled_from(OPS), data=st.binary(max_size=64))
def test_requests_to_an_absent_curriculum_change_nothing(wire, op, data):
    error = wire(op, data, curriculum="absent")
    assert error.code in (ErrorCode.BAD_REQUEST, ErrorCode.VERSION_MISMATCH, ErrorCode.UNKNOWN_CURRICULUM)
