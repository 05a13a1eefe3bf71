"""On-disk state of a daemon: per curriculum a config, an append-only event log and snapshots.

Layout under the state directory::

    curricula/<name>/config.msgpack          the CreateSpec (written once, atomically)
    curricula/<name>/log-<segment>.bin       framed events: <u32 length><u32 crc32><msgpack event>
    curricula/<name>/snapshot.msgpack        the latest snapshot: {"segment": k, "state": ...}
    curricula/<name>/snapshot.prev.msgpack   the snapshot before it
    deleted/<name>-<time>/                   a deleted curriculum's files, kept (no data is lost)

A snapshot holds the state after every event of the segments before ``k``; restoring it replays
segments ``k`` and later, so a snapshot and the log never overlap and never leave a gap.  A
snapshot file is ``TMASNAP1<u32 length><u32 crc32><pack_state payload>`` (files without the magic,
from older daemons, are read as a bare payload).

Appending: an event is written with ``write`` on an unbuffered descriptor (all of it, or the call
raises) before the daemon replies, so an acknowledged event survives the death of the process;
``fsync="always"`` also survives a machine crash.  When a write fails (``OSError``: a full or
read-only disk, an I/O error) whatever part of the record reached the file is cut off before the
call raises, or, if the disk refuses even that, before the next append: a record that was not
acknowledged is never followed by one that was.  A torn record at the end of the last segment (a
crash mid-write, never acknowledged) is cut off on restore.

Snapshots: :meth:`CurriculumStore.begin_snapshot` starts a new segment (with the state taken at the
same moment, under the caller's lock) and :meth:`CurriculumStore.write_snapshot` writes the file
later, from any one thread: packed in pieces (``pack_state_pieces``) into a temporary file,
fsynced, then the latest snapshot becomes the previous one and the new file the latest.
Retention: the two latest snapshots and every log segment (the complete history stays auditable
and any snapshot can be replayed from).  Restore uses the latest snapshot that reads back whole
(length, CRC, structure); one that does not is logged (a WARNING naming the file) and moved aside
to ``<file>.unreadable-<ns>``, and with neither the log is replayed from its first segment.  A
process killed at any moment leaves files that restore exactly.
"""

from __future__ import annotations

import logging
import os
import struct
import time
import zlib
from pathlib import Path
from typing import Any, Iterator

import msgpack

from protocol.files import fsync_dir, write_atomically

from .state import pack_state_pieces, unpack_state

log = logging.getLogger("tma.teacher.daemon")

_HEADER = struct.Struct("<II")
_SNAPSHOT_MAGIC = b"TMASNAP1"
FSYNC_POLICIES = ("never", "always")
LATEST_SNAPSHOT = "snapshot.msgpack"
PREVIOUS_SNAPSHOT = "snapshot.prev.msgpack"


class SnapshotError(ValueError):
    """A snapshot file that does not read back whole."""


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


def read_snapshot(path: Path) -> tuple[int, Any]:
    """(segment, state) of a snapshot file; raises SnapshotError unless it reads back whole."""
    data = path.read_bytes()
    if data.startswith(_SNAPSHOT_MAGIC):
        start = len(_SNAPSHOT_MAGIC) + _HEADER.size
        if len(data) < start:
            raise SnapshotError("truncated header")
        length, crc = _HEADER.unpack_from(data, len(_SNAPSHOT_MAGIC))
        data = data[start:]
        if len(data) != length:
            raise SnapshotError(f"{len(data)} payload bytes, the header says {length}")
        if zlib.crc32(data) != crc:
            raise SnapshotError("CRC mismatch")
    try:
        snap = unpack_state(data)
        return int(snap["segment"]), snap["state"]
    except Exception as exc:  # garbage decodes to anything, or fails anywhere
        raise SnapshotError(f"undecodable: {type(exc).__name__}: {exc}") from None


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        if n <= 0:
            raise OSError(f"write returned {n}")
        view = view[n:]


