"""The report's tables, shaped like the paper's, as data, and their Markdown and HTML renderings.

* :func:`by_ek_table` (Table 3): one experiment; rows teachers, columns expert-knowledge levels.
* :func:`by_challenge_table` (Tables 4-6): one level; rows teachers, columns experiments.
* :func:`by_variant_table` (Table 7): one experiment and level; columns its variants and *Overall*.
* :func:`pairwise_table`: Welch p between every pair of teachers (one experiment and level).

A cell is ``mean ± std`` of the final % mastered over seeds (sample std, ddof=1; ``–`` for a single
seed).  Bold: the best mean of the column (as displayed, to one decimal; ties all bold).  ``*``:
Welch's t-test against Random gives p < 0.05 (``*↓`` when below Random).  ``†``: some of the
cell's runs are unfinished (their last evaluation counts).  ``‡``: Random's runs of another level
(Random uses no expert knowledge).  ``-``: the teacher cannot run at this level; ``n/a``: not run.
Rows follow the paper's order (Random, ADR, ALP-GMM, Covar-GMM, GoalGAN, RIAC, SPDL, Setter-Solver).
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from typing import Any, Sequence

from .analysis import Analysis, Population
from .labels import BASELINE, can_run, ek_label, experiment_label, teacher_label
from .model import POOLED
from .stats import ALPHA, significant

MARK_UNFINISHED, MARK_BORROWED = "†", "‡"


@dataclass
class Cell:
    text: str
    mean: float | None = None
    std: float | None = None
    n: int = 0
    bold: bool = False
    star: bool = False
    below: bool = False
    marks: str = ""
    p: float | None = None

    def markdown(self) -> str:
        text = f"**{self.text}**" if self.bold else self.text
        if self.star:
            text += " \\*" + ("↓" if self.below else "")
        return text + self.marks

    def html(self) -> str:
        text = html.escape(self.text)
        if self.bold:
            text = f"<b>{text}</b>"
        if self.star:
            text += f'<sup class="star">*{"↓" if self.below else ""}</sup>'
        return text + html.escape(self.marks)

    def as_dict(self) -> dict[str, Any]:
        return {"text": self.text, "mean": self.mean, "std": self.std, "n": self.n, "bold": self.bold,
                "star": self.star, "below_random": self.below, "marks": self.marks, "p": self.p}


@dataclass
class Table:
    id: str
    title: str
    columns: list[str]
    rows: list[str]
    cells: list[list[Cell]]
    caption: str = ""
    corner: str = "Teacher"
    meta: dict[str, Any] = field(default_factory=dict)

    def markdown(self) -> str:
        lines = [f"**{self.title}**", ""]
        lines.append("| " + " | ".join([self.corner, *self.columns]) + " |")
        lines.append("|---" * (len(self.columns) + 1) + "|")
        for label, row in zip(self.rows, self.cells):
            lines.append("| " + " | ".join([label, *(c.markdown() for c in row)]) + " |")
        if self.caption:
            lines += ["", self.caption]
        return "\n".join(lines)

    def html(self) -> str:
        head = "".join(f"<th>{html.escape(c)}</th>" for c in [self.corner, *self.columns])
        body = "".join("<tr><th>" + html.escape(label) + "</th>" + "".join(f"<td>{c.html()}</td>" for c in row)
                       + "</tr>" for label, row in zip(self.rows, self.cells))
        caption = f"<p class=\"caption\">{html.escape(self.caption)}</p>" if self.caption else ""
        return (f'<h3 id="{html.escape(self.id)}">{html.escape(self.title)}</h3>'
                f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>{caption}")

    def as_dict(self) -> dict[str, Any]:
        return {"id": self.id, "title": self.title, "columns": self.columns, "rows": self.rows,
                "cells": [[c.as_dict() for c in row] for row in self.cells], "caption": self.caption, **self.meta}


def format_mean_std(mean: float, std: float | None) -> str:
    return f"{mean:.1f} ± {std:.1f}" if std is not None else f"{mean:.1f} ± –"


def population_cell(pop: Population | None, teacher: str, ek: str, borrowed: bool = False) -> Cell:
    if pop is None:
        return Cell("-" if not can_run(teacher, ek) else "n/a")
    if not pop.final_values:
        return Cell("no eval yet", n=len(pop.runs))
    cell = Cell(format_mean_std(pop.final.mean, pop.final.std), pop.final.mean, pop.final.std, pop.final.n,
                p=pop.p_vs_random)
    if teacher != BASELINE and significant(pop.p_vs_random):
        cell.star, cell.below = True, pop.direction == "below"
    cell.marks = (MARK_UNFINISHED if pop.unfinished else "") + (MARK_BORROWED if borrowed else "")
    return cell


def _bold_best(cells: list[list[Cell]]) -> None:
    for j in range(len(cells[0]) if cells else 0):
        means = [round(row[j].mean, 1) for row in cells if row[j].mean is not None]
        if means:
            for row in cells:
                row[j].bold = row[j].mean is not None and round(row[j].mean, 1) == max(means)


def _caption(pops: Sequence[Population], borrowed: bool, at_step: int | None) -> str:
    ns = sorted({p.final.n for p in pops if p.final_values})
    steps = sorted({s for p in pops for s in p.final_steps})
    unfinished = sum(p.unfinished for p in pops)
    n_text = (f"{ns[0]}" if len(ns) == 1 else f"{ns[0]}–{ns[-1]}") if ns else "0"
    if not steps:
        when = "(no evaluation yet)"
    elif len(steps) == 1:
        when = f"after {steps[0]:,} steps"
    else:
        when = f"at each run's {'last evaluation' if at_step is None else f'last evaluation up to step {at_step:,}'} " \
               f"(steps {steps[0]:,}–{steps[-1]:,})"
    parts = [f"% of test tasks mastered {when}: mean ± sample std (ddof=1) over {n_text} seed(s) per cell.",
             "Bold: best mean of the column.",
             f"\\*: Welch's t-test against Random, p < {ALPHA} (↓: below Random)."]
    if unfinished:
        parts.append(f"{MARK_UNFINISHED}: some runs unfinished, counted at their last evaluation.")
    if borrowed:
        parts.append(f"{MARK_BORROWED}: Random's runs at another level (Random uses no expert knowledge).")
    parts.append("-: cannot run at this level; n/a: not run; no eval yet: runs without an evaluation.")
    return " ".join(parts)


def _grid(analysis: Analysis, table_id: str, title: str, rows: list[str],
          columns: list[tuple[str, str, str, str]], **meta: Any) -> Table:
    """``columns``: (label, experiment, variant, ek) of each column."""
    cells, pops, any_borrowed = [], [], False
    for teacher in rows:
        row = []
        for _, experiment, variant, ek in columns:
            pop, borrowed = analysis.cell(experiment, variant, ek, teacher)
            cell = population_cell(pop, teacher, ek, borrowed)
            if cell.mean is not None:
                pops.append(pop)
                any_borrowed |= borrowed
            row.append(cell)
        cells.append(row)
    _bold_best(cells)
    table = Table(table_id, title, [c[0] for c in columns], [teacher_label(t) for t in rows], cells,
                  meta={"teachers": rows, "column_keys": [list(c[1:]) for c in columns], **meta})
    table.caption = _caption(pops, any_borrowed, analysis.at_step)
    return table


def by_ek_table(analysis: Analysis, experiment: str) -> Table:
    variant = analysis.main_variant(experiment)
    columns = [(ek_label(ek), experiment, variant, ek) for ek in analysis.eks(experiment)]
    pooled = " (all variants pooled)" if variant == POOLED else ""
    return _grid(analysis, f"by-ek-{experiment}", f"{experiment_label(experiment)}{pooled}: by expert knowledge",
                 analysis.teachers(experiment), columns, kind="by_ek", experiment=experiment, variant=variant)


def by_challenge_table(analysis: Analysis, ek: str) -> Table:
    experiments = [e for e in analysis.experiments() if ek in analysis.eks(e)]
    columns = [(experiment_label(e), e, analysis.main_variant(e), ek) for e in experiments]
    teachers = [t for t in analysis.teachers() if any(t in analysis.teachers(e) for e in experiments)]
    if BASELINE not in teachers and any(analysis.baseline(e, analysis.main_variant(e), ek)[0] for e in experiments):
        teachers.insert(0, BASELINE)
    return _grid(analysis, f"by-challenge-{ek}", f"{ek_label(ek)}: by challenge", teachers, columns,
                 kind="by_challenge", ek=ek)


def by_variant_table(analysis: Analysis, experiment: str, ek: str) -> Table:
    columns = [(v, experiment, v, ek) for v in analysis.variants(experiment)]
    columns.append(("Overall", experiment, POOLED, ek))
    return _grid(analysis, f"by-variant-{experiment}-{ek}", f"{experiment_label(experiment)}, {ek_label(ek)}: by variant",
                 analysis.teachers(experiment), columns, kind="by_variant", experiment=experiment, ek=ek)


def pairwise_table(analysis: Analysis, experiment: str, variant: str, ek: str) -> Table:
    data = analysis.pairwise(experiment, variant, ek)
    teachers = data["teachers"]
    cells = []
    for a in teachers:
        row = []
        for b in teachers:
            p = data["p"][a][b]
            if a == b:
                row.append(Cell("·"))
            elif p is None:
                row.append(Cell("n/a"))
            else:
                row.append(Cell(f"{p:.3f}" if p >= 0.001 else f"{p:.1e}", p=p, star=significant(p)))
        cells.append(row)
    labels = [teacher_label(t) for t in teachers]
    pooled = " (all variants pooled)" if variant == POOLED else ""
    return Table(f"pairwise-{experiment}-{ek}", f"{experiment_label(experiment)}{pooled}, {ek_label(ek)}: "
                 "Welch p between teachers", labels, labels, cells,
                 caption=f"Two-sided Welch's t-test between the final % mastered of the two teachers' seeds; "
                         f"\\*: p < {ALPHA}; n/a: fewer than 2 seeds on a side or no variance.",
                 meta={"kind": "pairwise", "experiment": experiment, "variant": variant, "ek": ek,
                       "teachers": teachers, "p": data["p"]})


def all_tables(analysis: Analysis) -> list[Table]:
    """Every table of the report: per experiment by level, per level by challenge (two or more
    experiments), per experiment with several variants by variant, and the pairwise tests."""
    tables = [by_ek_table(analysis, e) for e in analysis.experiments()]
    if len(analysis.experiments()) > 1:
        tables += [by_challenge_table(analysis, ek) for ek in analysis.eks()]
    for e in analysis.experiments():
        if len(analysis.variants(e)) > 1:
            tables += [by_variant_table(analysis, e, ek) for ek in analysis.eks(e)]
    for e in analysis.experiments():
        for ek in analysis.eks(e):
            if len(analysis.teachers(e)) > 1:
                tables.append(pairwise_table(analysis, e, analysis.main_variant(e), ek))
    return tables
