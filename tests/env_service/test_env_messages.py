"""Env-worker messages: round trips, and strict rejection of malformed requests."""

from __future__ import annotations

import math

import msgpack
import numpy as np
import pytest

from protocol.env_messages import (BoxSpec, EnvResetReply, EnvResetRequest, EnvSpec, EnvSpecRequest, EnvStepReply,
                                   EnvStepRequest, task_to_wire)
from protocol.errors import BadRequest, ErrorCode, VersionMismatch


def raw(obj) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def arr(shape, dtype="<f4", fill=0.0):
    a = np.full(shape, fill, dtype=dtype)
    return {"shape": list(shape), "data": a.tobytes()}


def test_round_trips_are_exact():
    spec = EnvSpec("w-1", "stump_tracks", "classic_bipedal", 2, BoxSpec((3,), [-math.inf, 0.0, 0.0], [math.inf, 1.0, 1.0]),
                   BoxSpec((2,), [-1.0, -1.0], [1.0, 1.0]), 2000, ["stump_height", "obstacle_spacing"])
    assert EnvSpec.decode(spec.encode()) == spec
    EnvSpecRequest.decode(EnvSpecRequest().encode())
    EnvSpecRequest.decode(b"")
    reset = EnvResetRequest("c", 0, [3, None], [{"stump_height": 1.0}, None])
    assert EnvResetRequest.decode(reset.encode()) == reset
    obs = np.random.default_rng(0).normal(size=(2, 3)).astype(np.float32)
    rr = EnvResetReply.decode(EnvResetReply(obs, [{"x": 1.5, "task": {"a": 1.0}}, {"ok": True}]).encode())
    assert rr.obs.tobytes() == obs.tobytes() and rr.obs.dtype == np.float32 and rr.obs.flags.writeable
    assert rr.infos[0]["task"] == {"a": 1.0}
    actions = np.array([[0.5, -2.0], [1.0, 0.25]], dtype=np.float32)
    step = EnvStepRequest.decode(EnvStepRequest("c", 1, actions, [None, {"obstacle_spacing": 2}]).encode())
    assert step.actions.tobytes() == actions.tobytes() and step.tasks == [None, {"obstacle_spacing": 2.0}]
    rewards = np.array([0.1234567890123, -100.0])
    sr = EnvStepReply.decode(EnvStepReply(obs, rewards, [False, True], [False, False], [{}, {"r": 2}]).encode())
    assert sr.rewards.tobytes() == rewards.tobytes() and sr.terminated == [False, True]


@pytest.mark.parametrize("payload, fragment", [
    (b"\xc1", "not valid msgpack"),
    (raw({"client": "c", "seq": 0, "actions": arr((1, 2))}), "missing protocol version"),
    (raw({"v": 1, "client": "c", "seq": 0}), "missing field"),
    (raw({"v": 1, "client": "c", "seq": 0, "actions": arr((1, 2)), "extra": 1}), "unknown field"),
    (raw({"v": 1, "client": "c", "seq": 0, "actions": [[0.0, 0.0]]}), "must be a map"),
    (raw({"v": 1, "client": "c", "seq": 0, "actions": {"shape": [1, 2], "data": b"\0" * 7}}), "do not hold shape"),
    (raw({"v": 1, "client": "c", "seq": 0, "actions": {"shape": [2], "data": b"\0" * 8}}), "hold 2 to 2 items"),
    (raw({"v": 1, "client": "c", "seq": 0, "actions": {"shape": [1, 2], "data": "text"}}), "must be binary"),
    (raw({"v": 1, "client": "c", "seq": 0, "actions": arr((1, 2), fill=np.nan)}), "NaN or inf"),
    (raw({"v": 1, "client": "c", "seq": 0, "actions": arr((1, 2), fill=np.inf)}), "NaN or inf"),
    (raw({"v": 1, "client": "c", "seq": 0, "actions": arr((2, 2)), "tasks": [None]}), "1 entries for 2 envs"),
    (raw({"v": 1, "client": "c", "seq": 0, "actions": arr((1, 2)), "tasks": [{"h": "x"}]}), "must be a number"),
    (raw({"v": 1, "client": "c/x", "seq": 0, "actions": arr((1, 2))}), "must be a name"),
])
def test_bad_step_requests_are_rejected_with_a_reason(payload, fragment):
    with pytest.raises(BadRequest, match=fragment):
        EnvStepRequest.decode(payload)


@pytest.mark.parametrize("body, fragment", [
    ({"client": "c", "seq": 0, "seeds": [1, 2], "tasks": [None]}, "1 entries for 2 envs"),
    ({"client": "c", "seq": 0, "seeds": [-1], "tasks": [None]}, "outside"),
    ({"client": "c", "seq": 0, "seeds": [1.5], "tasks": [None]}, "must be an integer"),
    ({"client": "c", "seq": 0, "seeds": [], "tasks": []}, "hold 1 to"),
    ({"client": "c", "seq": 0, "seeds": [0], "tasks": [{"stump_height": math.nan}]}, "finite"),
    ({"client": "c", "seq": 0, "seeds": [0], "tasks": [{}]}, "1 to 32 parameters"),
    ({"client": "c", "seq": 0, "seeds": [0], "tasks": [[1.0, 2.0]]}, "must be a map"),
])
def test_bad_reset_requests_are_rejected(body, fragment):
    with pytest.raises(BadRequest, match=fragment):
        EnvResetRequest.decode(raw({"v": 1, **body}))


def test_other_versions_are_a_version_mismatch():
    with pytest.raises(VersionMismatch) as info:
        EnvStepRequest.decode(raw({"v": 2, "client": "c", "seq": 0, "actions": arr((1, 2))}))
    assert info.value.code is ErrorCode.VERSION_MISMATCH
    with pytest.raises(BadRequest):
        EnvSpecRequest.decode(raw({"v": 1, "op": "spec"}))


def test_spec_reply_checks_bounds_and_modes():
    good = EnvSpec("w", "e", "b", 1, BoxSpec((1,), [0.0], [1.0]), BoxSpec((1,), [-1.0], [1.0]), 10, []).encode()
    obj = msgpack.unpackb(good)
    for change, fragment in [({"autoreset_mode": "same_step"}, "autoreset_mode"),
                             ({"action": {"shape": [2], "low": [0.0], "high": [1.0], "dtype": "float32"}}, "2 values"),
                             ({"action": {"shape": [1], "low": [2.0], "high": [1.0], "dtype": "float32"}}, "exceeds"),
                             ({"action": {"shape": [1], "low": [math.nan], "high": [1.0], "dtype": "float32"}}, "NaN"),
                             ({"action": {"shape": [1], "low": [0.0], "high": [1.0], "dtype": "int8"}}, "one of")]:
        with pytest.raises(BadRequest, match=fragment):
            EnvSpec.decode(raw({**obj, **change}))


def test_task_to_wire_converts_numpy_numbers_and_rejects_the_rest():
    assert task_to_wire({"stump_height": np.float32(1.5), "obstacle_spacing": np.int64(2)}) == {
        "stump_height": 1.5, "obstacle_spacing": 2.0}
    assert task_to_wire(None) is None
    with pytest.raises(BadRequest):
        task_to_wire([1.0, 2.0])
    with pytest.raises(BadRequest):
        task_to_wire({"stump_height": math.inf})
