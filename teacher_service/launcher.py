"""Start a teacher daemon as a separate process and wait until it serves (demo, tests, perf).

The daemon prints ``teacher daemon <id> ready`` on stdout once its queryables and liveliness token
are declared; its logs go to a file (``log_path``) so that nothing blocks on a full pipe.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Sequence


def free_tcp_port() -> int:
    """A loopback TCP port that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DaemonProcess:
    def __init__(self, port: int, state_dir: str | Path | None, namespace: str | None = None,
                 daemon_id: str | None = None, extra_args: Sequence[str] = (), log_path: str | Path | None = None,
                 env: dict[str, str] | None = None):
        self.port = port
        self.endpoint = f"tcp/127.0.0.1:{port}"
        self.state_dir = state_dir
        self.namespace = namespace
        self.daemon_id = daemon_id
        self.extra_args = list(extra_args)
        self.log_path = Path(log_path) if log_path else None
        self.env = env
        self.process: subprocess.Popen | None = None

    def command(self) -> list[str]:
        cmd = [sys.executable, "-m", "tma", "teacher", "serve", "--listen", self.endpoint, "--log-level", "WARNING"]
        cmd += ["--state-dir", str(self.state_dir)] if self.state_dir is not None else ["--ephemeral"]
        if self.namespace:
            cmd += ["--namespace", self.namespace]
        if self.daemon_id:
            cmd += ["--daemon-id", self.daemon_id]
        return cmd + self.extra_args

    def start(self, timeout: float = 30.0) -> "DaemonProcess":
        log = open(self.log_path, "ab") if self.log_path else subprocess.DEVNULL
        env = {**os.environ, **(self.env or {})}
        env.setdefault("OMP_NUM_THREADS", "1")
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        self.process = subprocess.Popen(self.command(), stdout=subprocess.PIPE, stderr=log, env=env)
        if log is not subprocess.DEVNULL:
            log.close()
        deadline = time.monotonic() + timeout
        assert self.process.stdout is not None
        while True:
            line = self.process.stdout.readline().decode(errors="replace")
            if "ready" in line:
                return self
            if self.process.poll() is not None or time.monotonic() > deadline:
                code = self.process.poll()
                self.kill()
                where = f"; see {self.log_path}" if self.log_path else ""
                raise RuntimeError(f"teacher daemon did not become ready (exit code {code}){where}")

    def kill(self) -> None:
        """SIGKILL: the daemon gets no chance to clean up (for crash tests)."""
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait()

    def terminate(self, timeout: float = 20.0) -> int:
        """SIGTERM and wait for a clean exit; returns the exit code."""
        if self.process is None:
            return 0
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode

    def __enter__(self) -> "DaemonProcess":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.terminate()