class CurriculumStore:
    """The files of one curriculum.  Appends and :meth:`begin_snapshot` come from one thread at a
    time (the daemon's lock); :meth:`write_snapshot` from one thread at a time, any."""

    def __init__(self, directory: Path, fsync: str = "never"):
        if fsync not in FSYNC_POLICIES:
            raise ValueError(f"fsync policy must be one of {FSYNC_POLICIES}, got {fsync!r}")
        self.directory = directory
        self.fsync = fsync == "always"
        self._fd: int | None = None
        self._size = 0  # bytes of whole records in the open segment
        self._failed_write = False  # a failed append may have left part of a record after _size
        self.segment = 0

    @property
    def state_dir(self) -> Path:
        """The daemon's state directory (``<state dir>/curricula/<name>`` is this store's)."""
        return self.directory.parent.parent

    # ----------------------------------------------------------------------------- lifecycle

    def create(self, config: dict[str, Any]) -> None:
        self.directory.mkdir(parents=True, exist_ok=True)
        write_atomically(self.directory / "config.msgpack", msgpack.packb(config, use_bin_type=True))
        self._open_segment(0)

    def read_config(self) -> dict[str, Any]:
        return msgpack.unpackb((self.directory / "config.msgpack").read_bytes(), raw=False, strict_map_key=False)

    def load(self) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
        """(snapshot state or None, events logged after it) and reopen the log for appending."""
        state, segment = None, 0
        tried = []
        for name in (LATEST_SNAPSHOT, PREVIOUS_SNAPSHOT):
            path = self.directory / name
            if not path.exists():
                continue
            try:
                segment, state = read_snapshot(path)
                break
            except (SnapshotError, OSError) as exc:
                tried.append(path)
                # Moved aside (kept for inspection) so that the next snapshot does not make it the previous one.
                aside = path.with_name(f"{path.name}.unreadable-{time.time_ns()}")
                try:
                    os.replace(path, aside)
                    moved = f"moved to {aside.name}"
                except OSError as move_error:
                    moved = f"left in place: {move_error}"
                log.warning("snapshot %s is unreadable (%s; %s); restoring from an older snapshot and the log "
                            "after it", path, exc, moved)
        if tried:
            log.warning("curriculum %s restores from %s and log segments %d onwards", self.directory.name,
                        "no snapshot" if state is None else f"the snapshot of segment {segment}", segment)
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
            try:
                self._cut_failed_write()
            except OSError:
                pass  # left at the end of the segment, where restore cuts (or stops at) it
            os.close(self._fd)
            self._fd = None

    # ----------------------------------------------------------------------------- writing

    def append(self, event: dict[str, Any]) -> None:
        """Log one event, whole; raises OSError, with nothing of it left in the log, if the disk refuses."""
        payload = msgpack.packb(event, use_bin_type=True)
        record = _HEADER.pack(len(payload), zlib.crc32(payload)) + payload
        self._cut_failed_write()
        try:
            _write_all(self._fd, record)
            if self.fsync:
                os.fsync(self._fd)
        except OSError:
            self._failed_write = True
            try:
                self._cut_failed_write()
            except OSError:
                pass  # cut before the next append, which fails until it can be
            raise
        self._size += len(record)

    def begin_snapshot(self) -> int:
        """Start a new log segment for the events after the state being snapshotted now; returns the
        segment to give :meth:`write_snapshot` with that state.  Raises OSError (the log then goes
        on in the current segment) if the new segment cannot be created."""
        self._open_segment(self.segment + 1)
        return self.segment

    def write_snapshot(self, segment: int, state: Any) -> None:
        """Write the snapshot of ``state`` (the state when :meth:`begin_snapshot` returned
        ``segment``) and make it the latest, the latest before it the previous one."""
        latest = self.directory / LATEST_SNAPSHOT
        tmp = latest.with_name(latest.name + ".tmp")
        try:
            with open(tmp, "wb") as f:
                f.write(_SNAPSHOT_MAGIC + _HEADER.pack(0, 0))  # rewritten once the payload is known
                length, crc = 0, 0
                for piece in pack_state_pieces({"segment": segment, "state": state}):
                    f.write(piece)
                    length, crc = length + len(piece), zlib.crc32(piece, crc)
                f.seek(len(_SNAPSHOT_MAGIC))
                f.write(_HEADER.pack(length, crc))
                f.flush()
                os.fsync(f.fileno())
            if latest.exists():
                os.replace(latest, self.directory / PREVIOUS_SNAPSHOT)
            os.replace(tmp, latest)  # killed in between: only the previous one is there, and it restores
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
        fsync_dir(self.directory)

    def snapshot(self, state: dict[str, Any]) -> None:
        """Persist ``state`` (the state after every event logged so far) now, in this thread."""
        self.write_snapshot(self.begin_snapshot(), state)

    def _cut_failed_write(self) -> None:
        if self._failed_write:
            os.ftruncate(self._fd, self._size)
            self._failed_write = False

    # ----------------------------------------------------------------------------- history

    def segments(self) -> list[int]:
        return sorted(int(p.stem.split("-")[1]) for p in self.directory.glob("log-*.bin"))

    def all_events(self) -> list[dict[str, Any]]:
        """Every event ever logged, oldest first (for audits and tests)."""
        return [e for k in self.segments() for e in read_records(self._segment_path(k))]

    def _segment_path(self, k: int) -> Path:
        return self.directory / f"log-{k:06d}.bin"

    def _open_segment(self, k: int) -> None:
        fd = os.open(self._segment_path(k), os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        try:
            size = os.fstat(fd).st_size
            if self.fsync:
                fsync_dir(self.directory)
        except OSError:
            os.close(fd)
            raise
        self.close()
        self._fd, self._size, self.segment = fd, size, k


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
