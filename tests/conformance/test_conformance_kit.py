"""The conformance kit, run against our own daemon over the wire (in-process API and CLI)."""

from __future__ import annotations

import subprocess
import sys

from protocol.conformance import run_conformance
from protocol.errors import ErrorCode


def test_daemon_passes_every_conformance_check(daemon_process):
    results = run_conformance(daemon_process.endpoint, daemon_process.namespace, monitor_timeout=10)
    failed = [r.line() for r in results if not r.passed]
    assert not failed, "\n".join(failed)
    names = {r.name for r in results}
    # every client-reachable error code has at least one check
    for code in ErrorCode:
        if code is not ErrorCode.INTERNAL:
            assert any(code.value.lower() in n for n in names), code
    assert len(results) >= 30


def test_conformance_cli_prints_one_line_per_check_and_a_closing_count(daemon_process):
    out = subprocess.run([sys.executable, "-m", "protocol.conformance", "--connect", daemon_process.endpoint,
                          "--namespace", daemon_process.namespace, "--monitor-timeout", "10"],
                         capture_output=True, text=True, timeout=120)
    lines = out.stdout.strip().splitlines()
    assert out.returncode == 0, out.stdout + out.stderr
    assert all(line.startswith(("PASS ", "FAIL ")) for line in lines[:-1])
    assert lines[-1] == f"{len(lines) - 1} passed, 0 failed"


def test_conformance_cli_fails_cleanly_without_a_daemon(namespace):
    from teacher_service.launcher import free_tcp_port
    out = subprocess.run([sys.executable, "-m", "protocol.conformance", "--connect",
                          f"tcp/127.0.0.1:{free_tcp_port()}", "--namespace", namespace],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    assert out.stdout.strip().splitlines()[-1] == "0 passed, 1 failed"
    assert "no teacher daemon" in out.stdout
