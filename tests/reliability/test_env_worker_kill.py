"""An env worker SIGKILLed mid-episode under ``tma student train --env-worker ID``.

The trainer exits by itself with a one-line error that names the worker and says how to go on
(``--resume``), having released the task of the cut episode at the daemon and written a checkpoint
at the step it reached.  The worker is restarted under the same id and port, the same command with
``--resume`` finishes the run from that step, and the teacher daemon ends up with every logged
episode counted once and the cut episode's task released, not reported.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from protocol import TeacherClient, UnknownCurriculum
from teacher_service.store import DaemonStore

ROOT = Path(__file__).resolve().parents[2]
STEPS = 1500


def _records(run_dir: Path, kind: str) -> list[dict]:
    path = run_dir / "log.jsonl"
    if not path.exists():
        return []
    lines = [line for line in path.read_text().splitlines() if line.strip()]
    return [r for r in map(json.loads, lines) if r["kind"] == kind]


@pytest.mark.slow
def test_a_killed_env_worker_stops_training_with_a_checkpoint_that_resume_continues(daemon_process, tmp_path):
    pytest.importorskip("torch")
    from env_service.launcher import WorkerProcess

    worker = WorkerProcess(namespace=daemon_process.namespace, worker_id="doomed-env",
                           log_path=tmp_path / "worker.log").start()
    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "tma", "student", "train", "--teacher-curriculum", "killed-env", "--create", "random",
           "--connect", daemon_process.endpoint, "--namespace", daemon_process.namespace,
           "--env-worker", "doomed-env", "--env-connect", worker.endpoint, "--algo", "sac", "--steps", str(STEPS),
           "--max-episode-steps", "100", "--eval-every", "0", "--no-final-eval", "--monitor-every", "0",
           "--checkpoint-every", "0", "--run-dir", str(run_dir), "--threads", "1", "--no-progress",
           "--hp", "random_steps=5000", "--hp", "learning_starts=5000", "--hp", "buffer_size=5000",
           "--hp", "hidden_sizes=[32,32]"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    daemon = TeacherClient("killed-env", connect=daemon_process.endpoint, namespace=daemon_process.namespace)
    try:
        daemon.open()
        train = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
        deadline = time.monotonic() + 90
        while True:  # the student reports each episode at once (its own log is buffered)
            try:
                if daemon.stats()["episodes"] >= 3:
                    break
            except UnknownCurriculum:  # not created yet
                pass
            assert train.poll() is None, train.communicate()[1][-3000:]
            assert time.monotonic() < deadline, "the student never finished 3 episodes"
            time.sleep(0.02)
        worker.kill()  # mid-episode: an episode is 100 steps, the daemon is polled every 20 ms
        stdout, stderr = train.communicate(timeout=90)
        assert train.returncode == 1, stderr[-3000:]
        assert "Traceback" not in stderr, stderr[-3000:]
        message = stderr.strip().splitlines()[-1]
        assert message.startswith("tma student train: env worker 'doomed-env'") and "--resume" in message
        assert "checkpoint" in message
        assert not (run_dir / "summary.json").exists()

        import torch
        checkpoint = torch.load(run_dir / "checkpoint.pt", map_location="cpu", weights_only=False)
        stopped_at = checkpoint["loop"]["step"]
        episodes_before = _records(run_dir, "episode")
        cut = _records(run_dir, "abandoned")
        assert len(episodes_before) >= 3 and 0 < stopped_at < STEPS and checkpoint["episode"] is None
        assert len(cut) == 1 and cut[0]["step"] == stopped_at and 0 <= cut[0]["length"] < 100
        assert stopped_at == sum(e["length"] for e in episodes_before) + cut[0]["length"]

        worker.start()  # the same id and port
        resumed = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=120, cwd=ROOT, env=env)
        assert resumed.returncode == 0, resumed.stderr[-3000:]
    finally:
        worker.kill()
        daemon.close()
    summary = json.loads(resumed.stdout.strip().splitlines()[-1])
    episodes = _records(run_dir, "episode")
    assert summary["steps"] == STEPS and summary["resumes"] == 1 and summary["episodes"] == len(episodes)
    assert episodes[:len(episodes_before)] == episodes_before  # nothing logged before the kill was cut
    assert len(_records(run_dir, "abandoned")) == 1  # the resume had no episode left to drop
    with TeacherClient("killed-env", connect=daemon_process.endpoint, namespace=daemon_process.namespace) as client:
        stats = client.stats()
    reported = Counter(r["task_id"] for e in DaemonStore(daemon_process.state_dir).curriculum("killed-env").all_events()
                       if e["op"] == "report" for r in e["reports"])
    released = {t for e in DaemonStore(daemon_process.state_dir).curriculum("killed-env").all_events()
                if e["op"] == "release" for t in e["task_ids"]}
    assert stats["episodes"] == len(episodes) and reported == Counter(e["task_id"] for e in episodes)
    assert cut[0]["task_id"] in released and cut[0]["task_id"] not in reported
