"""A benchmark run directory: its manifest, the per-run directories, and what state each run is in.

    RUN_DIR/
      manifest.json             format, experiments, profile, code version, machine, the run specs
      daemon/                   the teacher daemon's state (curricula survive a relaunch)
      runs/<run_id>/            one ``tma student train`` run dir per seed: config.json, log.jsonl,
                                checkpoint.pt, summary.json (when finished), student.log, claim.json
      failures.jsonl            one line per student process that exited with an error

A run is *done* when its ``summary.json`` says it reached its step budget uninterrupted: it is never
run again. A run with a ``checkpoint.pt`` and no such summary resumes from the checkpoint. The
manifest only grows: relaunching with more experiments, teachers or seeds adds runs, and a
relaunch whose run spec differs from the recorded one for the same run id is refused.
"""

from __future__ import annotations

import fcntl
import json
import os
import platform
import subprocess
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Sequence

from protocol.files import write_atomically

FORMAT = "tma-bench-run/1"
MANIFEST = "manifest.json"
FAILURES = "failures.jsonl"


class RunDirError(Exception):
    """The run directory cannot be used as asked (another profile, a changed spec, a bad manifest)."""


def code_version(root: Path | None = None) -> dict[str, Any]:
    """The git commit of the code (and whether the tree had changes), or the package version."""
    root = root or Path(__file__).resolve().parents[2]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                                timeout=10).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                                    capture_output=True, text=True, timeout=10).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        commit, dirty = "", False
    from importlib.metadata import PackageNotFoundError, version
    try:
        package = version("teachmyagent-bus")
    except PackageNotFoundError:
        package = None
    return {"git_commit": commit or None, "git_dirty": dirty if commit else None, "package_version": package}


def machine_info() -> dict[str, Any]:
    info: dict[str, Any] = {"host": platform.node(), "platform": platform.platform(),
                            "python": platform.python_version(), "cpus": os.cpu_count()}
    try:
        import torch
        info["torch"] = torch.__version__
        info["cuda"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    except ImportError:
        info["torch"] = None
    return info


class BenchRunDir:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.runs_root = self.path / "runs"
        self.daemon_state = self.path / "daemon"

    # ---------------------------------------------------------------------------------- manifest
    @contextmanager
    def _locked(self) -> Iterator[None]:
        self.path.mkdir(parents=True, exist_ok=True)
        with open(self.path / "manifest.lock", "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)

    def read_manifest(self) -> dict[str, Any] | None:
        path = self.path / MANIFEST
        if not path.exists():
            return None
        try:
            manifest = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise RunDirError(f"{path} is not valid JSON ({e})") from e
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise RunDirError(f"{path} is not a {FORMAT} manifest")
        return manifest

    def record(self, experiments: Sequence[str], profile: str, specs: Sequence[dict[str, Any]]) -> dict[str, Any]:
        """Add these runs to the manifest (creating it); returns the manifest. Safe against
        concurrent workers (``tma bench worker`` replicas) through a file lock."""
        with self._locked():
            manifest = self.read_manifest()
            if manifest is None:
                manifest = {"format": FORMAT, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "profile": profile,
                            "experiments": [], "code_version": code_version(), "machine": machine_info(), "runs": []}
            elif manifest["profile"] != profile:
                raise RunDirError(f"{self.path} holds a {manifest['profile']!r} profile run; "
                                  f"use another run dir for the {profile!r} profile")
            known = {run["run_id"]: run for run in manifest["runs"]}
            for spec in specs:
                old = known.get(spec["run_id"])
                if old is None:
                    manifest["runs"].append(spec)
                    known[spec["run_id"]] = spec
                elif old != spec:
                    changed = sorted(k for k in set(old) | set(spec) if old.get(k) != spec.get(k))
                    raise RunDirError(f"run {spec['run_id']} is recorded with other settings ({', '.join(changed)}); "
                                      "use another run dir")
            for name in experiments:
                if name not in manifest["experiments"]:
                    manifest["experiments"].append(name)
            manifest.setdefault("launches", []).append({"time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                                        "code_version": code_version(), "host": platform.node()})
            write_atomically(self.path / MANIFEST, json.dumps(manifest, indent=2))
            return manifest

    # ---------------------------------------------------------------------------------- runs
    def run_path(self, run_id: str) -> Path:
        return self.runs_root / run_id

    def status(self, spec: dict[str, Any]) -> str:
        """``done``, ``partial`` (a checkpoint to resume from) or ``new``."""
        path = self.run_path(spec["run_id"])
        summary = path / "summary.json"
        if summary.exists():
            try:
                data = json.loads(summary.read_text())
            except json.JSONDecodeError:
                data = {}
            if not data.get("interrupted", True) and int(data.get("steps", -1)) >= int(spec["steps"]):
                return "done"
        return "partial" if (path / "checkpoint.pt").exists() else "new"

    def record_failure(self, run_id: str, returncode: int, tail: str) -> None:
        with self._locked(), open(self.path / FAILURES, "a") as f:
            f.write(json.dumps({"time": time.time(), "run_id": run_id, "returncode": returncode,
                                "stderr_tail": tail[-2000:]}) + "\n")
