"""Our cells beside the paper's published ones (``--compare-paper``).

The paper's numbers come from :func:`benchmark.paper.load_paper_results` (a list of ``PaperCell``:
table, experiment, ek, variant, teacher, mean, std), imported only when no cells are passed in.
A population of ours is matched to a paper cell by (experiment, level, teacher), names compared
through :mod:`.labels`' canonical spellings.  The experiment's main population (its only variant,
or the pool of all) matches a paper cell without a variant (or ``overall``); a single variant of a
multi-variant experiment matches the paper cell whose variant name equals or is contained in ours
(``classic_bipedal`` in ``sac-classic_bipedal``).

*Within the seeds' spread* is ``|ours - paper| <= max(our std, paper std)``: the two means differ by
no more than one standard deviation of seed-to-seed variation, whichever population's is larger (a
std that is unknown, such as ours from one seed, counts as 0).  It reads the spread the paper itself
reports and needs no seed count, so it works for one-seed runs.  Beside it, ``welch_p`` is the
Welch test from both means, stds and seed counts (:func:`.stats.welch_p_from_stats`; the paper's
seed counts: 32 per cell in Tables 3-6, 128 for the diverse students, 16 per body and 48 overall in
Table 7), ``None`` below 2 seeds of ours.

Every cell of the paper is at 20M steps.  ``steps`` / ``steps_max`` are the steps of our earliest
and latest final evaluations in the population; below 20M the difference mostly measures the
shorter budget, and the table's caption says so.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Sequence

from ..units import short_count
from .analysis import Analysis, Population
from .labels import (canonical_ek, canonical_experiment, canonical_teacher, ek_label, experiment_label, ordered_eks,
                     ordered_experiments, ordered_teachers, squash, teacher_label)
from .model import POOLED
from .stats import welch_p_from_stats
from .tables import Cell, Table, format_mean_std

POOLED_NAMES = {"", "overall", "all", "pooled"}
PAPER_STEPS = 20_000_000


@dataclass(frozen=True)
class Comparison:
    experiment: str
    variant: str
    ek: str
    teacher: str
    table: str
    mean: float
    std: float | None
    n: int
    steps: int
    steps_max: int
    paper_mean: float
    paper_std: float | None
    paper_n: int | None
    difference: float
    within_spread: bool
    welch_p: float | None
    unfinished_runs: int

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _get(cell: Any, name: str) -> Any:
    return cell.get(name) if isinstance(cell, dict) else getattr(cell, name, None)


def paper_seed_count(table: str, experiment: str, variant: str | None) -> int | None:
    """The number of seeds behind one of the paper's cells (appendix D)."""
    number = "".join(ch for ch in str(table) if ch.isdigit())
    exp = canonical_experiment(experiment)
    if number == "7" or exp == "parkour":
        return 48 if squash(variant or "") in POOLED_NAMES else 16
    if exp == "diverse_students" and squash(variant or "") in POOLED_NAMES:
        return 128
    return 32 if number in {"3", "4", "5", "6"} else None


def within_spread(ours: float, our_std: float | None, paper: float, paper_std: float | None) -> bool:
    """``|ours - paper| <= max(our std, paper std)`` (an unknown std counts as 0)."""
    return abs(ours - paper) <= max(our_std or 0.0, paper_std or 0.0)


def _match(pop: Population, main: bool, candidates: Sequence[Any]) -> Any | None:
    """A paper cell of the same variant first; for the main population, else the pooled cell."""
    ours = squash(pop.key.variant)
    for cell in candidates:
        theirs = squash(_get(cell, "variant") or "")
        if pop.key.variant != POOLED and theirs not in POOLED_NAMES and (theirs == ours or theirs in ours):
            return cell
    if main:
        for cell in candidates:
            if squash(_get(cell, "variant") or "") in POOLED_NAMES:
                return cell
    return None


def load_cells(paper_cells: Iterable[Any] | None) -> list[Any]:
    if paper_cells is None:
        from benchmark.paper import load_paper_results  # another part of the benchmark; imported on demand

        paper_cells = load_paper_results()
    if isinstance(paper_cells, dict):
        paper_cells = paper_cells.values()
    return [c for c in paper_cells if _get(c, "mean") is not None]


