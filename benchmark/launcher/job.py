"""One seed of one experiment: create its curriculum on the daemon, run its student process to the
end (or resume it), and say how it went. The unit every backend schedules.

:func:`run_one` takes plain data (a run spec dict, paths, endpoints), so that a process pool, a
docker-compose worker and a Ray task all call the same function. The student is a
``tma student train`` subprocess writing into ``RUN_DIR/runs/<run_id>/``; SIGTERM to it (what
:func:`stop_all` sends) makes it checkpoint and exit, so an interrupted benchmark resumes exactly
where each seed stopped.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from .claims import Claim
from .rundir import BenchRunDir

_children: set[subprocess.Popen] = set()
_children_lock = threading.Lock()
_stopping = threading.Event()  # set by stop_all(): no new student starts in this process


@dataclass
class JobOptions:
    connect: Sequence[str]
    namespace: str | None = None
    threads: int = 1
    device: str = "cpu"
    checkpoint_every: int | None = None   # None: a tenth of the budget, between 1,000 and 50,000 steps
    extra_student_args: Sequence[str] = field(default_factory=tuple)
    zenoh_config: str | None = None       # zenoh config file of the students' sessions


def checkpoint_period(steps: int, requested: int | None) -> int:
    if requested is not None:
        return requested
    return max(1000, min(50_000, steps // 10))


def student_command(spec: dict[str, Any], run_path: Path, options: JobOptions, resume: bool) -> list[str]:
    cmd = [sys.executable, "-m", "tma", "student", "train", "--teacher-curriculum", spec["curriculum_name"],
           "--namespace" if options.namespace else "", options.namespace or "",
           "--env", spec["env"], "--body", spec["body"], "--algo", spec["algo"],
           "--test-set", spec.get("test_set") or spec["env"],
           "--steps", str(spec["steps"]), "--seed", str(spec["seed"]),
           "--eval-every", str(spec["eval_every"]), "--monitor-every", str(spec["monitor_every"]),
           "--reset-every", str(spec["reset_every"]),
           "--checkpoint-every", str(checkpoint_period(int(spec["steps"]), options.checkpoint_every)),
           "--threads", str(options.threads), "--device", options.device, "--no-progress",
           "--run-dir", str(run_path), "--run-info", json.dumps({"bench": spec})]
    for endpoint in options.connect:
        cmd += ["--connect", endpoint]
    if options.zenoh_config:
        cmd += ["--zenoh-config", options.zenoh_config]
    if spec.get("eval_tasks") is not None:
        cmd += ["--eval-tasks", str(spec["eval_tasks"])]
    if spec.get("max_episode_steps"):
        cmd += ["--max-episode-steps", str(spec["max_episode_steps"])]
    for name, value in sorted((spec.get("student_hp") or {}).items()):
        cmd += ["--hp", f"{name}={json.dumps(value)}"]
    if resume:
        cmd.append("--resume")
    return [arg for arg in cmd if arg != ""] + list(options.extra_student_args)


def create_curriculum(spec: dict[str, Any], options: JobOptions) -> None:
    from benchmark.catalogue import RunSpec
    from protocol import SessionOptions, TeacherClient

    session = SessionOptions(connect=list(options.connect), namespace=options.namespace,
                             config_file=options.zenoh_config)
    with TeacherClient(spec["curriculum_name"], session_options=session, client_id=f"bench-{os.getpid()}") as client:
        client.wait_until_ready(60)
        client.create(**RunSpec.from_dict(spec).create_kwargs(), exist_ok=True)


def run_one(spec: dict[str, Any], bench_dir: str, options: JobOptions) -> dict[str, Any]:
    """Run (or resume, or skip) one seed; returns ``{"run_id", "status", ...}`` where status is
    ``done`` (finished now), ``skipped`` (finished before), ``busy`` (another worker holds it),
    ``interrupted`` (stopped with a checkpoint), ``not started`` (the launch is stopping) or ``failed``."""
    run_dir = BenchRunDir(bench_dir)
    run_id = spec["run_id"]
    run_path = run_dir.run_path(run_id)
    if run_dir.status(spec) == "done":
        return {"run_id": run_id, "status": "skipped"}
    if _stopping.is_set():
        return {"run_id": run_id, "status": "not started"}
    claim = Claim(run_path)
    if not claim.acquire():
        return {"run_id": run_id, "status": "busy"}
    try:
        status = run_dir.status(spec)  # another worker may have finished it before we claimed it
        if status == "done":
            return {"run_id": run_id, "status": "skipped"}
        try:
            create_curriculum(spec, options)
        except Exception as exc:  # no daemon, or it refused the curriculum: this seed fails, the others go on
            run_dir.record_failure(run_id, -1, f"creating curriculum {spec['curriculum_name']}: {exc}")
            return {"run_id": run_id, "status": "failed", "returncode": -1, "seconds": 0.0,
                    "log": f"{run_dir.path / 'failures.jsonl'} ({type(exc).__name__}: {exc})"}
        cmd = student_command(spec, run_path, options, resume=status == "partial")
        env = {**os.environ, "OMP_NUM_THREADS": str(options.threads), "PYTHONUNBUFFERED": "1"}
        started = time.monotonic()
        with open(run_path / "student.log", "ab") as log:
            with _children_lock:  # checked under the lock: stop_all() either sees this child or stops it starting
                if _stopping.is_set():
                    return {"run_id": run_id, "status": "not started"}
                process = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
                _children.add(process)
            try:
                returncode = process.wait()
            except BaseException:  # a Ray cancellation or KeyboardInterrupt: let the student checkpoint
                process.terminate()
                process.wait()
                raise
            finally:
                with _children_lock:
                    _children.discard(process)
        seconds = round(time.monotonic() - started, 1)
        summary = _read_summary(run_path)
        if returncode == 0 and run_dir.status(spec) == "done":
            return {"run_id": run_id, "status": "done", "seconds": seconds, "resumed": status == "partial",
                    "percent_mastered": summary.get("percent_mastered"), "steps": summary.get("steps")}
        if summary.get("interrupted") and returncode in (0, 130):
            return {"run_id": run_id, "status": "interrupted", "seconds": seconds, "steps": summary.get("steps")}
        tail = (run_path / "student.log").read_text(errors="replace")[-2000:]
        run_dir.record_failure(run_id, returncode, tail)
        return {"run_id": run_id, "status": "failed", "returncode": returncode, "seconds": seconds,
                "log": str(run_path / "student.log")}
    finally:
        claim.release()


def _read_summary(run_path: Path) -> dict[str, Any]:
    try:
        return json.loads((run_path / "summary.json").read_text())
    except (OSError, json.JSONDecodeError):
        return {}


def stop_all() -> None:
    """Start no more students, and SIGTERM every one this process started: each checkpoints and exits."""
    with _children_lock:
        _stopping.set()
        children = list(_children)
    for child in children:
        if child.poll() is None:
            child.terminate()


def allow_starts() -> None:
    """Undo :func:`stop_all` for a new launch in the same process."""
    _stopping.clear()
