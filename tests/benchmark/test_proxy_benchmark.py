"""The proxy benchmark: both execution paths agree, the statistics and tables, the command line."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from benchmark.proxy.cli import run_benchmark
from benchmark.proxy.execute import run_plan
from benchmark.proxy.plan import build_plan
from benchmark.proxy.stats import all_tables, markdown_table, summarise, welch_p
from teacher_service.teachers.registry import TEACHERS


@pytest.mark.slow  # over a minute: make test-slow
def test_daemon_and_in_process_paths_give_identical_runs(tmp_path):
    # ALP-GMM refits its GMM twice within 300 episodes (in the daemon's fit pool); SPDL would ask the
    # student for value estimates over the bus if the benchmark let it wait for them.
    teachers = [t for t in ("random", "alp_gmm", "spdl") if t in TEACHERS]
    report = run_benchmark(episodes=300, seeds=1, challenges=["rugged", "mostly_unfeasible"], levels=["low", "high"],
                           teachers=teachers, path="both", workers=2, out=tmp_path, progress=False)
    daemon, local = report["paths"]["daemon"]["runs"], report["paths"]["in-process"]["runs"]
    n_runs = 4 * len(teachers)
    assert len(daemon) == len(local) == n_runs
    for a, b in zip(daemon, local):
        assert a["run"] == b["run"]
        assert (a["percent_mastered"], a["curve"], a["mean_return"]) == (b["percent_mastered"], b["curve"],
                                                                         b["mean_return"])
        assert [e for e, _ in a["curve"]] == list(range(0, 301, 30))
    comparison = report["comparison"]
    assert (comparison["identical"], comparison["runs_compared"], comparison["mismatches"]) == (True, n_runs, [])
    # the runs are not all alike, so the comparison means something
    assert len({json.dumps(r["curve"]) for r in daemon}) > 2
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["comparison"]["identical"] and len(saved["paths"]["daemon"]["runs"]) == n_runs
    assert "| Teacher | Mostly unf. | Rugged dif. |" in (tmp_path / "tables.md").read_text()
    assert (tmp_path / "proxy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow  # a statistical benchmark over many seeds: make test-slow
def test_alp_gmm_clearly_beats_random_on_the_mostly_unfeasible_student():
    plan = build_plan(["mostly_unfeasible"], ["low"], [0, 1, 2], 3000, ["random", "alp_gmm"])
    runs = run_plan(plan, "in-process", workers=0, progress=False)
    final = {t: [r["percent_mastered"] for r in runs if r["run"]["teacher"] == t] for t in ("random", "alp_gmm")}
    # Random wastes two thirds of its tasks on unfeasible heights; ALP-GMM finds the learnable band.
    assert np.mean(final["alp_gmm"]) >= np.mean(final["random"]) + 10, final
    assert min(final["alp_gmm"]) > max(final["random"]), final
    assert welch_p(final["alp_gmm"], final["random"]) < 0.05
    cell = summarise(runs)["low"]["mostly_unfeasible"]["alp_gmm"]
    assert cell["vs_random"] == "above" and cell["n"] == 3


def _record(challenge, level, teacher, value, seed):
    return {"run": {"challenge": challenge, "level": level, "teacher": teacher, "seed": seed},
            "percent_mastered": value}


def test_tables_show_dashes_stars_and_bold_like_the_paper():
    runs = []
    for level in ("none", "low"):
        for seed, (rnd, alp, adr) in enumerate([(10, 30, 1), (12, 32, 2), (11, 31, 3)]):
            runs.append(_record("mostly_unfeasible", level, "random", rnd, seed))
            runs.append(_record("mostly_unfeasible", level, "alp_gmm", alp, seed))
            runs.append(_record("rugged", level, "random", 20 + seed, seed))
            runs.append(_record("rugged", level, "alp_gmm", [18, 23, 21][seed], seed))  # not significant
            if level == "low":
                runs.append(_record("mostly_unfeasible", level, "adr", adr, seed))
                runs.append(_record("rugged", level, "adr", 2 * adr, seed))
    summary, text = all_tables(runs, ["none", "low"], ["mostly_unfeasible", "rugged"], episodes=1000, seeds=3)
    none_table, low_table = text.strip().split("\n\n**Table (low)")
    lines = {line.split(" | ")[0]: line for line in none_table.splitlines() if line.startswith("| ")}
    assert lines["| Teacher"] == "| Teacher | Mostly unf. | Rugged dif. |"
    assert lines["| Random"] == "| Random | 11.0 (± 1.0) | **21.0 (± 1.0)** |"
    assert lines["| ADR"] == "| ADR | - | - |"  # ADR cannot run without expert knowledge
    assert lines["| ALP-GMM"] == "| ALP-GMM | **31.0 (± 1.0)** *↑ | 20.7 (± 2.5) |"
    assert "| ADR | 2.0 (± 1.0) *↓ | 4.0 (± 2.0) *↓ |" in low_table
    assert "**no** expert knowledge" in none_table and "above / below Random" in none_table
    assert summary["low"]["rugged"]["alp_gmm"]["vs_random"] is None
    assert summary["low"]["rugged"]["random"]["p_vs_random"] is None
    # a teacher that could run but has no runs is shown as missing, not as unable to run
    assert "| ADR | n/a |" in markdown_table(summary, "low", ["forgetting"], ["adr"])


def test_welch_p_is_none_when_undefined():
    assert welch_p([1.0], [2.0, 3.0]) is None
    assert welch_p([5.0, 5.0], [5.0, 5.0]) is None
    assert welch_p([1.0, 2.0, 3.0], [11.0, 12.0, 13.0]) < 0.01


def test_command_line_runs_in_process_and_prints_the_tables(tmp_path):
    out = subprocess.run([sys.executable, "-m", "tma", "bench", "proxy", "--path", "in-process", "--episodes", "60",
                          "--seeds", "2", "--challenges", "diverse", "--levels", "none", "--teachers", "random", "riac",
                          "--workers", "0", "--no-plot", "--quiet", "--out", str(tmp_path)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "| Teacher | Diverse stud. |" in out.stdout and "| RIAC |" in out.stdout
    assert "Diverse stud. pools 2 student profiles per seed" in out.stdout
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["statistics"]["none"]["diverse"]["riac"]["n"] == 4  # 2 seeds x 2 profiles
    bad = subprocess.run([sys.executable, "-m", "benchmark.proxy", "--episodes", "0"], capture_output=True,
                         text=True, timeout=60)
    assert bad.returncode == 2 and "must be >= 1" in bad.stderr
