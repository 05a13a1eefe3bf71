"""The examples whose envs step in worker processes, each worker with its own teacher client:
examples/cleanrl_ppo_with_teacher.py (CleanRL-style PPO, AsyncVectorEnv) and
examples/sb3_ppo_with_teacher.py --vec-env subproc (Stable-Baselines3's SubprocVecEnv)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from protocol import TeacherClient

ROOT = Path(__file__).resolve().parents[2]


def test_cleanrl_ppo_example_trains_with_a_teacher_daemon(daemon_process):
    pytest.importorskip("torch")
    steps = 2048
    cmd = [sys.executable, str(ROOT / "examples" / "cleanrl_ppo_with_teacher.py"),
           "--connect", daemon_process.endpoint, "--namespace", daemon_process.namespace,
           "--teacher", "alp_gmm", "--curriculum", "cleanrl", "--num-envs", "2", "--total-timesteps", str(steps),
           "--num-steps", "256", "--num-minibatches", "4", "--update-epochs", "2", "--max-episode-steps", "100",
           "--no-cuda"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=ROOT,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.strip().splitlines()
    result = json.loads(lines[-1])
    assert sum(line.startswith("iteration ") for line in lines) == 4  # 2048 steps = 4 rollouts of 2 x 256
    assert result["steps"] == steps
    assert result["episodes"] == result["daemon_episodes"] >= 20  # every finished episode counted once
    assert result["pending"] == 0 and 0 <= result["released"] <= 2  # the episodes cut by the end were released
    with TeacherClient("cleanrl", connect=daemon_process.endpoint, namespace=daemon_process.namespace) as client:
        stats = client.stats()
    assert stats["samples"] == stats["episodes"] + stats["released"] and stats["clients"] == 2


def test_sb3_ppo_example_with_subproc_workers(daemon_process):
    pytest.importorskip("stable_baselines3")
    cmd = [sys.executable, str(ROOT / "examples" / "sb3_ppo_with_teacher.py"), "--connect", daemon_process.endpoint,
           "--namespace", daemon_process.namespace, "--teacher", "random", "--vec-env", "subproc", "--steps", "400",
           "--n-envs", "2", "--n-steps", "100", "--batch-size", "100", "--hidden", "32", "32",
           "--max-episode-steps", "40"]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=180, cwd=ROOT,
                         env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["steps"] == 400 and result["vec_env"] == "subproc"
    assert result["episodes_reported"] == result["daemon_episodes"] >= 10
    assert result["released"] == 2  # SB3 resets at once: both workers were mid-episode at the end
