"""The compose file: parsed, checked, and its commands run as local processes (no Docker engine here)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import yaml

from teacher_service.launcher import free_tcp_port

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())


def localise(command: list[str], port: int, state: Path) -> list[str]:
    """The same command as a local process: loopback instead of the compose network, a temp state dir."""
    swap = {"tcp/0.0.0.0:7447": f"tcp/127.0.0.1:{port}", "tcp/teacher:7447": f"tcp/127.0.0.1:{port}",
            "/state": str(state)}
    out = [swap.get(arg, arg) for arg in command]
    if out[0] == "tma":
        out = [sys.executable, "-m", "tma", *out[1:]]
    elif out[0] == "python":
        out = [sys.executable, *out[1:]]
    return out


def test_compose_file_declares_a_daemon_and_a_student_from_one_image():
    services = COMPOSE["services"]
    assert set(services) == {"teacher", "student"}
    assert services["teacher"]["build"]["dockerfile"] == "docker/Dockerfile"
    assert (ROOT / services["teacher"]["build"]["dockerfile"]).exists()
    assert services["student"]["image"] == services["teacher"]["image"]
    assert "teacher-state:/state" in services["teacher"]["volumes"]
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    for package in ("protocol", "teacher_service", "student_service", "tma"):
        assert f"COPY {package} ./{package}" in dockerfile


def test_compose_commands_run_as_local_processes(tmp_path):
    port = free_tcp_port()
    services = COMPOSE["services"]
    teacher_cmd = localise(services["teacher"]["command"], port, tmp_path / "state")
    student_cmd = localise(services["student"]["command"], port, tmp_path / "state")
    student_cmd[student_cmd.index("--episodes") + 1] = "400"  # same command, shorter run
    teacher = subprocess.Popen(teacher_cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        assert b"ready" in teacher.stdout.readline()
        result = subprocess.run(student_cmd, capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr
        summary = json.loads(result.stdout.strip().splitlines()[-1])
        assert summary["episodes"] == 400 and summary["curriculum"] == "compose-adr"
        assert 0.0 <= summary["percent_mastered"] <= 100.0
    finally:
        teacher.terminate()
        assert teacher.wait(timeout=30) == 0  # SIGTERM (compose's stop signal) exits cleanly
    assert (tmp_path / "state" / "curricula" / "compose-adr" / "snapshot.msgpack").exists()
