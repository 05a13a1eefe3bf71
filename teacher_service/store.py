"""On-disk state of a daemon: per curriculum a config, an append-only event log and snapshots.

Layout under the state directory::

    curricula/<name>/config.msgpack        the CreateSpec (written once, atomically)
    curricula/<name>/log-<segment>.bin     framed events: <u32 length><u32 crc32><msgpack event>
    curricula/<name>/snapshot.msgpack      {"segment": k, "state": ...}: state before segment k
    deleted/<name>-<time>/                 a deleted curriculum's files, kept (no data is lost)

An event is appended with a single ``write`` on an unbuffered descriptor before the daemon replies,
so an acknowledged event survives the death of the process; ``fsync="always"`` also survives a
machine crash.  A snapshot is written to a temporary file and renamed into place; the log then
continues in a new segment, and old segments are kept (the complete history stays auditable).
A torn record at the end of the last segment (a crash mid-write, never acknowledged) is cut off.
"""

from __future__ import annotations

import os
import struct
import time
import zlib
from pathlib import Path
from typing import Any, Iterator

import msgpack

from protocol.files import fsync_dir, write_atomically

from .state import pack_state, unpack_state

_HEADER = struct.Struct("<II")
FSYNC_POLICIES = ("never", "always")


def read_records(path: Path, truncate_torn_tail: bool = False) -> Iterator[dict[str, Any]]:
    """Yield the events of one log segment; a torn or corrupt tail ends the segment."""
    data = path.read_bytes()
    offset = 0
    while offset + _HEADER.size <= len(data):
        length, crc = _HEADER.unpack_from(data, offset)
        start = offset + _HEADER.size
        payload = data[start:start + length]
        if len(payload) < length or zlib.crc32(payload) != crc:
            break
        yield msgpack.unpackb(payload, raw=False, strict_map_key=False)
        offset = start + length
    if offset < len(data) and truncate_torn_tail:
        with open(path, "r+b") as f:
            f.truncate(offset)


class CurriculumStore:
    """The files of one curriculum."""

    def __init__(self, directory: Path, fsync: str = "never"):
        if fsync not in FSYNC_POLICIES:
            raise ValueError(f"fsync policy must be one of {FSYNC_POLICIES}, got {fsync!r}")
        self.directory = directory
        self.fsync = fsync == "always"
        self._fd: int | None = None
        self.segment = 0

    # ----------------------------------------------------------------------------- lifecycle

    def create(self, config: dict[str, Any]) -> None:
        self.directory.mkdir(parents=True, exist_ok=True)
        write_atomically(self.directory / "config.msgpack", msgpack.packb(config, use_bin_type=True))
        self._open_segment(0)

    def read_config(self) -> dict[str, Any]:
        return msgpack.unpackb((self.directory / "config.msgpack").read_bytes(), raw=False, strict_map_key=False)

    def load(self) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
        """(snapshot state or None, events logged after it) and reopen the log for appending."""
        snapshot_path = self.directory / "snapshot.msgpack"
        state, segment = None, 0
        if snapshot_path.exists():
            snap = unpack_state(snapshot_path.read_bytes())
            state, segment = snap["state"], int(snap["segment"])
        segments = self.segments()
        last = segments[-1] if segments else segment
        events: list[dict[str, Any]] = []
        for k in segments:
            if k >= segment:
                events.extend(read_records(self._segment_path(k), truncate_torn_tail=(k == last)))
        self._open_segment(max(last, segment))
        return state, events

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    # ----------------------------------------------------------------------------- writing

    def append(self, event: dict[str, Any]) -> None:
        payload = msgpack.packb(event, use_bin_type=True)
        os.write(self._fd, _HEADER.pack(len(payload), zlib.crc32(payload)) + payload)
        if self.fsync:
            os.fsync(self._fd)

    def snapshot(self, state: dict[str, Any]) -> None:
        """Persist ``state`` (the state after every event logged so far); the log moves to a new segment."""
        next_segment = self.segment + 1
        write_atomically(self.directory / "snapshot.msgpack", pack_state({"segment": next_segment, "state": state}))
        self._open_segment(next_segment)

    # ----------------------------------------------------------------------------- history

    def segments(self) -> list[int]:
        return sorted(int(p.stem.split("-")[1]) for p in self.directory.glob("log-*.bin"))

    def all_events(self) -> list[dict[str, Any]]:
        """Every event ever logged, oldest first (for audits and tests)."""
        return [e for k in self.segments() for e in read_records(self._segment_path(k))]

    def _segment_path(self, k: int) -> Path:
        return self.directory / f"log-{k:06d}.bin"

    def _open_segment(self, k: int) -> None:
        self.close()
        self.segment = k
        self._fd = os.open(self._segment_path(k), os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        if self.fsync:
            fsync_dir(self.directory)


class DaemonStore:
    """The state directory of a daemon: one CurriculumStore per curriculum."""

    def __init__(self, root: Path, fsync: str = "never"):
        self.root = Path(root)
        self.fsync = fsync
        (self.root / "curricula").mkdir(parents=True, exist_ok=True)

    def curriculum(self, name: str) -> CurriculumStore:
        return CurriculumStore(self.root / "curricula" / name, self.fsync)

    def existing(self) -> list[str]:
        return sorted(p.name for p in (self.root / "curricula").iterdir()
                      if p.is_dir() and (p / "config.msgpack").exists())

    def retire(self, name: str) -> Path:
        """Move a deleted curriculum's files aside (kept, never erased)."""
        target = self.root / "deleted" / f"{name}-{time.strftime('%Y%m%dT%H%M%S')}-{time.monotonic_ns() % 10**6}"
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(self.root / "curricula" / name, target)
        return target
