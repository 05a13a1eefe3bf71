"""perf.teacher_update runs for the neural teachers and reports their install waits, in-process and
through the daemon (tiny runs: this checks the measurement, not the figures)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[2]


def run_script(*args: str) -> dict:
    out = subprocess.run([sys.executable, "-m", "perf.teacher_update", *args], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.strip().splitlines()[-1])  # the contract: one JSON object, last line


@pytest.mark.slow  # about a minute of SPDL training twice: make test-slow
def test_spdl_with_step_records_and_value_estimates_in_process_and_through_the_daemon():
    result = run_script("--teacher", "spdl", "--episodes", "120", "--daemon-episodes", "40",
                        "--paced-episode-ms", "1", "--warm-up-s", "0", "--hp", "n_offset=500", "--hp", "n_step=500",
                        "--hp", "train_lag=2", "--hp", "value_wait=1000")
    assert result["teacher"] == "spdl" and result["hyperparameters"]["n_step"] == 500
    # in-process: every update ran on the local value function and was installed (and timed) once
    assert result["installs"] == result["fits"] == result["teacher_updates"] >= 2
    assert result["value_source"] == "student perf" and result["value_updates"] >= result["teacher_updates"]
    assert result["install_waits_over_2ms"] <= result["installs"]
    assert result["install_wait_max_ms"] >= 0 and result["step_update_mean_us"] > 0
    assert result["update_mean_us"] > 0 and result["sample_mean_us"] > 0
    # through the daemon, flat out and paced: the teacher's own record of its installs comes back
    for suffix in ("", "_paced"):
        assert result[f"daemon_installs{suffix}"] >= 1
        assert result[f"daemon_install_wait_max_ms{suffix}"] >= 0
        assert 0 <= result[f"daemon_install_waits_over_2ms{suffix}"] <= result[f"daemon_installs{suffix}"]
        assert result[f"daemon_value_source{suffix}"].startswith("student")
        assert isinstance(result[f"target_met{'_flat_out' if not suffix else suffix}"], bool)
    assert result["daemon_requests"] == 80 and result["max_request_wait_ms"] > 0


def test_goal_gan_in_process_with_the_binary_student():
    result = run_script("--teacher", "goal_gan", "--episodes", "150", "--daemon-episodes", "0",
                        "--hp", "n=10", "--hp", "train_iters=10", "--hp", "pretrain_iters=10",
                        "--hp", "pretrain_samples=64", "--hp", "train_lag=4")
    assert result["student"] == "binary" and "max_request_wait_ms" not in result
    assert result["installs"] == result["fits"] >= 2  # the pretraining and at least one training
    assert result["fit_max_ms"] >= result["fit_mean_ms"] > 0 and result["lag_episodes"] == 4
    assert result["min_episode_ms_without_waits"] == pytest.approx(result["fit_max_ms"] / 4, abs=0.01)
