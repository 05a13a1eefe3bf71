"""One curriculum as the daemon hosts it: the curriculum, its store, and what the daemon tracks of it.

:class:`HostedCurriculum` is where an event is logged before it is applied (the daemon's one write
path), where a teacher bug marks the curriculum faulted (it is then no longer served: its state may
be half-updated), where the snapshot policy lives, and where the monitor stream's per-curriculum
cursor and active clients are kept.  Not thread-safe: the daemon calls it with its lock held.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from protocol.errors import InternalError
from protocol.messages import MonitorMessage

from .curriculum import Curriculum
from .store import CurriculumStore

log = logging.getLogger("tma.teacher.daemon")

CLIENT_ACTIVE_S = 10.0  # a client counts as active in monitor messages this long after its last request


class HostedCurriculum:
    """A curriculum with its store (None when the daemon runs without a state directory)."""

    def __init__(self, curriculum: Curriculum, store: CurriculumStore | None):
        self.curriculum = curriculum
        self.store = store
        self.events_since_snapshot = 0
        self.faulted: str | None = None
        self.monitored_episodes = 0  # episodes already covered by a monitor message's reports
        self.clients_seen: dict[str, float] = {}  # client id -> monotonic time of its last request

    @property
    def name(self) -> str:
        return self.curriculum.name

    def seen(self, client: str) -> None:
        self.clients_seen[client] = time.monotonic()

    def record(self, event: dict[str, Any]) -> Any:
        """Log ``event``, then apply it; returns what :meth:`Curriculum.apply` returns."""
        if self.store is not None:
            self.store.append(event)
        self.events_since_snapshot += 1
        try:
            return self.curriculum.apply(event)
        except Exception as exc:  # a teacher bug: state may be half-updated, so stop serving it
            self.faulted = f"{type(exc).__name__}: {exc}"
            log.exception("curriculum %s faulted while applying %s", self.name, event.get("op"))
            raise InternalError(f"curriculum {self.name!r} faulted: {self.faulted}") from None

    def snapshot(self) -> None:
        if self.store is not None and self.events_since_snapshot:
            self.store.snapshot(self.curriculum.state_dict())
        self.events_since_snapshot = 0

    def snapshot_if_due(self, every: int) -> None:
        if self.events_since_snapshot >= every:
            self.snapshot()

    def close(self) -> None:
        """Snapshot (unless faulted) and close the store."""
        if self.faulted is None:
            self.snapshot()
        if self.store is not None:
            self.store.close()

    def monitor_message(self, daemon_id: str, interval_s: float, samples: int) -> MonitorMessage:
        """The next monitor message: stats, teacher state, non-exploratory samples, the reports
        applied since the previous message, and the clients active lately."""
        c = self.curriculum
        active_after = time.monotonic() - max(CLIENT_ACTIVE_S, 2 * interval_s)
        self.clients_seen = {k: t for k, t in self.clients_seen.items() if t >= active_after}
        reports = c.reports_since(self.monitored_episodes)
        self.monitored_episodes = c.episodes
        return MonitorMessage(curriculum=self.name, time=time.time(), stats=c.stats(), teacher=c.teacher_state(),
                              samples=c.non_exploratory_samples(samples), daemon=daemon_id, interval=interval_s,
                              reports=reports, clients_active=len(self.clients_seen))
