"""Shared fixtures: real daemon processes on loopback, each on its own port and namespace."""

from __future__ import annotations

import uuid
from pathlib import Path

import pytest

from protocol import SessionOptions
from teacher_service.daemon import TeacherDaemon
from teacher_service.launcher import DaemonProcess, free_tcp_port


@pytest.fixture
def namespace() -> str:
    return f"test-{uuid.uuid4().hex[:10]}"


@pytest.fixture
def daemon_process(tmp_path: Path, namespace: str):
    """A teacher daemon in its own process, with a state dir; monitor messages twice a second."""
    daemon = DaemonProcess(free_tcp_port(), tmp_path / "state", namespace=namespace,
                           extra_args=["--monitor-interval", "0.5"], log_path=tmp_path / "daemon.log")
    daemon.start()
    try:
        yield daemon
    finally:
        daemon.kill()


@pytest.fixture
def daemon_in_process(tmp_path: Path, namespace: str):
    """A teacher daemon in this process (for tests that inspect its internals)."""
    port = free_tcp_port()
    daemon = TeacherDaemon(SessionOptions(listen=[f"tcp/127.0.0.1:{port}"], namespace=namespace),
                           tmp_path / "state", monitor_interval_s=0.5)
    daemon.start()
    daemon.endpoint = f"tcp/127.0.0.1:{port}"  # type: ignore[attr-defined]
    try:
        yield daemon
    finally:
        daemon.stop()
