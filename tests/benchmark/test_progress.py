"""``tma bench status`` and the launcher's progress lines: each run's state, steps, rate and last
evaluation, read from the tails of files that students are writing."""

from __future__ import annotations

import json
import platform
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmark.launcher import BenchRunDir, plan
from benchmark.launcher.progress import CHUNK, describe, read_all, read_progress, totals

ROOT = Path(__file__).resolve().parents[2]


def write_log(path: Path, records: list[dict], trailing: str = "") -> None:
    path.mkdir(parents=True, exist_ok=True)
    (path / "log.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records) + trailing)


def episode(step: int) -> dict:
    return {"kind": "episode", "step": step, "episode": step // 100, "task_id": step // 100,
            "task": {"stump_height": 0.5, "obstacle_spacing": 3.0}, "return": -50.0, "success": False, "length": 100}


def evaluation(step: int, mastered: float) -> dict:
    return {"kind": "eval", "step": step, "final": False, "percent_mastered": mastered, "returns": [0.0] * 100,
            "lengths": [2000] * 100, "seconds": 1.0}


@pytest.fixture
def bench(tmp_path):
    run_dir = BenchRunDir(tmp_path / "bench")
    specs = plan(["stump_tracks"], "quick", ["random", "alp_gmm"], ["low"], 2)  # 1M steps each
    run_dir.record(["stump_tracks"], "quick", specs)
    done, running, partial, _new = (run_dir.run_path(s["run_id"]) for s in specs)
    write_log(done, [episode(999_900), evaluation(1_000_000, 23.0)])
    (done / "summary.json").write_text(json.dumps({"steps": 1_000_000, "interrupted": False}))
    # running: a live claim (another process), a timing record, an eval far back beyond the first chunk
    records = [episode(s) for s in range(100, 200_001, 100)] + [evaluation(200_000, 4.0)]
    records += [episode(s) for s in range(200_100, 250_001, 100)]
    records += [{"kind": "timing", "step": 250_000, "steps_per_s": 150.0, "time": time.time()}]
    write_log(running, records, trailing='{"kind":"episode","step":25')  # a half-written last line
    assert (running / "log.jsonl").stat().st_size > 4 * CHUNK
    owner = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)"])  # the live worker
    (running / "claim.json").write_text(json.dumps({"host": platform.node(), "pid": owner.pid, "token": "t"}))
    write_log(partial, [episode(40_000)])
    (partial / "checkpoint.pt").write_bytes(b"x")
    yield run_dir, specs
    owner.kill()
    owner.wait()


def test_each_runs_state_steps_rate_and_last_evaluation(bench):
    run_dir, specs = bench
    done, running, partial, new = read_all(run_dir)
    assert (done.state, done.steps, done.percent_mastered, done.seconds_left) == ("done", 1_000_000, 23.0, None)
    assert (running.state, running.steps, running.steps_per_s) == ("running", 250_000, 150.0)
    assert (running.eval_step, running.percent_mastered) == (200_000, 4.0)
    assert running.seconds_left == pytest.approx(750_000 / 150.0)
    assert (partial.state, partial.steps, partial.eval_step) == ("partial", 40_000, None)
    assert (new.state, new.steps) == ("new", 0)
    assert describe(running) == (f"{specs[1]['run_id']}: running, 250k/1M steps (25%), 150 steps/s, "
                                 "about 1 h 23 min left; 4.0% mastered at 200k")
    assert totals([done, running, partial, new]) == \
        "4 runs: 1 done, 1 running, 1 partial, 1 new; 1.29M of 4M steps (32%)"


def test_a_dead_owners_claim_is_not_running(bench):
    run_dir, specs = bench
    claim = run_dir.run_path(specs[1]["run_id"]) / "claim.json"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    claim.write_text(json.dumps({"host": platform.node(), "pid": int(dead.stdout), "token": "t"}))
    assert read_progress(run_dir, specs[1]).state == "new"  # no checkpoint: it starts over


def test_status_command(bench):
    run_dir, _ = bench
    out = subprocess.run([sys.executable, "-m", "tma", "bench", "status", str(run_dir.path), "--json"],
                         capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    runs = json.loads(out.stdout)["runs"]
    assert [r["state"] for r in runs] == ["done", "running", "partial", "new"]
    assert runs[1]["seconds_left"] == pytest.approx(5000.0)
    bad = subprocess.run([sys.executable, "-m", "tma", "bench", "status", str(run_dir.path / "runs")],
                         capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "not a benchmark run dir" in bad.stderr
