"""The compose file: parsed, checked, and its commands run as local processes: a daemon (asked by its
healthcheck's command), two student-worker replicas sharing one run directory, then the report
service. The same file on a real Docker engine is ``make test-docker`` (docker/smoke.py)."""

from __future__ import annotations

import json
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from benchmark.launcher import BenchRunDir
from teacher_service.launcher import free_tcp_port

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())


def localise(command: list[str], port: int, runs: Path, variables: dict[str, str]) -> list[str]:
    """The same command as a local process: loopback instead of the compose network, a temp dir
    for the volume, compose's ``${VAR:-default}`` interpolation done here."""
    def interpolate(arg: str) -> str:
        return re.sub(r"\$\{(\w+):-([^}]*)\}", lambda m: variables.get(m.group(1), m.group(2)), arg)

    swap = {endpoint: f"tcp/127.0.0.1:{port}"
            for endpoint in ("tcp/0.0.0.0:7447", "tcp/teacher:7447", "tcp/127.0.0.1:7447")}
    out = [swap.get(arg, interpolate(arg).replace("/runs/", f"{runs}/")) for arg in command]
    if out[0] == "tma":
        out = [sys.executable, "-m", "tma", *out[1:]]
    return out


def test_compose_file_declares_a_daemon_student_replicas_and_a_report_from_one_image():
    services = COMPOSE["services"]
    assert set(services) == {"teacher", "student", "report"}
    assert services["teacher"]["build"]["dockerfile"] == "docker/Dockerfile"
    assert "torch" in services["teacher"]["build"]["args"]["EXTRAS"]
    assert {s["image"] for s in services.values()} == {"teachmyagent-bus"}
    assert all(s["volumes"] == ["bench-runs:/runs"] for s in services.values())
    assert services["student"]["command"][:3] == ["tma", "bench", "worker"]
    assert "--state-dir" in services["teacher"]["command"]
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    for package in ("protocol", "teacher_service", "env_service", "student_service", "benchmark", "tma",
                    "dashboard"):
        assert f"COPY {package} ./{package}" in dockerfile
    assert "USER tma" in dockerfile


def test_only_the_daemon_is_health_checked_and_students_wait_for_it():
    services = COMPOSE["services"]
    dockerfile = (ROOT / "docker" / "Dockerfile").read_text()
    healthcheck = next(line for line in dockerfile.splitlines()
                       if line.lstrip().startswith('CMD ["tma", "teacher", "info"'))
    assert "tcp/127.0.0.1:7447" in healthcheck  # the daemon of the image's default command
    test = services["teacher"]["healthcheck"]["test"]
    assert test[:4] == ["CMD", "tma", "teacher", "info"]
    assert test[test.index("--namespace") + 1] == services["teacher"]["command"][-1] == "tma-compose"
    assert services["student"]["depends_on"] == {"teacher": {"condition": "service_healthy"}}
    assert services["student"]["healthcheck"] == {"disable": True}
    assert services["report"]["healthcheck"] == {"disable": True}


@pytest.mark.slow  # minutes of real training; make test-docker runs the same on an engine
def test_compose_commands_run_as_local_processes(tmp_path):
    pytest.importorskip("torch")
    port = free_tcp_port()
    services = COMPOSE["services"]
    variables = {"PROFILE": "smoke", "EXPERIMENT": "stump_tracks"}
    teacher_cmd = localise(services["teacher"]["command"], port, tmp_path, variables)
    # the same worker command, with a narrower selection than the whole experiment
    student_cmd = localise(services["student"]["command"], port, tmp_path, variables) + \
        ["--teachers", "random", "alp_gmm", "--levels", "low", "--seeds", "1"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    teacher = subprocess.Popen(teacher_cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
    try:
        assert b"ready" in teacher.stdout.readline()
        # the daemon's healthcheck, as compose runs it in the teacher's container
        health = subprocess.run(localise(services["teacher"]["healthcheck"]["test"][1:], port, tmp_path, variables),
                                capture_output=True, text=True, timeout=60, env=env)
        assert health.returncode == 0, health.stderr[-2000:]
        assert json.loads(health.stdout)[0]["persistent"] is True
        replicas = [subprocess.Popen(student_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
                    for _ in range(2)]  # docker compose up --scale student=2
        outputs = [r.communicate(timeout=400) for r in replicas]
        assert all(r.returncode == 0 for r in replicas), [err[-2000:] for _, err in outputs]
    finally:
        teacher.terminate()
        assert teacher.wait(timeout=30) == 0  # SIGTERM (compose's stop signal) exits cleanly
    bench = tmp_path / "bench"
    manifest = json.loads((bench / "manifest.json").read_text())
    assert len(manifest["runs"]) == 2
    # a replica leaves the seeds another one holds, and both stay until every seed is done: between
    # them, each seed was run once
    assert sum(out.count(": done in ") for out, _ in outputs) == 2, [out for out, _ in outputs]
    assert all(BenchRunDir(bench).status(spec) == "done" for spec in manifest["runs"])
    for spec in manifest["runs"]:
        run = bench / "runs" / spec["run_id"]
        summary = json.loads((run / "summary.json").read_text())
        assert summary["steps"] == spec["steps"] and summary["resumes"] == 0
        # run by exactly one replica: a single student process wrote this run's log
        assert (run / "student.log").read_text().count('"interrupted"') == 1
        assert (bench / "daemon" / "curricula" / spec["curriculum_name"]).is_dir()
    report = subprocess.run(localise(services["report"]["command"], port, tmp_path, variables) + ["--no-figures"],
                            capture_output=True, text=True, timeout=120, env=env)
    assert report.returncode == 0, report.stderr[-2000:]
    assert (bench / "report" / "report.md").exists() and (bench / "report" / "report.html").exists()


@pytest.mark.slow  # minutes of real training; make test-docker runs the same on an engine
def test_a_replica_takes_over_the_seed_of_a_replica_that_died(tmp_path):
    """A claim whose owner is gone (here: a process killed while the worker waits) goes stale, and
    the waiting worker runs that seed instead of exiting with it unfinished."""
    pytest.importorskip("torch")
    from benchmark.launcher import plan

    port = free_tcp_port()
    services = COMPOSE["services"]
    variables = {"PROFILE": "smoke", "EXPERIMENT": "stump_tracks"}
    selection = ["--teachers", "random", "--levels", "low", "--seeds", "1"]
    (spec,) = plan(["stump_tracks"], "smoke", ["random"], ["low"], 1)
    run = tmp_path / "bench" / "runs" / spec["run_id"]
    run.mkdir(parents=True)
    owner = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])  # the other replica
    (run / "claim.json").write_text(json.dumps({"host": platform.node(), "pid": owner.pid, "token": "other"}))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    teacher = subprocess.Popen(localise(services["teacher"]["command"], port, tmp_path, variables),
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env)
    try:
        assert b"ready" in teacher.stdout.readline()
        worker = subprocess.Popen(localise(services["student"]["command"], port, tmp_path, variables) + selection
                                  + ["--poll-every", "0.5"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True, env=env)
        first = worker.stdout.readline()
        assert first.startswith("waiting: 1 run(s) held by other workers"), first + worker.stderr.read()[-2000:]
        owner.kill()
        owner.wait()
        out, err = worker.communicate(timeout=300)
        assert worker.returncode == 0, err[-2000:]
    finally:
        owner.kill()
        teacher.terminate()
        teacher.wait(timeout=30)
    assert ": done in " in out and json.loads(out.strip().splitlines()[-1])["counts"] == {"done": 1}
    assert BenchRunDir(tmp_path / "bench").status(spec) == "done"
