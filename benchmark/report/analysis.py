"""Seed populations of % mastered and their comparisons: what every table and figure reads.

A :class:`Population` is the runs of one group ``(experiment, variant, ek, teacher)``.  When an
experiment has several variants (student/body pairs, the paper's diverse students or Parkour bodies)
each variant is a population, and so is their pool (variant :data:`~.model.POOLED`), which is the
experiment's *main* population (the paper pools them in Tables 4-6 and Table 7's overall column).

* *final* value of a run: its last evaluation, or with ``at_step`` the last one at or before that
  step (a run with none there is left out).  Unfinished runs count with the evaluation they have.
* *curve*: at every evaluation step any run reached, the runs evaluated at exactly that step.
* *baseline*: Random on the same experiment, variant and level.  Random uses no expert knowledge,
  so where it did not run at that level, its runs at another level stand in (``borrowed``; the
  paper's Tables 4-6 also repeat one Random row), in the order none, low, high.
* every comparison is Welch's t-test (:func:`.stats.welch_p`); significant means p < 0.05.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

from .labels import BASELINE, EK_ORDER, ordered_eks, ordered_experiments, ordered_teachers
from .model import POOLED, GroupKey, Run
from .stats import Described, describe, significant, welch_p


@dataclass
class CurvePoint:
    step: int
    values: list[float]
    stats: Described
    p_vs_random: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return {"step": self.step, **self.stats.as_dict(), "values": self.values, "p_vs_random": self.p_vs_random}


@dataclass
class Population:
    key: GroupKey
    runs: list[Run]
    final_values: list[float] = field(default_factory=list)
    final_steps: list[int] = field(default_factory=list)
    final: Described = field(default_factory=lambda: describe([]))
    curve: list[CurvePoint] = field(default_factory=list)
    p_vs_random: float | None = None
    direction: str | None = None  # "above" / "below" Random when significant
    baseline: GroupKey | None = None
    baseline_borrowed: bool = False

    @property
    def unfinished(self) -> int:
        return sum(not r.finished for r in self.runs)

    @property
    def seeds(self) -> list[int | None]:
        return [r.seed for r in self.runs]

    def as_dict(self) -> dict[str, Any]:
        return {
            "experiment": self.key.experiment, "variant": self.key.variant, "ek": self.key.ek,
            "teacher": self.key.teacher, "runs": [r.run_id for r in self.runs], "seeds": self.seeds,
            "unfinished_runs": self.unfinished,
            "final": {**self.final.as_dict(), "values": self.final_values, "steps": self.final_steps,
                      "p_vs_random": self.p_vs_random, "vs_random": self.direction},
            "baseline": list(self.baseline) if self.baseline else None, "baseline_borrowed": self.baseline_borrowed,
            "curve": [p.as_dict() for p in self.curve],
        }


def _curve(runs: Sequence[Run]) -> dict[int, list[float]]:
    by_step: dict[int, list[float]] = {}
    for run in runs:
        for e in run.evaluations:
            by_step.setdefault(e.step, []).append(e.percent_mastered)
    return dict(sorted(by_step.items()))


class Analysis:
    """Every population of the loaded runs, with finals, curves and tests against Random."""

    def __init__(self, runs: Sequence[Run], at_step: int | None = None):
        self.runs = list(runs)
        self.at_step = at_step
        groups: dict[GroupKey, list[Run]] = {}
        for run in self.runs:
            groups.setdefault(run.key, []).append(run)
        variants: dict[str, set[str]] = {}
        for key in groups:
            variants.setdefault(key.experiment, set()).add(key.variant)
        pooled: dict[GroupKey, list[Run]] = {}
        for key, members in groups.items():
            if len(variants[key.experiment]) > 1:
                pooled.setdefault(key._replace(variant=POOLED), []).extend(members)
        self._variants = {e: sorted(v) for e, v in variants.items()}
        self.populations: dict[GroupKey, Population] = {}
        for key, members in {**groups, **pooled}.items():
            self.populations[key] = self._population(key, members)
        for pop in self.populations.values():
            self._compare_with_random(pop)

    # ---------------------------------------------------------------------------- building
    def _population(self, key: GroupKey, runs: list[Run]) -> Population:
        pop = Population(key, runs)
        for run in runs:
            e = run.eval_at(self.at_step)
            if e is not None:
                pop.final_values.append(e.percent_mastered)
                pop.final_steps.append(e.step)
        pop.final = describe(pop.final_values)
        pop.curve = [CurvePoint(s, v, describe(v)) for s, v in _curve(runs).items()]
        return pop

    def _compare_with_random(self, pop: Population) -> None:
        base, borrowed = self.baseline(pop.key.experiment, pop.key.variant, pop.key.ek)
        if base is None or pop.key.teacher == BASELINE:
            return
        pop.baseline, pop.baseline_borrowed = base.key, borrowed
        pop.p_vs_random = welch_p(pop.final_values, base.final_values)
        if significant(pop.p_vs_random):
            pop.direction = "above" if pop.final.mean > base.final.mean else "below"
        base_curve = {p.step: p.values for p in base.curve}
        for point in pop.curve:
            if point.step in base_curve:
                point.p_vs_random = welch_p(point.values, base_curve[point.step])

    # ---------------------------------------------------------------------------- queries
    def experiments(self) -> list[str]:
        return ordered_experiments(self._variants)

    def variants(self, experiment: str) -> list[str]:
        return list(self._variants.get(experiment, []))

    def main_variant(self, experiment: str) -> str:
        """The variant the experiment's tables use: its only one, or the pool of all."""
        variants = self.variants(experiment)
        return variants[0] if len(variants) == 1 else POOLED

    def eks(self, experiment: str | None = None) -> list[str]:
        return ordered_eks(k.ek for k in self.populations if experiment is None or k.experiment == experiment)

    def teachers(self, experiment: str | None = None) -> list[str]:
        return ordered_teachers(k.teacher for k in self.populations if experiment is None or k.experiment == experiment)

    def get(self, experiment: str, variant: str, ek: str, teacher: str) -> Population | None:
        return self.populations.get(GroupKey(experiment, variant, ek, teacher))

    def cell(self, experiment: str, variant: str, ek: str, teacher: str) -> tuple[Population | None, bool]:
        """A table cell's population; for Random, a borrowed one from another level if need be."""
        if teacher == BASELINE:
            return self.baseline(experiment, variant, ek)
        return self.get(experiment, variant, ek, teacher), False

    def baseline(self, experiment: str, variant: str, ek: str) -> tuple[Population | None, bool]:
        """Random's population for this experiment, variant and level, and whether it is borrowed."""
        own = self.get(experiment, variant, ek, BASELINE)
        if own is not None and own.final_values:
            return own, False
        for other in list(EK_ORDER) + self.eks(experiment):
            pop = self.get(experiment, variant, other, BASELINE)
            if other != ek and pop is not None and pop.final_values:
                return pop, True
        return own, False

    def pairwise(self, experiment: str, variant: str, ek: str) -> dict[str, Any]:
        """Welch p between the final values of every pair of teachers at one level."""
        teachers = [t for t in self.teachers(experiment) if self.cell(experiment, variant, ek, t)[0] is not None]
        values = {t: self.cell(experiment, variant, ek, t)[0].final_values for t in teachers}
        matrix = {a: {b: (welch_p(values[a], values[b]) if a != b else None) for b in teachers} for a in teachers}
        return {"experiment": experiment, "variant": variant, "ek": ek, "teachers": teachers, "p": matrix}

    def as_dict(self) -> list[dict[str, Any]]:
        keys = sorted(self.populations, key=lambda k: (self.experiments().index(k.experiment), k.variant,
                                                       self.eks().index(k.ek), self.teachers().index(k.teacher)))
        return [self.populations[k].as_dict() for k in keys]


def steps_summary(runs: Iterable[Run]) -> dict[str, Any]:
    runs = list(runs)
    return {"runs": len(runs), "finished": sum(r.finished for r in runs),
            "in_progress": sum(not r.finished and not r.interrupted for r in runs),
            "interrupted": sum(r.interrupted for r in runs),
            "without_evaluation": sum(not r.evaluations for r in runs)}
