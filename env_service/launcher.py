"""Start an env worker as a separate process and wait until it serves (demo, tests, perf).

The worker prints ``env worker <id> ready`` on stdout once it serves; see
:class:`protocol.service_process.ServiceProcess` for the process handling.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

from protocol.service_process import ServiceProcess, free_tcp_port

__all__ = ["WorkerProcess", "free_tcp_port"]


class WorkerProcess(ServiceProcess):
    what = "env worker"

    def __init__(self, port: int | None = None, *, body: str = "classic_bipedal", num_envs: int = 1,
                 env_name: str = "stump_tracks", namespace: str | None = None, worker_id: str | None = None,
                 extra_args: Sequence[str] = (), log_path: str | Path | None = None,
                 env: dict[str, str] | None = None):
        super().__init__(log_path, env)
        self.port = port if port is not None else free_tcp_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.body, self.num_envs, self.env_name = body, num_envs, env_name
        self.namespace = namespace
        self.worker_id = worker_id
        self.extra_args = list(extra_args)

    def command(self) -> list[str]:
        cmd = [sys.executable, "-m", "tma", "env", "serve", "--env", self.env_name, "--body", self.body,
               "--num-envs", str(self.num_envs), "--listen", self.endpoint, "--log-level", "WARNING"]
        if self.namespace:
            cmd += ["--namespace", self.namespace]
        if self.worker_id:
            cmd += ["--worker-id", self.worker_id]
        return cmd + self.extra_args

    def on_ready(self, line: str) -> None:
        if self.worker_id is None:  # "env worker <id> ready"
            self.worker_id = line.split()[2]
