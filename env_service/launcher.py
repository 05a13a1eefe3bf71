"""Start an env worker as a separate process and wait until it serves (demo, tests, perf).

The worker prints ``env worker <id> ready`` on stdout once its queryables and liveliness token are
declared; its logs go to a file (``log_path``) so that nothing blocks on a full pipe.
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


class WorkerProcess:
    def __init__(self, port: int | None = None, *, body: str = "classic_bipedal", num_envs: int = 1,
                 env_name: str = "stump_tracks", namespace: str | None = None, worker_id: str | None = None,
                 extra_args: Sequence[str] = (), log_path: str | Path | None = None,
                 env: dict[str, str] | None = None):
        self.port = port if port is not None else free_tcp_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.body, self.num_envs, self.env_name = body, num_envs, env_name
        self.namespace = namespace
        self.worker_id = worker_id
        self.extra_args = list(extra_args)
        self.log_path = Path(log_path) if log_path else None
        self.env = env
        self.process: subprocess.Popen | None = None

    def command(self) -> list[str]:
        cmd = [sys.executable, "-m", "tma", "env", "serve", "--env", self.env_name, "--body", self.body,
               "--num-envs", str(self.num_envs), "--listen", self.endpoint, "--log-level", "WARNING"]
        if self.namespace:
            cmd += ["--namespace", self.namespace]
        if self.worker_id:
            cmd += ["--worker-id", self.worker_id]
        return cmd + self.extra_args

    def start(self, timeout: float = 30.0) -> "WorkerProcess":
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
                if self.worker_id is None:  # "env worker <id> ready"
                    self.worker_id = line.split()[2]
                return self
            if self.process.poll() is not None or time.monotonic() > deadline:
                code = self.process.poll()
                self.kill()
                where = f"; see {self.log_path}" if self.log_path else ""
                raise RuntimeError(f"env worker did not become ready (exit code {code}){where}")

    def kill(self) -> None:
        """SIGKILL: the worker gets no chance to clean up (for crash tests)."""
        if self.process is not None and self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        self._close_pipe()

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
        self._close_pipe()
        return self.process.returncode

    def _close_pipe(self) -> None:
        if self.process is not None and self.process.stdout is not None and not self.process.stdout.closed:
            self.process.stdout.close()

    def __enter__(self) -> "WorkerProcess":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.terminate()
