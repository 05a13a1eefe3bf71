"""Table 7 end to end: ``tma bench run parkour --profile smoke`` (Random, one seed per body) and
``tma bench report --compare-paper``. Each run must have its body, its kind's test set and the
Parkour task space; the report must hold Table 7's shape (one column per body, then the overall)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
# A launch of several smoke-profile seeds (one to two minutes): `make test-all` runs it.
pytestmark = pytest.mark.slow

from benchmark.launcher import plan  # noqa: E402
from env_service.test_sets import load_test_set  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BODIES = {"sac-classic_bipedal": "parkour_walking", "sac-climbing_profile_chimpanzee": "parkour_climbing",
          "sac-fish": "parkour_swimming"}


def tma(*args: str, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tma", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout, env={**os.environ, "OMP_NUM_THREADS": "1"})


@pytest.fixture(scope="module")
def launched(tmp_path_factory):
    bench = tmp_path_factory.mktemp("parkour") / "bench"
    selection = ["parkour", "--profile", "smoke", "--teachers", "random", "--levels", "low", "--seeds", "1"]
    out = tma("bench", "run", *selection, "--jobs", "2", "--run-dir", str(bench), timeout=900)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    specs = plan(["parkour"], "smoke", ["random"], ["low"], 1)
    return bench, {spec["run_id"]: spec for spec in specs}, json.loads(out.stdout.strip().splitlines()[-1])


def test_every_body_runs_with_its_test_set(launched):
    bench, specs, outcome = launched
    assert len(specs) == 3 and outcome["counts"] == {"done": 3}
    for run_id, spec in specs.items():
        path = bench / "runs" / run_id
        summary = json.loads((path / "summary.json").read_text())
        assert summary["steps"] == spec["steps"] and not summary["interrupted"], run_id
        config = json.loads((path / "config.json").read_text())
        assert config["env"] == "parkour" and config["test_set"] == BODIES[spec["variant"]]
        assert f"sac-{config['body']}" == spec["variant"]
        tasks = load_test_set(BODIES[spec["variant"]])
        assert all(t in tasks for t in config["test_tasks"]) and len(config["test_tasks"]) == 5
        episodes = [json.loads(line) for line in open(path / "log.jsonl") if '"kind":"episode"' in line]
        assert episodes and all(set(e["task"]) >= {"cppn_input_0", "water_level"} for e in episodes)
        assert all(-0.35 <= e["task"]["cppn_input_0"] <= 0.05 for e in episodes)  # the medium box


def test_the_report_has_table_7s_shape(launched):
    bench, _, _ = launched
    out = tma("bench", "report", str(bench), "--compare-paper", timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads((bench / "report" / "report.json").read_text())
    table = next(t for t in report["tables"] if t["id"] == "by-variant-parkour-low")
    text = json.dumps(table)
    assert all(variant in text for variant in BODIES) and "random" in text.lower()
    compared = [c for c in report["paper_comparison"] if c["experiment"] == "parkour"]
    assert {c["variant"] for c in compared} >= set(BODIES)
    assert all(c["paper_mean"] is not None for c in compared)
