"""Curriculum accounting (ids, idempotency, atomicity), event replay, and the on-disk store."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.messages import CreateSpec, EpisodeReport
from teacher_service.curriculum import Curriculum, CurriculumConfigError, UnknownTaskError
from teacher_service.store import CurriculumStore, DaemonStore, read_records

SPEC = CreateSpec("adr", "stump_tracks", "high", {"m": 3}, seed=4)


def sample(c: Curriculum, client: str, seq: int, n: int):
    tasks, event = c.sample_event(client, seq, n)
    return tasks if event is None else c.apply(event)


def report(c: Curriculum, client: str, seq: int, reports):
    event = c.report_event(client, seq, reports)
    if event is not None:
        c.apply(event)
    return event


def test_task_ids_are_unique_and_pending_until_reported():
    c = Curriculum("c", SPEC)
    tasks = sample(c, "a", 0, 4) + sample(c, "b", 0, 3)
    assert [tid for tid, _ in tasks] == list(range(7))
    report(c, "a", 0, [EpisodeReport(1, 200.0), EpisodeReport(5, 10.0)])
    assert c.stats()["episodes"] == 2 and sorted(c.pending) == [0, 2, 3, 4, 6]


def test_repeated_requests_are_idempotent():
    c = Curriculum("c", SPEC)
    first = sample(c, "a", 0, 3)
    assert sample(c, "a", 0, 3) == first and c.samples == 3
    assert report(c, "a", 0, [EpisodeReport(0, 1.0)]) is not None
    assert report(c, "a", 0, [EpisodeReport(0, 1.0)]) is None  # duplicate (client, seq)
    report(c, "a", 2, [EpisodeReport(2, 1.0)])  # out of order is fine
    assert report(c, "a", 2, [EpisodeReport(2, 1.0)]) is None
    report(c, "a", 1, [EpisodeReport(1, 1.0)])
    assert c.clients["a"].acked_below == 3 and not c.clients["a"].acked_sparse
    assert c.episodes == 3


def test_a_batch_with_an_unknown_task_changes_nothing():
    c = Curriculum("c", SPEC)
    sample(c, "a", 0, 2)
    before = c.digest()
    with pytest.raises(UnknownTaskError, match="never sampled"):
        report(c, "a", 0, [EpisodeReport(0, 1.0), EpisodeReport(99, 1.0)])
    assert c.digest() == before
    report(c, "a", 0, [EpisodeReport(0, 1.0)])
    with pytest.raises(UnknownTaskError, match="already reported"):
        report(c, "a", 1, [EpisodeReport(0, 1.0)])


def test_success_defaults_to_the_return_threshold():
    c = Curriculum("c", CreateSpec("random", "stump_tracks", "low", seed=0))
    sample(c, "a", 0, 3)
    report(c, "a", 0, [EpisodeReport(0, 231.0), EpisodeReport(1, 229.0), EpisodeReport(2, 0.0, success=True)])
    assert c.successes == 2


def test_rugged_curricula_send_mapped_params_but_teach_with_the_teachers_task():
    c = Curriculum("c", CreateSpec("random", "stump_tracks", "low", seed=0, rugged_seed=5))
    for tid, params in sample(c, "a", 0, 50):
        teacher_task, env_params = c.pending[tid]
        assert env_params == params
        assert np.allclose(c.rugged(teacher_task), params)
    assert any(not np.allclose(c.pending[t][0], c.pending[t][1]) for t in c.pending)


def test_replaying_the_events_rebuilds_the_same_state_and_future():
    live = Curriculum("c", SPEC)
    events = []
    rng = np.random.default_rng(0)
    for seq in range(200):
        tasks, event = live.sample_event("a", seq, 2)
        events.append(event)
        tasks = live.apply(event)
        reports = [EpisodeReport(tid, float(rng.uniform(-100, 300))) for tid, _ in tasks]
        event = live.report_event("a", seq, reports)
        events.append(event)
        live.apply(event)
    replayed = Curriculum("c", SPEC)
    for event in events:
        replayed.apply(event)
    assert replayed.digest() == live.digest()
    restored = Curriculum("c", SPEC)
    restored.load_state_dict(live.state_dict())
    assert restored.digest() == live.digest()
    assert sample(restored, "z", 0, 5) == sample(live, "z", 0, 5)


@pytest.mark.parametrize("spec, unknown", [
    (CreateSpec("nope", "stump_tracks"), True),
    (CreateSpec("adr", "stump_tracks", "none"), False),
    (CreateSpec("adr", "stump_tracks", "low", {"delta": -1.0}), False),
    (CreateSpec("random", "no_such_space"), False),
    (CreateSpec("random", "stump_tracks", "expert"), False),
    (CreateSpec("random", {"dims": [{"name": "x", "low": 0, "high": 1}]}, "high"), False),  # no easy point
])
def test_bad_configurations_are_reported_clearly(spec, unknown):
    with pytest.raises(CurriculumConfigError) as info:
        Curriculum("c", spec)
    assert info.value.unknown_teacher is unknown and str(info.value)


def test_store_snapshot_then_log_segments_restore(tmp_path):
    store = CurriculumStore(tmp_path / "c")
    store.create(SPEC.to_wire())
    live = Curriculum("c", SPEC)
    for seq in range(30):
        _, event = live.sample_event("a", seq, 1)
        store.append(event)
        (tid, _), = live.apply(event)
        event = live.report_event("a", seq, [EpisodeReport(tid, 250.0)])
        store.append(event)
        live.apply(event)
        if seq == 14:
            store.snapshot(live.state_dict())
    store.close()
    again = CurriculumStore(tmp_path / "c")
    state, events = again.load()
    assert len(events) == 30  # only the events after the snapshot are replayed
    restored = Curriculum("c", CreateSpec.from_wire(again.read_config()))
    restored.load_state_dict(state)
    for event in events:
        restored.apply(event)
    assert restored.digest() == live.digest()
    assert len(again.all_events()) == 60 and again.segments() == [0, 1]  # old segments are kept
    again.close()


def test_a_torn_tail_is_cut_off_and_earlier_events_survive(tmp_path):
    store = CurriculumStore(tmp_path / "c")
    store.create(SPEC.to_wire())
    for i in range(5):
        store.append({"op": "sample", "client": "a", "seq": i, "n": 1})
    store.close()
    path = tmp_path / "c" / "log-000000.bin"
    whole = path.read_bytes()
    path.write_bytes(whole + whole[:7])  # a crash mid-write of a sixth record
    state, events = CurriculumStore(tmp_path / "c").load()
    assert state is None and [e["seq"] for e in events] == [0, 1, 2, 3, 4]
    assert path.read_bytes() == whole
    corrupted = bytearray(whole)
    corrupted[-1] ^= 0xFF  # a flipped bit in the last record fails its CRC
    path.write_bytes(bytes(corrupted))
    assert [e["seq"] for e in read_records(path)] == [0, 1, 2, 3]


def test_fsync_policy_is_validated_and_retired_curricula_are_kept(tmp_path):
    with pytest.raises(ValueError, match="fsync"):
        CurriculumStore(tmp_path / "x", fsync="sometimes")
    daemon_store = DaemonStore(tmp_path, fsync="always")
    store = daemon_store.curriculum("gone")
    store.create(SPEC.to_wire())
    store.append({"op": "sample", "client": "a", "seq": 0, "n": 1})
    store.close()
    assert daemon_store.existing() == ["gone"]
    target = daemon_store.retire("gone")
    assert daemon_store.existing() == [] and (target / "log-000000.bin").stat().st_size > 0
