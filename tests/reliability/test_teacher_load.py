"""The bounded load run: perf.teacher_load with 4 curricula and 8 concurrent clients (2 processes x 4
threads sharing a session each), 2,000 episodes, some batched, some tasks released.  Every
acknowledged episode is counted once by the daemon (its stats and its log agree with what the
clients were acknowledged), nothing is left pending, and the script keeps its output contract
(one JSON object, last stdout line).  The full run (16 curricula, 64 clients, 200,000 episodes) is
``python -m perf.teacher_load``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_bounded_load_counts_every_acknowledged_episode_once():
    out = subprocess.run([sys.executable, "-m", "perf.teacher_load", "--curricula", "4", "--processes", "2",
                          "--threads", "4", "--episodes", "2000", "--batch", "16", "--release-every", "10",
                          "--warm-up-s", "0", "--fit-workers", "0"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["exact"] is True and result["client_errors"] == []
    assert result["episodes"] == 2000 and result["clients"] == 8 and result["curricula"] == 4
    assert result["lost"] == 0 and result["counted_twice"] == 0 and result["pending_left"] == 0
    assert result["expired"] == 0
    # the mix really happened: batched and unbatched episodes, and releases
    kinds = result["latency"]
    assert kinds["sample"]["count"] == kinds["report"]["count"] + kinds["release"]["count"]
    assert 0 < kinds["report"]["count"] < 2000 and kinds["sample_batch"]["count"] == kinds["report_batch"]["count"] > 0
    assert result["released"] == kinds["release"]["count"] > 0
    assert result["requests"] == sum(k["count"] for k in kinds.values())
    assert 0 < result["latency_p50_us"] <= result["latency_p99_us"]
    assert result["daemon_rss_mb_before"] > 0 and result["daemon_rss_mb_peak"] >= result["daemon_rss_mb_after"]
