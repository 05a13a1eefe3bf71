"""The report's content as a list of blocks, shared by the Markdown and HTML renderings.

A block is a :class:`Heading`, a :class:`Paragraph` (Markdown-lite text: ``**bold**``, `` `code` ``),
a :class:`Bullets` list, a :class:`~.tables.Table` or a :class:`~.figures.FigureFile`.
:func:`runs_table` is the status of every run (how far it has got).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, Union

from .figures import FigureFile
from .labels import ek_label, experiment_label, teacher_label
from .model import MissingRun, Run
from .tables import Cell, Table


@dataclass(frozen=True)
class Heading:
    level: int
    text: str


@dataclass(frozen=True)
class Paragraph:
    text: str


@dataclass(frozen=True)
class Bullets:
    items: tuple[str, ...]


Block = Union[Heading, Paragraph, Bullets, Table, FigureFile]


def _status(run: Run) -> str:
    if run.finished:
        return "finished"
    return "interrupted" if run.interrupted else "in progress"


def runs_table(runs: Sequence[Run], missing: Sequence[MissingRun]) -> Table:
    columns = ["Experiment", "Variant", "Teacher", "EK", "Seed", "Status", "Steps", "Evaluations",
               "Last eval", "Last % mastered", "Notes"]
    rows, cells = [], []
    for run in runs:
        last = run.evaluations[-1] if run.evaluations else None
        target = f" / {run.target_steps:,}" if run.target_steps else ""
        rows.append(run.run_id)
        cells.append([Cell(experiment_label(run.experiment)), Cell(run.variant), Cell(teacher_label(run.teacher)),
                      Cell(ek_label(run.ek)), Cell(str(run.seed)), Cell(_status(run)),
                      Cell(f"{run.steps_reached:,}{target}"), Cell(str(len(run.evaluations))),
                      Cell(f"{last.step:,}" if last else "-"), Cell(f"{last.percent_mastered:.1f}" if last else "-"),
                      Cell("; ".join(run.warnings))])
    for m in missing:
        rows.append(m.run_id)
        cells.append([Cell(str(m.spec.get("experiment", "?"))), Cell(str(m.spec.get("variant", "?"))),
                      Cell(teacher_label(str(m.spec.get("teacher", "?")))), Cell(ek_label(str(m.spec.get("ek", "?")))),
                      Cell(str(m.spec.get("seed", "?"))), Cell("not started"), Cell("0"), Cell("0"), Cell("-"),
                      Cell("-"), Cell("")])
    return Table("runs", "Runs", columns, rows, cells, corner="Run",
                 caption="Steps: environment steps reached (from the log, or summary.json when finished) / the "
                         "run's budget. An unfinished run counts in the tables and figures with the evaluations it has.")
