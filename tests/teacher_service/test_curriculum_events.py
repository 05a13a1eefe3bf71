"""The curriculum's event API, the whole surface its hosts (the daemon, LocalTeacher) use: event
builders, value-request views, and bad requests raised as protocol errors."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.errors import ErrorCode, InvalidConfig, UnknownTask, UnknownTeacher
from protocol.messages import CreateSpec, EpisodeReport, StepRecord
from teacher_service.curriculum import Curriculum, CurriculumConfigError


def test_a_steps_event_carries_plain_floats_whatever_the_records_held():
    records = [StepRecord(3, 1.5, False, np.array([0.25, 2.0], dtype=np.float32)), StepRecord(3, -1.0, True)]
    event = Curriculum.steps_event("learner", 7, records)
    assert event == {"op": "steps", "client": "learner", "seq": 7, "records": [
        {"task_id": 3, "reward": 1.5, "done": False, "obs": [0.25, 2.0]},
        {"task_id": 3, "reward": -1.0, "done": True, "obs": None}]}
    assert all(type(v) is float for v in event["records"][0]["obs"])


def test_a_values_event_names_no_client_when_no_student_answered():
    assert Curriculum.values_event(2, [1, 2.5], "s") == {"op": "values", "update": 2, "values": [1.0, 2.5],
                                                         "client": "s"}
    assert Curriculum.values_event(2, None, "s") == {"op": "values", "update": 2, "values": None, "client": None}


def test_teachers_without_steps_never_wait_for_values_or_deferred_results():
    curriculum = Curriculum("c", CreateSpec("random", "stump_tracks", "none", seed=1))
    [(task_id, _)] = curriculum.apply(curriculum.sample_event("a", 0, 1)[1])
    curriculum.apply(curriculum.report_event("a", 0, [EpisodeReport(task_id, 1.0, None, 10)]))
    assert curriculum.value_request_id() is None and curriculum.value_request() is None
    assert curriculum.blocking_result(1) is None
    assert curriculum.requires == ()


def test_the_value_request_id_is_the_update_the_teacher_waits_for():
    pytest.importorskip("torch")
    spec = CreateSpec("spdl", "stump_tracks", "none", {"n_offset": 100, "n_step": 10**6, "value_wait": 50,
                                                       "train_lag": 0}, seed=3)
    curriculum = Curriculum("c", spec)
    for seq in range(3):
        [(task_id, _)] = curriculum.apply(curriculum.sample_event("a", seq, 1)[1])
        curriculum.apply(curriculum.steps_event("a", seq, [StepRecord(task_id, 1.0, k == 49, [0.0, 1.0] if k == 0
                                                                      else None) for k in range(50)]))
        curriculum.apply(curriculum.report_event("a", seq, [EpisodeReport(task_id, 1.0, None, 50)]))
    update = curriculum.value_request_id()
    assert update == 1 and curriculum.value_request()["update"] == update
    curriculum.apply(curriculum.values_event(update, None, None))
    assert curriculum.value_request_id() is None


def test_bad_requests_are_protocol_errors():
    curriculum = Curriculum("c", CreateSpec("random", "stump_tracks", "none", seed=1))
    with pytest.raises(UnknownTask) as info:
        curriculum.report_event("a", 0, [EpisodeReport(5, 1.0, None, 10)])
    assert info.value.code is ErrorCode.UNKNOWN_TASK and "never sampled" in info.value.message
    with pytest.raises(CurriculumConfigError) as bad_teacher:
        Curriculum("c", CreateSpec("no_such_teacher", "stump_tracks", "none"))
    assert isinstance(bad_teacher.value.protocol_error(), UnknownTeacher)
    with pytest.raises(CurriculumConfigError) as bad_level:
        Curriculum("c", CreateSpec("random", "no_such_space", "none"))
    error = bad_level.value.protocol_error()
    assert isinstance(error, InvalidConfig) and error.message == str(bad_level.value)
