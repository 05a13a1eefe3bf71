"""Snapshots off the daemon's lock: the copy taken under it, and the one thread that writes them.

Under the lock a host takes :func:`detached` of the curriculum's ``state_dict()`` (a copy no later
event can change: containers and arrays are copied, immutable values shared) and starts the new log
segment (``CurriculumStore.begin_snapshot``); :class:`SnapshotWriter` then packs and writes it
(``CurriculumStore.write_snapshot``) on its own thread, in submission order, so requests are served
while a large state is serialised and fsynced.  A daemon has one writer; :meth:`SnapshotWriter.close`
writes what was submitted, then stops the thread.  A failed write is logged (WARNING) and
reported through the returned future; the log still holds every event, so nothing is lost.

Packing a large state holds the GIL for milliseconds; CPython lets a waiting thread (a request)
take it only after its switch interval, 5 ms by default.  Creating a writer lowers the process's
interval to :data:`GIL_SWITCH_INTERVAL_S` (never raises it), so a request waits at most about that
long for the writer.
"""

from __future__ import annotations

import copy
import logging
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np

from .store import CurriculumStore

log = logging.getLogger("tma.teacher.daemon")

_IMMUTABLE = (str, bytes, int, float, bool, type(None), np.generic)
GIL_SWITCH_INTERVAL_S = 0.0005


def detached(state: Any) -> Any:
    """A copy of a state structure that shares nothing mutable with it (same types, same values)."""
    if isinstance(state, _IMMUTABLE):
        return state
    if isinstance(state, np.ndarray):
        return state.copy()
    if isinstance(state, dict):
        return {k: detached(v) for k, v in state.items()}
    if isinstance(state, list):
        return [detached(v) for v in state]
    if isinstance(state, tuple):
        return tuple(detached(v) for v in state)
    return copy.deepcopy(state)


class SnapshotWriter:
    """One thread writing snapshots, in the order they were submitted."""

    def __init__(self) -> None:
        sys.setswitchinterval(min(sys.getswitchinterval(), GIL_SWITCH_INTERVAL_S))
        self._executor: ThreadPoolExecutor | None = None

    def submit(self, store: CurriculumStore, segment: int, state: Any) -> Future:
        """Write ``state`` as ``store``'s snapshot of ``segment``; the future ends when it is on disk."""
        if self._executor is None:  # started on first use, again after close (a daemon started again)
            self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="tma-snapshots")
        future = self._executor.submit(store.write_snapshot, segment, state)
        future.add_done_callback(lambda f: _log_failure(f, store, segment))
        return future

    def close(self) -> None:
        """Write every snapshot submitted so far, then stop the thread."""
        if self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None


def _log_failure(future: Future, store: CurriculumStore, segment: int) -> None:
    exc = future.exception()
    if exc is not None:
        log.warning("could not write the snapshot of curriculum %s (segment %d) in %s: %s; the log keeps "
                    "every event, the previous snapshot stays in use", store.directory.name, segment,
                    store.directory, exc)
