"""Encoding and strict decoding of protocol v1 messages."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from protocol.errors import BadRequest, ErrorCode, VersionMismatch, error_for, UnknownTask
from protocol.messages import (MAX_BATCH, ControlRequest, CreateSpec, EpisodeReport, ErrorReply, ReportReply,
                               ReportRequest, SampleReply, SampleRequest, StepBatch, StepRecord, WireTask, unpack)


def raw(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def test_round_trips_preserve_every_field():
    spec = CreateSpec("adr", {"dims": [{"name": "x", "low": 0.0, "high": 1.0}], "easy": [0.5]}, "high",
                      {"m": 5, "p_b": 0.5, "flag": True}, seed=42, scale_reward=True, rugged_seed=7)
    assert ControlRequest.decode(ControlRequest("create", spec, True).encode()) == ControlRequest("create", spec, True)
    assert ControlRequest.decode(ControlRequest("stats").encode()) == ControlRequest("stats")
    assert SampleRequest.decode(SampleRequest("c-1", 5, 3).encode()) == SampleRequest("c-1", 5, 3)
    reply = SampleReply([WireTask(0, [1.0, 2.0]), WireTask(1, [0.5, -1.0])])
    assert SampleReply.decode(reply.encode()) == reply
    request = ReportRequest("c", 9, [EpisodeReport(0, 12.5, True, 100), EpisodeReport(1, -3.0)])
    assert ReportRequest.decode(request.encode()) == request
    assert ReportReply.decode(ReportReply(9, 2, False).encode()) == ReportReply(9, 2, False)
    steps = StepBatch("c", 0, [StepRecord(3, 0.5, False, [0.1, 0.2]), StepRecord(3, 1.0, True)])
    assert StepBatch.decode(steps.encode()) == steps
    err = ErrorReply(ErrorCode.UNKNOWN_TASK, "task 3")
    assert ErrorReply.decode(err.encode()) == err


@pytest.mark.parametrize("payload, fragment", [
    (b"\xc1", "not valid msgpack"),
    (raw([1]), "must be a map"),
    (raw({"client": "c", "seq": 0, "n": 1}), "missing protocol version"),
    (raw({"v": 1, "client": "c", "seq": 0}), "missing field"),
    (raw({"v": 1, "client": "c", "seq": 0, "n": 1, "extra": 0}), "unknown field"),
    (raw({"v": 1, "client": "c", "seq": -1, "n": 1}), "outside"),
    (raw({"v": 1, "client": "c", "seq": True, "n": 1}), "must be an integer"),
    (raw({"v": 1, "client": "c", "seq": 0, "n": MAX_BATCH + 1}), "outside"),
    (raw({"v": 1, "client": "bad/id", "seq": 0, "n": 1}), "must be a name"),
])
def test_bad_sample_requests_are_rejected_with_a_reason(payload, fragment):
    with pytest.raises(BadRequest, match=fragment):
        SampleRequest.decode(payload)


@pytest.mark.parametrize("version", [0, 2, "1", 1.5, None])
def test_other_versions_are_a_version_mismatch(version):
    with pytest.raises((VersionMismatch, BadRequest)) as info:
        SampleRequest.decode(raw({"v": version, "client": "c", "seq": 0, "n": 1}))
    assert info.value.code is ErrorCode.VERSION_MISMATCH


def test_version_true_is_not_version_one():
    with pytest.raises(VersionMismatch):
        unpack(raw({"v": True}))


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, "1.0", None])
def test_report_returns_must_be_finite_numbers(value):
    with pytest.raises(BadRequest):
        ReportRequest.decode(raw({"v": 1, "client": "c", "seq": 0, "reports": [{"task_id": 0, "return": value}]}))


def test_a_report_batch_may_not_name_a_task_twice():
    batch = [{"task_id": 4, "return": 1.0}, {"task_id": 4, "return": 2.0}]
    with pytest.raises(BadRequest, match="twice"):
        ReportRequest.decode(raw({"v": 1, "client": "c", "seq": 0, "reports": batch}))


def test_create_spec_rejects_malformed_spaces_and_hyperparameters():
    def create(**body):
        return raw({"v": 1, "op": "create", "create": {"teacher": "random", "space": "stump_tracks", **body}})
    ControlRequest.decode(create())  # the minimal form is valid
    with pytest.raises(BadRequest, match="dims"):
        ControlRequest.decode(create(space={"dims": []}))
    with pytest.raises(BadRequest, match="hyperparameters.x"):
        ControlRequest.decode(create(hyperparameters={"x": [1]}))
    with pytest.raises(BadRequest, match="finite"):
        ControlRequest.decode(create(hyperparameters={"x": math.nan}))
    with pytest.raises(BadRequest, match="unknown field"):
        ControlRequest.decode(create(colour="red"))
    with pytest.raises(BadRequest, match="control.op"):
        ControlRequest.decode(raw({"v": 1, "op": "launch"}))
    with pytest.raises(BadRequest, match="unknown field"):
        ControlRequest.decode(raw({"v": 1, "op": "stats", "create": {}}))


def test_oversized_payloads_are_rejected_before_decoding():
    with pytest.raises(BadRequest, match="exceeds"):
        unpack(b"\x00" * (4 * 1024 * 1024 + 1))


def test_error_codes_map_to_their_exception_classes():
    exc = error_for(ErrorCode.UNKNOWN_TASK, "task 9 was never sampled")
    assert isinstance(exc, UnknownTask) and exc.code is ErrorCode.UNKNOWN_TASK
    assert str(exc) == "UNKNOWN_TASK: task 9 was never sampled"
    with pytest.raises(BadRequest, match="not a protocol v1 error code"):
        ErrorReply.decode(raw({"v": 1, "code": "NOPE", "message": "x"}))


def test_field_order_on_the_wire_is_free_and_v_may_come_last():
    payload = raw({"n": 2, "seq": 5, "client": "c", "v": 1})
    assert SampleRequest.decode(payload) == SampleRequest("c", 5, 2)
    with pytest.raises(VersionMismatch):
        SampleRequest.decode(raw({"client": "c", "seq": "x", "n": 1, "v": 2}))  # the version is checked first


def test_refusals_name_every_missing_or_unknown_field():
    with pytest.raises(BadRequest, match=r"missing field\(s\) \['seq', 'n'\]"):
        SampleRequest.decode(raw({"v": 1, "client": "c"}))
    with pytest.raises(BadRequest, match=r"report.reports\[0\]: unknown field\(s\) \['a', 'b'\]"):
        ReportRequest.decode(raw({"v": 1, "client": "c", "seq": 0,
                                  "reports": [{"task_id": 0, "return": 1.0, "b": 1, "a": 2}]}))


def test_numbers_are_read_as_the_declared_type_and_numpy_numbers_encode_as_python_ones():
    request = ReportRequest.decode(raw({"v": 1, "client": "c", "seq": 0, "reports": [{"task_id": 1, "return": 7}]}))
    assert type(request.reports[0].episodic_return) is float
    report = EpisodeReport(np.int64(3), np.float32(0.5), np.bool_(True), np.int32(10))
    assert ReportRequest("c", 0, [report]).encode() == ReportRequest("c", 0, [EpisodeReport(3, 0.5, True, 10)]).encode()
