"""Where each run of a benchmark run dir stands, read from its files while students write them:
``tma bench status`` and the launcher's periodic progress lines.

A run's position comes from the tail of its ``log.jsonl`` (the last step logged, the last timing
record's rate, the last evaluation), or from ``summary.json`` once it stopped. Reading a tail keeps
this cheap on 20M-step logs: the file is read backwards in chunks, only as far as the last
evaluation (and never more than ``MAX_TAIL`` bytes).
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from ..units import short_count
from .claims import is_claimed
from .rundir import BenchRunDir

CHUNK = 64 * 1024
MAX_TAIL = 8 * 1024 * 1024


@dataclass
class RunProgress:
    run_id: str
    state: str                        # done, running, partial (to resume), new
    steps: int                        # env steps logged so far
    budget: int
    steps_per_s: float | None = None  # the last timing record's rate (while running)
    eval_step: int | None = None      # the last evaluation
    percent_mastered: float | None = None

    @property
    def fraction(self) -> float:
        return min(1.0, self.steps / self.budget) if self.budget else 1.0

    @property
    def seconds_left(self) -> float | None:
        if self.state != "running" or not self.steps_per_s:
            return None
        return max(0, self.budget - self.steps) / self.steps_per_s

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "seconds_left": self.seconds_left}


def _tail_records(log: Path) -> list[dict[str, Any]]:
    """The complete records at the end of ``log``, oldest first, back to (and with) the last eval."""
    try:
        size = log.stat().st_size
    except FileNotFoundError:
        return []
    records: list[dict[str, Any]] = []
    with open(log, "rb") as f:
        end, carry = size, b""
        while end > 0 and size - end < MAX_TAIL:
            start = max(0, end - CHUNK)
            f.seek(start)
            data = f.read(end - start) + carry
            lines = data.split(b"\n")
            carry = lines[0] if start > 0 else b""  # maybe cut: completed by the next chunk back
            chunk: list[dict[str, Any]] = []
            for line in (lines[1:] if start > 0 else lines):
                try:
                    chunk.append(json.loads(line))
                except ValueError:
                    continue  # an empty line, or the half-written last one
            records[:0] = chunk
            end = start
            if any(r.get("kind") == "eval" for r in chunk):
                break
    return records


def read_progress(run_dir: BenchRunDir, spec: dict[str, Any]) -> RunProgress:
    path = run_dir.run_path(spec["run_id"])
    progress = RunProgress(spec["run_id"], run_dir.status(spec), 0, int(spec["steps"]))
    if progress.state != "done" and is_claimed(path):
        progress.state = "running"
    for record in _tail_records(path / "log.jsonl"):
        if isinstance(record.get("step"), int):
            progress.steps = max(progress.steps, record["step"])
        if record.get("kind") == "timing":
            progress.steps_per_s = record.get("steps_per_s")
        elif record.get("kind") == "eval":
            progress.eval_step, progress.percent_mastered = record["step"], record.get("percent_mastered")
    return progress


def read_all(run_dir: BenchRunDir, specs: Sequence[dict[str, Any]] | None = None) -> list[RunProgress]:
    """Every run of ``specs`` (default: the manifest's)."""
    if specs is None:
        manifest = run_dir.read_manifest()
        specs = manifest["runs"] if manifest else []
    return [read_progress(run_dir, spec) for spec in specs]


def _duration(seconds: float) -> str:
    minutes = int(round(seconds / 60))
    return f"{minutes // 60} h {minutes % 60:02d} min" if minutes >= 60 else f"{minutes} min"


def describe(p: RunProgress) -> str:
    line = f"{p.run_id}: {p.state}, {short_count(p.steps)}/{short_count(p.budget)} steps ({100 * p.fraction:.0f}%)"
    if p.state == "running" and p.steps_per_s:
        line += f", {p.steps_per_s:.0f} steps/s"
        if p.seconds_left is not None:
            line += f", about {_duration(p.seconds_left)} left"
    if p.eval_step is not None and p.percent_mastered is not None:
        line += f"; {p.percent_mastered:.1f}% mastered at {short_count(p.eval_step)}"
    return line


def totals(progress: Sequence[RunProgress]) -> str:
    states = {state: sum(p.state == state for p in progress) for state in ("done", "running", "partial", "new")}
    steps, budget = sum(p.steps for p in progress), sum(p.budget for p in progress)
    share = 100 * steps / budget if budget else 100.0
    return (f"{len(progress)} runs: " + ", ".join(f"{n} {state}" for state, n in states.items())
            + f"; {short_count(steps)} of {short_count(budget)} steps ({share:.0f}%)")


class ProgressPrinter:
    """Every ``every_s``, a line per running run of ``specs`` (the launcher's progress)."""

    def __init__(self, run_dir: BenchRunDir, specs: Sequence[dict[str, Any]], every_s: float,
                 say: Callable[[str], None]):
        self.run_dir, self.specs, self.every_s, self.say = run_dir, list(specs), every_s, say
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bench-progress", daemon=True)

    def __enter__(self) -> "ProgressPrinter":
        if self.every_s > 0:
            self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    def _loop(self) -> None:
        while not self._stop.wait(self.every_s):
            try:
                progress = read_all(self.run_dir, self.specs)
                running = [p for p in progress if p.state == "running"]
                if running:
                    self.say(f"progress {time.strftime('%H:%M')}: {totals(progress)}")
                    for p in running:
                        self.say("  " + describe(p))
            except Exception as e:  # a progress line must never stop a benchmark
                self.say(f"progress: could not read the run dir ({e})")


def status_lines(run_dir: BenchRunDir) -> list[str]:
    progress = read_all(run_dir)
    return [totals(progress)] + ["  " + describe(p) for p in progress]


