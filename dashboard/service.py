"""The running dashboard: a store fed by the bus and/or run logs, served by uvicorn.

:class:`Dashboard` wires the parts together: it loads the run dirs it is given into the store,
starts a :class:`dashboard.bus.BusWatcher` when it has endpoints to connect to, re-evaluates the
curricula's statuses once a second, and runs the web app (:func:`dashboard.server.create_app`) on
``host:port``.  ``start()`` runs the web server on a thread and returns once it accepts
connections; ``stop()`` (or leaving ``with``) stops it and closes the zenoh session, which the
interpreter needs to exit.  The CLI waits in between with ``wait()``, which ``request_stop()`` (its
signal handler) ends.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path
from typing import Any, Sequence

import uvicorn

from protocol.session import SessionOptions

from .bus import BusWatcher
from .runs import load_runs
from .server import create_app
from .store import DEFAULT_HISTORY, DashboardStore

log = logging.getLogger("tma.dashboard")


class Dashboard:
    def __init__(self, *, connect: Sequence[str] = (), namespace: str | None = None, root: str = "tma",
                 run_dirs: Sequence[str | Path] = (), host: str = "127.0.0.1", port: int = 8050,
                 history: int = DEFAULT_HISTORY, session_options: SessionOptions | None = None):
        self.host, self.port = host, port
        self.run_dirs = [Path(p) for p in run_dirs]
        self.session_options = session_options or (SessionOptions(connect=list(connect), namespace=namespace)
                                                   if connect else None)
        source: dict[str, Any] = {"runs": [str(p) for p in self.run_dirs]}
        if self.session_options is not None:
            source.update(connect=list(self.session_options.connect), namespace=self.session_options.namespace,
                          root=root)
        self.store = DashboardStore(history, source)
        self.root = root
        self.bus: BusWatcher | None = None
        self._closing = threading.Event()
        self._ticker: threading.Thread | None = None
        self._server: uvicorn.Server | None = None
        self._server_thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    # ------------------------------------------------------------------------------ lifecycle

    def _start_sources(self) -> None:
        for run_dir in self.run_dirs:
            runs = load_runs(run_dir)
            if not runs:
                log.warning("no run (a dir holding log.jsonl) at or below %s", run_dir)
            for header, frames in runs:
                self.store.add_run(header, frames)
        if self.session_options is not None:
            self.bus = BusWatcher(self.store, self.session_options, self.root).start()
        self._ticker = threading.Thread(target=self._tick_loop, name="tma-dashboard-tick", daemon=True)
        self._ticker.start()

    def _make_server(self) -> uvicorn.Server:
        config = uvicorn.Config(create_app(self.store, self._closing), host=self.host, port=self.port,
                                log_level="warning", lifespan="off", timeout_graceful_shutdown=2)
        return uvicorn.Server(config)

    def start(self, timeout: float = 20.0) -> "Dashboard":
        """Serve on a background thread; returns once the server accepts connections."""
        try:
            self._start_sources()
            self._server = self._make_server()
            self._server_thread = threading.Thread(target=self._server.run, name="tma-dashboard-http", daemon=True)
            self._server_thread.start()
            deadline = time.monotonic() + timeout
            while not self._server.started:
                if not self._server_thread.is_alive() or time.monotonic() > deadline:
                    raise RuntimeError(f"the dashboard's web server did not start on {self.host}:{self.port}")
                time.sleep(0.02)
        except BaseException:
            self.stop()
            raise
        return self

    def wait(self, timeout: float | None = None) -> bool:
        """Block until :meth:`request_stop` (or ``timeout``); True once stopping."""
        return self._closing.wait(timeout)

    def request_stop(self) -> None:
        """Ask :meth:`wait` to return (safe from a signal handler)."""
        self._closing.set()

    def stop(self) -> None:
        """Stop the web server, the ticker and the bus watcher (idempotent)."""
        self._closing.set()
        if self._server is not None:
            self._server.should_exit = True
        if self._server_thread is not None:
            self._server_thread.join(timeout=10)
            self._server_thread = None
        if self._ticker is not None:
            self._ticker.join(timeout=3)
            self._ticker = None
        if self.bus is not None:
            self.bus.stop()
            self.bus = None

    def __enter__(self) -> "Dashboard":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()

    def _tick_loop(self) -> None:
        while not self._closing.wait(1.0):
            try:
                self.store.tick()
            except Exception:
                log.exception("status tick failed")
