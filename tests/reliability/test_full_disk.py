"""A full state directory (a real 256 KiB tmpfs, filled up): the daemon acknowledges nothing it could
not log, applies nothing it did not log, keeps serving, resumes by itself once space is back, and
its log stays whole (no torn record, no event after a failed one)."""

from __future__ import annotations

import errno
import os
import struct
import subprocess
from pathlib import Path

import pytest

from protocol import TeacherClient
from protocol.errors import InternalError
from protocol.messages import CreateSpec
from teacher_service.curriculum import Curriculum
from teacher_service.launcher import DaemonProcess, free_tcp_port
from teacher_service.store import CurriculumStore, DaemonStore

SPEC = CreateSpec("random", "stump_tracks", "low", seed=2)


@pytest.fixture
def small_disk(tmp_path: Path):
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(disk)], capture_output=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here: {mounted.stderr.decode(errors='replace').strip()}")
    try:
        yield disk
    finally:
        subprocess.run(["umount", "-l", str(disk)], check=False)


def fill(disk: Path) -> Path:
    """Write a filler file until the filesystem is full; returns it."""
    filler = disk / "filler"
    with open(filler, "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\xa5" * 4096)
        except OSError as exc:
            assert exc.errno == errno.ENOSPC
    return filler


def assert_whole_records(directory: Path) -> None:
    """Every log segment ends exactly at the end of a record whose CRC holds."""
    import zlib

    for path in sorted(directory.glob("log-*.bin")):
        data, offset = path.read_bytes(), 0
        while offset < len(data):
            length, crc = struct.unpack_from("<II", data, offset)
            payload = data[offset + 8:offset + 8 + length]
            assert len(payload) == length and zlib.crc32(payload) == crc, f"torn record in {path} at {offset}"
            offset += 8 + length


def test_the_store_cuts_what_a_failed_append_wrote(small_disk: Path):
    store = CurriculumStore(small_disk / "curricula" / "c")
    store.create(SPEC.to_wire())
    fill(small_disk)
    big = {"op": "steps", "client": "a", "seq": 0, "records": [{"obs": [0.5] * 200}] * 10}  # > one page
    appended = 0
    with pytest.raises(OSError) as info:
        for seq in range(100_000):
            store.append({**big, "seq": seq})
            appended += 1
    assert info.value.errno == errno.ENOSPC
    assert_whole_records(store.directory)
    (small_disk / "filler").unlink()
    store.append({**big, "seq": appended})
    store.close()
    assert [e["seq"] for e in CurriculumStore(store.directory).all_events()] == list(range(appended + 1))


def test_a_full_state_dir_refuses_events_then_resumes_without_restart(small_disk: Path, tmp_path: Path,
                                                                        namespace: str):
    daemon = DaemonProcess(free_tcp_port(), small_disk, namespace=namespace, log_path=tmp_path / "daemon.log",
                           extra_args=["--snapshot-every", "1000000"]).start()
    try:
        with TeacherClient("full", connect=daemon.endpoint, namespace=namespace, retry_deadline=20) as client:
            client.wait_until_ready(30)
            client.create(SPEC.teacher, SPEC.space, SPEC.expert_knowledge, seed=SPEC.seed)
            filler = fill(small_disk)
            acknowledged, refused, buffered = 0, None, 0
            while refused is None and acknowledged < 100_000:
                try:
                    task = client.sample_task()
                except InternalError as exc:
                    refused = exc
                    break
                try:
                    client.report_episode(task, 50.0, length=3)
                    acknowledged += 1
                except InternalError as exc:
                    refused, buffered = exc, client.buffered_reports  # kept for the next flush: nothing is lost
            assert refused is not None, "the disk never filled up"
            message = str(refused)
            assert "could not log the event" in message and "No space left on device" in message
            assert f"state dir {small_disk}" in message and "nothing was applied" in message
            stats = client.stats()  # still served: not faulted
            assert stats["episodes"] == acknowledged
            assert stats["samples"] - stats["episodes"] == stats["pending"]
            with pytest.raises(InternalError, match="could not log the event"):
                for _ in range(3):  # the page the log was filling may take a sample or two more
                    client.sample_task()
            assert client.stats()["episodes"] == acknowledged

            filler.unlink()  # space is back: the same daemon acknowledges again
            if buffered:
                assert buffered == 1
                client.flush()  # the refused report was not applied, so its task is still pending
                acknowledged += 1
            for _ in range(20):
                client.report_episode(client.sample_task(), 60.0, length=3)
                acknowledged += 1
            assert client.stats()["episodes"] == acknowledged
            digest = client.snapshot()
            daemon.kill()
            assert_whole_records(small_disk / "curricula" / "full")
            daemon.start()
            client.wait_until_ready(30)
            assert client.snapshot() == digest and client.stats()["episodes"] == acknowledged
    finally:
        daemon.kill()
    replayed = Curriculum("full", SPEC)
    for event in DaemonStore(small_disk).curriculum("full").all_events():
        replayed.apply(event)
    assert replayed.digest() == digest
    assert "could not log" in (tmp_path / "daemon.log").read_text()
    assert not os.path.exists(small_disk / "filler")
