"""Every Stump Tracks challenge through ``tma bench run`` and ``tma bench report``: one launch runs
the five challenges' smoke profile (Random, low expert knowledge, one seed per student variant),
then the report is built from it.  Each run must have its challenge's setup: its task space, the
rugged transform, the student resets and the diverse students' algorithms and bodies."""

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

ROOT = Path(__file__).resolve().parents[2]
CHALLENGES = ["mostly_unfeasible", "mostly_trivial", "forgetting_student", "rugged_difficulty", "diverse_students"]


def tma(*args: str, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tma", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout, env={**os.environ, "OMP_NUM_THREADS": "1"})


def episodes(run: Path) -> list[dict]:
    return [json.loads(line) for line in open(run / "log.jsonl") if '"kind":"episode"' in line]


@pytest.fixture(scope="module")
def launched(tmp_path_factory):
    bench = tmp_path_factory.mktemp("challenges") / "bench"
    selection = [*CHALLENGES, "--profile", "smoke", "--teachers", "random", "--levels", "low", "--seeds", "1"]
    out = tma("bench", "run", *selection, "--jobs", "2", "--run-dir", str(bench), timeout=900)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    specs = plan(CHALLENGES, "smoke", ["random"], ["low"], 1)
    return bench, {spec["run_id"]: spec for spec in specs}, json.loads(out.stdout.strip().splitlines()[-1])


def test_every_challenge_run_finishes_its_budget(launched):
    bench, specs, outcome = launched
    assert len(specs) == 8 and outcome["counts"] == {"done": 8}  # 4 single-student challenges + 4 variants
    for run_id, spec in specs.items():
        summary = json.loads((bench / "runs" / run_id / "summary.json").read_text())
        assert summary["steps"] == spec["steps"] and not summary["interrupted"], run_id


def test_each_run_has_its_challenges_setup(launched):
    bench, specs, _ = launched
    run = {spec["experiment"] + "/" + spec["variant"]: bench / "runs" / run_id for run_id, spec in specs.items()}
    heights = {name: [e["task"]["stump_height"] for e in episodes(path)] for name, path in run.items()}
    assert max(heights["mostly_unfeasible/sac-classic_bipedal"]) > 3.0  # [0, 9]: beyond the original space
    assert min(heights["mostly_trivial/sac-classic_bipedal"]) < 0.0  # [-3, 3]
    assert all(0.0 <= h <= 3.0 for h in heights["rugged_difficulty/sac-classic_bipedal"])
    rugged = json.loads((run["rugged_difficulty/sac-classic_bipedal"] / "config.json").read_text())
    assert rugged["teacher"]["rugged_seed"] is not None
    for name, path in run.items():
        if not name.startswith("rugged"):
            assert json.loads((path / "config.json").read_text())["teacher"]["rugged_seed"] is None, name
    forgetting = run["forgetting_student/sac-classic_bipedal"]
    spec = next(s for s in specs.values() if s["experiment"] == "forgetting_student")
    resets = [json.loads(line)["step"] for line in open(forgetting / "log.jsonl") if '"kind":"reset"' in line]
    assert resets == list(range(spec["reset_every"], spec["steps"], spec["reset_every"]))
    for variant in ("sac-small_bipedal", "ppo-small_bipedal", "sac-spider", "ppo-spider"):
        config = json.loads((run[f"diverse_students/{variant}"] / "config.json").read_text())
        assert f"{config['algo']}-{config['body']}" == variant


def test_the_report_has_every_challenges_tables(launched):
    bench, _, _ = launched
    out = tma("bench", "report", str(bench), "--compare-paper", timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    report = json.loads((bench / "report" / "report.json").read_text())
    ids = [table["id"] for table in report["tables"]]
    assert ids[:5] == [f"by-ek-{name}" for name in CHALLENGES]
    assert "by-challenge-low" in ids and "by-variant-diverse_students-low" in ids
    compared = {c["experiment"] for c in report["paper_comparison"]}
    assert compared == set(CHALLENGES)  # the paper has a Random row at low EK in each challenge
    assert all(c["steps"] == 2000 for c in report["paper_comparison"])
    assert (bench / "report" / "report.html").stat().st_size > 10_000
