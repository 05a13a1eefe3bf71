"""The dashboard's side of the bus: the monitor stream, daemon liveliness, curriculum descriptions.

:class:`BusWatcher` opens one zenoh session (explicit loopback config, like every service here) and

* subscribes to every curriculum's ``monitor`` key, decoding each message with
  :class:`protocol.messages.MonitorMessage` into the store;
* subscribes to the daemons' liveliness tokens (with history, so daemons already up are seen),
  which tells the store when a daemon goes away and comes back;
* asks a curriculum it has not described yet (or one now served by another daemon) for its
  ``describe`` reply, from its own thread: never from a zenoh callback, which must not block.

It only listens and describes: it never creates, samples or reports, so it changes no curriculum.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from typing import Any

import zenoh

from protocol.errors import TeacherError
from protocol.keys import Keys
from protocol.messages import ControlRequest, MonitorMessage, decode_reply
from protocol.session import SessionOptions, open_session

from .store import DashboardStore

log = logging.getLogger("tma.dashboard.bus")


class BusWatcher:
    def __init__(self, store: DashboardStore, options: SessionOptions, root: str = "tma",
                 describe_timeout_s: float = 2.0):
        self.store = store
        self.options = options
        self.keys = Keys(root)
        self.describe_timeout_s = describe_timeout_s
        self._session: zenoh.Session | None = None
        self._declared: list[Any] = []
        self._asks: queue.Queue[str | None] = queue.Queue()
        self._asked: set[str] = set()
        self._asked_lock = threading.Lock()
        self._thread: threading.Thread | None = None

    def start(self) -> "BusWatcher":
        self._session = open_session(self.options)
        s = self._session
        try:
            self._thread = threading.Thread(target=self._describe_loop, name="tma-dashboard-describe", daemon=True)
            self._thread.start()
            self._declared = [
                s.declare_subscriber(self.keys.teacher_any("monitor"), self._on_monitor),
                s.liveliness().declare_subscriber(self.keys.alive_teacher_any(), self._on_alive, history=True),
            ]
        except BaseException:
            self.stop()
            raise
        return self

    def stop(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        if self._thread is not None:
            self._asks.put(None)
            self._thread.join(timeout=self.describe_timeout_s + 2)
            self._thread = None
        for declared in reversed(self._declared):
            try:
                declared.undeclare()
            except Exception:  # already gone with the session
                pass
        self._declared = []
        if self._session is not None:
            self._session.close()
            self._session = None

    def __enter__(self) -> "BusWatcher":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    # ------------------------------------------------------------------------------ callbacks

    def _on_monitor(self, sample: zenoh.Sample) -> None:
        try:
            message = MonitorMessage.decode(sample.payload.to_bytes())
        except TeacherError as exc:
            self.store.bad_messages += 1
            log.warning("ignored a monitor message on %s: %s", sample.key_expr, exc)
            return
        try:
            if self.store.on_monitor(message):
                self._ask(message.curriculum)
        except Exception:
            log.exception("monitor message of %s could not be shown", message.curriculum)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        daemon_id = str(sample.key_expr).rsplit("/", 1)[-1]
        self.store.on_daemon(daemon_id, sample.kind == zenoh.SampleKind.PUT, time.time())

    # ------------------------------------------------------------------------------ descriptions

    def _ask(self, name: str) -> None:
        with self._asked_lock:
            if name in self._asked:
                return
            self._asked.add(name)
        self._asks.put(name)

    def _describe_loop(self) -> None:
        while True:
            name = self._asks.get()
            if name is None:
                return
            try:
                description = self._describe(name)
                if description is not None:
                    self.store.on_description(name, description)
            except Exception:
                log.exception("describing curriculum %s failed", name)
            finally:
                with self._asked_lock:  # not described: the next monitor message asks again
                    self._asked.discard(name)

    def _describe(self, name: str) -> dict[str, Any] | None:
        session = self._session
        if session is None:
            return None
        for reply in session.get(self.keys.teacher(name, "control"), payload=ControlRequest("describe").encode(),
                                 timeout=self.describe_timeout_s):
            if reply.ok is not None:
                try:
                    return decode_reply(reply.ok.payload.to_bytes(), "describe", ("space", "teacher", "stats"))
                except TeacherError as exc:
                    log.warning("bad describe reply for %s: %s", name, exc)
                    return None
        return None
