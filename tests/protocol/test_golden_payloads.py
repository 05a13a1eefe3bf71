"""Wire compatibility of protocol v1: golden payloads in ``golden_v1.json``.

The fixture holds, per message, the v1 bytes of the message that :func:`golden_messages` builds
(written by msgpack-python from plain maps, as foreign clients may write them).  The encoder must
produce exactly those bytes and the decoder must read them back into an equal message.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from protocol.env_messages import (BoxSpec, EnvResetReply, EnvResetRequest, EnvSpec, EnvSpecRequest, EnvStepReply,
                                   EnvStepRequest)
from protocol.errors import ErrorCode
from protocol.messages import (ControlRequest, CreateSpec, EpisodeReport, ErrorReply, MonitorMessage, MonitorReport,
                               ReleaseReply, ReleaseRequest, ReportReply, ReportRequest, SampleReply, SampleRequest,
                               StepBatch, StepRecord, ValueReply, ValueRequest, WireTask, decode_reply,
                               encode_info_request, encode_reply)

FIXTURE = Path(__file__).with_name("golden_v1.json")


def golden_messages() -> dict[str, Any]:
    """One realistic instance of every message (edge values included: nil, inf bounds, big ids)."""
    rng = np.random.default_rng(7)
    obs = rng.normal(size=(3, 24)).astype(np.float32)
    space = {"name": "custom",
             "dims": [{"name": "a", "low": -1.0, "high": 1.0}, {"name": "b", "low": 0.0, "high": 10.0}],
             "easy": [0.0, 5.0], "reward_range": [-100.0, 300.0]}
    spec = CreateSpec("alp_gmm", space, "high", {"fit_rate": 250, "alpha": 0.5, "flag": True}, seed=2**32 - 1,
                      scale_reward=True, rugged_seed=3)
    return {
        "sample_request": SampleRequest("student-0", 123456, 8),
        "sample_request_big_seq": SampleRequest("c", 2**63 - 1, 1),
        "sample_reply": SampleReply([WireTask(0, [1.5, -0.25]), WireTask(2**40, [3.0, 1e-9]),
                                     WireTask(70000, [-1e300, 2.0])]),
        "report_request": ReportRequest("student-0", 77, [EpisodeReport(5, 231.5, True, 1200),
                                                          EpisodeReport(6, -12.0), EpisodeReport(2**33, 0.0, False)]),
        "report_reply": ReportReply(77, 3, False),
        "report_reply_duplicate": ReportReply(2**40, 0, True),
        "release_request": ReleaseRequest("student-0", [3, 4, 2**45]),
        "release_reply": ReleaseReply(2),
        "step_batch": StepBatch("student-0", 9, [StepRecord(11, 0.25, False, [float(v) for v in obs[0]]),
                                                 StepRecord(11, -1.5, False), StepRecord(11, 100.0, True, [])]),
        "value_request": ValueRequest("spdl-1", 4, [[0.5, 1.0], [2.0, 3.0]], [[0.1, 0.2, 0.3], None]),
        "value_reply": ValueReply([1.5, -2.0, 0.0]),
        "control_create": ControlRequest("create", spec, True),
        "control_create_builtin_space": ControlRequest("create", CreateSpec("random", "stump_tracks")),
        "control_stats": ControlRequest("stats"),
        "monitor": MonitorMessage("cur-1", 1700000000.25, {"episodes": 2, "pending": 1}, {"name": "random"},
                                  [[0.1, 0.2], [0.3, 0.4]], daemon="daemon-1", interval=5.0,
                                  reports=[MonitorReport(2, [0.3, 0.4], -10.0, False)], clients_active=1),
        "monitor_minimal": MonitorMessage("cur-1", 2.0, {}, {}, []),
        "error": ErrorReply(ErrorCode.UNKNOWN_TASK, "task 9 was never sampled"),
        "env_spec_request": EnvSpecRequest(),
        "env_spec": EnvSpec("env-1", "stump_tracks", "classic_bipedal", 3,
                            BoxSpec((24,), [-math.inf] * 24, [math.inf] * 24),
                            BoxSpec((4,), [-1.0] * 4, [1.0] * 4), 2000, ["stump_height", "obstacle_spacing"]),
        "env_reset_request": EnvResetRequest("student-0", 0, [3, None, 2**40],
                                             [{"stump_height": 1.0, "obstacle_spacing": 2.5}, None, None]),
        "env_reset_reply": EnvResetReply(obs, [{"return": 0.0, "success": False, "x": 4.5, "steps": 0,
                                                "task": {"stump_height": 1.0}}, {}, {"note": "text", "none": None}]),
        "env_step_request": EnvStepRequest("student-0", 12, rng.uniform(-1, 1, size=(3, 4)).astype(np.float32)),
        "env_step_request_tasks": EnvStepRequest("student-0", 13, np.zeros((3, 4), np.float32),
                                                 [None, {"stump_height": 0.5}, None]),
        "env_step_reply": EnvStepReply(obs, np.array([0.125, -100.0, 1e-12]), [False, True, False],
                                       [False, False, True], [{"return": 1.0, "success": False, "x": 4.6,
                                                               "steps": 1, "task": {"stump_height": 1.0}}, {}, {}]),
    }


# messages that are not dataclass-like objects: (encode, decode-and-compare)
FREE_FORM: dict[str, tuple[Callable[[], bytes], Callable[[bytes], Any]]] = {
    "info_request": (encode_info_request, lambda data: decode_reply(data, "info", ())),
    "control_reply": (lambda: encode_reply({"created": True, "stats": {"episodes": 0}}),
                      lambda data: decode_reply(data, "create", ("created",))),
}


def plain(value: Any) -> Any:
    """A comparable form of a message: fields as a tuple, arrays as (dtype, shape, bytes)."""
    if isinstance(value, np.ndarray):
        return ("ndarray", value.dtype.str, value.shape, value.tobytes())
    names = getattr(type(value), "__struct_fields__", None)
    if names is None and dataclasses.is_dataclass(value) and not isinstance(value, type):
        names = [f.name for f in dataclasses.fields(value)]
    if names is not None:
        return (type(value).__name__, tuple(plain(getattr(value, n)) for n in names))
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    return value


def golden() -> dict[str, bytes]:
    return {name: bytes.fromhex(hex_) for name, hex_ in json.loads(FIXTURE.read_text())["payloads"].items()}


def test_the_fixture_covers_every_golden_message():
    assert set(golden()) == set(golden_messages()) | set(FREE_FORM)


@pytest.mark.parametrize("name", sorted(golden_messages()))
def test_messages_encode_to_the_golden_bytes_and_decode_from_them(name):
    message, payload = golden_messages()[name], golden()[name]
    assert message.encode() == payload
    assert plain(type(message).decode(payload)) == plain(message)


@pytest.mark.parametrize("name", sorted(FREE_FORM))
def test_free_form_replies_match_the_golden_bytes(name):
    encode, decode = FREE_FORM[name]
    assert encode() == golden()[name]
    decode(golden()[name])