def compare_with_paper(analysis: Analysis, paper_cells: Iterable[Any] | None = None) -> list[Comparison]:
    """Every population of ours that has a final value and a paper counterpart, compared."""
    index: dict[tuple[str, str, str], list[Any]] = {}
    for cell in load_cells(paper_cells):
        key = (canonical_experiment(_get(cell, "experiment")), canonical_ek(_get(cell, "ek")),
               canonical_teacher(_get(cell, "teacher")))
        index.setdefault(key, []).append(cell)
    out = []
    for pop in analysis.populations.values():
        if not pop.final_values:
            continue
        key = pop.key
        main = key.variant == analysis.main_variant(key.experiment)
        cell = _match(pop, main, index.get((canonical_experiment(key.experiment), key.ek, key.teacher), []))
        if cell is None:
            continue
        paper_mean, paper_std = float(_get(cell, "mean")), _get(cell, "std")
        paper_std = float(paper_std) if paper_std is not None else None
        paper_n = paper_seed_count(_get(cell, "table"), key.experiment, _get(cell, "variant"))
        p = (welch_p_from_stats(pop.final.mean, pop.final.std, pop.final.n, paper_mean, paper_std, paper_n)
             if pop.final.std is not None and paper_std is not None and paper_n else None)
        out.append(Comparison(key.experiment, key.variant, key.ek, key.teacher, str(_get(cell, "table")),
                              pop.final.mean, pop.final.std, pop.final.n, min(pop.final_steps), max(pop.final_steps), paper_mean,
                              paper_std, paper_n,
                              pop.final.mean - paper_mean, within_spread(pop.final.mean, pop.final.std, paper_mean,
                                                                         paper_std), p, pop.unfinished))
    exps, eks, teachers = (ordered_experiments({c.experiment for c in out}), ordered_eks({c.ek for c in out}),
                           ordered_teachers({c.teacher for c in out}))
    out.sort(key=lambda c: (exps.index(c.experiment), c.variant != analysis.main_variant(c.experiment), c.variant,
                            eks.index(c.ek), teachers.index(c.teacher)))
    return out


def _step_range(first: int, last: int) -> str:
    return short_count(first) if first == last else f"{short_count(first)}–{short_count(last)}"


def comparison_table(comparisons: Sequence[Comparison]) -> Table:
    columns = ["Experiment", "Variant", "EK", "Ours", "n", "Steps", "Paper", "Δ (ours − paper)", "Within spread", "Welch p"]
    rows, cells = [], []
    for c in comparisons:
        rows.append(teacher_label(c.teacher))
        paper = (f"{c.paper_mean:.1f} ± {c.paper_std:.1f}" if c.paper_std is not None else f"{c.paper_mean:.1f}")
        table = f"Table {c.table}" if c.table.isdigit() else c.table
        cells.append([Cell(experiment_label(c.experiment)), Cell("all" if c.variant == POOLED else c.variant),
                      Cell(ek_label(c.ek)), Cell(format_mean_std(c.mean, c.std) + ("†" if c.unfinished_runs else ""),
                                                 c.mean, c.std, c.n),
                      Cell(str(c.n)), Cell(_step_range(c.steps, c.steps_max), c.steps),
                      Cell(f"{paper} ({table})", c.paper_mean, c.paper_std),
                      Cell(f"{c.difference:+.1f}", c.difference), Cell("yes" if c.within_spread else "no"),
                      Cell("n/a" if c.welch_p is None else f"{c.welch_p:.3f}", p=c.welch_p)])
    caption = ("Ours: mean ± sample std of the final % mastered over our seeds (†: some runs unfinished). "
               "Paper: the published mean ± std (20M steps; 32 seeds per cell in Tables 3-6, 16 per body in "
               "Table 7). Within spread: |ours − paper| ≤ max(our std, paper std). Welch p: Welch's t-test from "
               "both means, stds and seed counts (n/a under 2 seeds of ours).")
    short = sorted({(c.steps, c.steps_max) for c in comparisons if c.steps < PAPER_STEPS})
    if short:
        caption += (f" Our runs stop at {', '.join(_step_range(*s) for s in short)} steps, the paper's at 20M: "
                    "there the difference mostly measures the shorter budget, not a failure to reproduce.")
    return Table("compare-paper", "Comparison with the paper", columns, rows, cells, caption=caption,
                 meta={"kind": "compare", "comparisons": [c.as_dict() for c in comparisons]})
