"""What a report is made of: one loaded run, its evaluations and curriculum records, and the error type.

A :class:`Run` is everything the report reads from one single-run directory (``tma student train``'s
``config.json``, ``log.jsonl``, ``summary.json``), already placed in its group:
``(experiment, variant, ek, teacher)`` (:attr:`Run.key`).  Loading lives in :mod:`.loading`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

POOLED = "*"
"""Variant name of a population pooled over every variant of an experiment (the paper's diverse
students pool 4 student/body pairs; Table 7's *overall* pools 3 bodies)."""


class ReportError(Exception):
    """Bad input: a path that is not a run dir, an unreadable or corrupt file.  One line of text."""


class GroupKey(NamedTuple):
    experiment: str
    variant: str
    ek: str
    teacher: str

    def label(self) -> str:
        return f"{self.experiment}/{self.variant}/{self.teacher}-{self.ek}"


@dataclass(frozen=True)
class Evaluation:
    step: int
    percent_mastered: float
    returns: tuple[float, ...] | None = None
    final: bool = False


@dataclass(frozen=True)
class CurriculumRecord:
    """Non-exploratory samples of the teacher at ``step``: an ``(n, d)`` array in the teacher's space."""

    step: int
    samples: np.ndarray
    complete: bool = True


@dataclass(frozen=True)
class SpaceInfo:
    names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]


@dataclass
class Run:
    path: Path
    run_id: str
    experiment: str
    variant: str
    ek: str
    teacher: str
    seed: int | None
    algo: str | None = None
    body: str | None = None
    source: str = "single"  # "bench" when the run belongs to a benchmark run dir or has a bench block
    target_steps: int | None = None
    eval_every: int | None = None
    steps_reached: int = 0
    finished: bool = False
    interrupted: bool = False
    episodes: int = 0
    evaluations: list[Evaluation] = field(default_factory=list)
    episode_steps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    episode_returns: np.ndarray = field(default_factory=lambda: np.zeros(0))
    curriculum: list[CurriculumRecord] = field(default_factory=list)
    resets: list[int] = field(default_factory=list)
    test_tasks: list[dict[str, float]] = field(default_factory=list)
    space: SpaceInfo | None = None
    skipped_lines: int = 0
    warnings: list[str] = field(default_factory=list)

    @property
    def key(self) -> GroupKey:
        return GroupKey(self.experiment, self.variant, self.ek, self.teacher)

    def eval_at(self, step: int | None) -> Evaluation | None:
        """The last evaluation (``step`` None), or the last one at or before ``step``."""
        chosen = None
        for e in self.evaluations:
            if step is None or e.step <= step:
                chosen = e
        return chosen

    def status(self) -> dict[str, Any]:
        last = self.evaluations[-1] if self.evaluations else None
        return {
            "run_id": self.run_id, "path": str(self.path), "experiment": self.experiment, "variant": self.variant,
            "ek": self.ek, "teacher": self.teacher, "seed": self.seed, "source": self.source,
            "finished": self.finished, "interrupted": self.interrupted, "steps_reached": self.steps_reached,
            "target_steps": self.target_steps, "episodes": self.episodes, "evaluations": len(self.evaluations),
            "last_eval_step": last.step if last else None,
            "last_percent_mastered": last.percent_mastered if last else None,
            "curriculum_records": len(self.curriculum), "resets": list(self.resets),
            "skipped_lines": self.skipped_lines, "warnings": list(self.warnings),
        }


@dataclass(frozen=True)
class MissingRun:
    """A run a benchmark manifest lists whose directory holds no log yet (not started)."""

    run_id: str
    path: Path
    spec: dict[str, Any]
