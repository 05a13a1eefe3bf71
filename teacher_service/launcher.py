"""Start a teacher daemon as a separate process and wait until it serves (demo, tests, perf).

The daemon prints ``teacher daemon <id> ready`` on stdout once it serves; see
:class:`protocol.service_process.ServiceProcess` for the process handling.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

from protocol.service_process import ServiceProcess, free_tcp_port

__all__ = ["DaemonProcess", "free_tcp_port"]


class DaemonProcess(ServiceProcess):
    what = "teacher daemon"

    def __init__(self, port: int, state_dir: str | Path | None, namespace: str | None = None,
                 daemon_id: str | None = None, extra_args: Sequence[str] = (), log_path: str | Path | None = None,
                 env: dict[str, str] | None = None, host: str = "127.0.0.1"):
        """``host``: the address to listen on (``0.0.0.0`` for students on other machines)."""
        super().__init__(log_path, env)
        self.port = port
        self.endpoint = f"tcp/{host}:{port}"
        self.state_dir = state_dir
        self.namespace = namespace
        self.daemon_id = daemon_id
        self.extra_args = list(extra_args)

    def command(self) -> list[str]:
        cmd = [sys.executable, "-m", "tma", "teacher", "serve", "--listen", self.endpoint, "--log-level", "WARNING"]
        cmd += ["--state-dir", str(self.state_dir)] if self.state_dir is not None else ["--ephemeral"]
        if self.namespace:
            cmd += ["--namespace", self.namespace]
        if self.daemon_id:
            cmd += ["--daemon-id", self.daemon_id]
        return cmd + self.extra_args
