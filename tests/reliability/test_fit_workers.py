"""A daemon killed with SIGKILL leaves no fit-worker processes behind."""

from __future__ import annotations

import os
import time
from pathlib import Path

from protocol import TeacherClient
from teacher_service.launcher import DaemonProcess, free_tcp_port


def children_of(pid: int) -> list[int]:
    out = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(entry.name))
    return out


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "Z" not in Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1][:3]


def test_fit_workers_exit_when_the_daemon_is_killed(tmp_path, namespace):
    daemon = DaemonProcess(free_tcp_port(), tmp_path / "state", namespace=namespace).start()
    try:
        with TeacherClient("workers", connect=daemon.endpoint, namespace=namespace) as client:
            client.wait_until_ready(30)
            client.create("alp_gmm", "stump_tracks", "low", hyperparameters={"n": 20, "max_k": 3, "fit_lag": 5})
            for _ in range(60):  # a few refits go through the pool
                task = client.sample_task()
                client.report_episode(task, float(task.params[0]))
        workers = children_of(daemon.process.pid)
        assert workers, "the daemon should have started its fit worker"
    finally:
        daemon.kill()
    deadline = time.monotonic() + 10
    while any(alive(pid) for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(pid) for pid in workers), "fit workers outlived their SIGKILLed daemon"
