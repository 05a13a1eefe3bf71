"""What the compose benchmark left in its volume, as one JSON object on stdout.

docker/smoke.py pipes this file to ``python -`` in a container of the project image that mounts the
`bench-runs` volume at /runs, so that the run directory is read where the services wrote it, with
the project's own reader (``BenchRunDir``). It decides nothing: smoke.py checks the figures.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from benchmark.launcher import BenchRunDir

bench = Path(sys.argv[1] if len(sys.argv) > 1 else "/runs/bench")
run_dir = BenchRunDir(bench)
manifest = json.loads((bench / "manifest.json").read_text())
runs = []
for spec in manifest["runs"]:
    path = bench / "runs" / spec["run_id"]
    summary_path = path / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    log = path / "student.log"
    runs.append({
        "run_id": spec["run_id"],
        "status": run_dir.status(spec),
        "steps": summary.get("steps"),
        "planned_steps": spec["steps"],
        "resumes": summary.get("resumes"),
        # one student process writes one '"interrupted"' field at its end: 1 means run exactly once
        "student_processes": log.read_text().count('"interrupted"') if log.exists() else 0,
        "curriculum": spec["curriculum_name"],
        "curriculum_state": (bench / "daemon" / "curricula" / spec["curriculum_name"]).is_dir(),
    })
report = bench / "report"
print(json.dumps({
    "runs": runs,
    "report": sorted(p.name for p in report.iterdir()) if report.is_dir() else [],
}))
