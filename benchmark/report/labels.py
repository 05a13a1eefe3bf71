"""Names, display labels, order and colours of teachers, experiments and expert-knowledge levels.

Teachers are keyed by their registry names (``alp_gmm``...) and shown with the paper's labels, in
the paper's row order (Tables 4-7): Random, ADR, ALP-GMM, Covar-GMM, GoalGAN, RIAC, SPDL,
Setter-Solver; unknown names follow, sorted.  Experiments are keyed by the benchmark catalogue's names
(``forgetting_student``, ``rugged_difficulty``...); :func:`canonical_experiment` maps other usual
spellings (``Mostly unf.``, ``forgetting``, ``rugged``...) onto them, for grouping, labels, column
order and matching the paper's cells; an unknown name is kept as it is.  Teacher labels and which
teacher can run at which level come from the teacher registry (``teacher_label``, ``can_run``).
"""

from __future__ import annotations

import re
from typing import Iterable

from teacher_service.teachers.registry import can_run, teacher_label  # can_run: for the report modules

BASELINE = "random"

TEACHER_ORDER = ("random", "adr", "alp_gmm", "covar_gmm", "goal_gan", "riac", "spdl", "setter_solver")

EK_ORDER = ("none", "low", "high")
EK_LABELS = {"none": "No EK", "low": "Low EK", "high": "High EK"}
EK_ALIASES = {"no": "none", "none": "none", "low": "low", "high": "high"}

ORIGINAL = "stump_tracks"
EXPERIMENT_ORDER = ("stump_tracks", "mostly_unfeasible", "mostly_trivial", "forgetting_student", "rugged_difficulty",
                    "diverse_students", "parkour", "grid_search")
"""The benchmark catalogue's experiment names (``benchmark/catalogue/experiments.toml``), paper order."""
EXPERIMENT_LABELS = {"stump_tracks": "Stump Tracks", "mostly_unfeasible": "Mostly unf.",
                     "mostly_trivial": "Mostly triv.", "forgetting_student": "Forgetting stud.",
                     "rugged_difficulty": "Rugged dif.", "diverse_students": "Diverse stud.", "parkour": "Parkour",
                     "grid_search": "Grid search"}
_EXPERIMENT_ALIASES = {
    "stumptracks": "stump_tracks", "original": "stump_tracks", "originalstumptracks": "stump_tracks",
    "mostlyunfeasible": "mostly_unfeasible", "mostlyunf": "mostly_unfeasible", "unfeasible": "mostly_unfeasible",
    "mostlytrivial": "mostly_trivial", "mostlytriv": "mostly_trivial", "trivial": "mostly_trivial",
    "forgetting": "forgetting_student", "forgettingstudent": "forgetting_student",
    "forgettingstudents": "forgetting_student", "forgettingstud": "forgetting_student",
    "rugged": "rugged_difficulty", "ruggeddifficulty": "rugged_difficulty", "ruggeddif": "rugged_difficulty",
    "ruggeddifficultylandscape": "rugged_difficulty",
    "diverse": "diverse_students", "diversestudents": "diverse_students", "diversestudent": "diverse_students",
    "diversestud": "diverse_students",
    "parkour": "parkour", "gridsearch": "grid_search",
}

_COLOURS = ("#7f7f7f", "#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2")
_EXTRA_COLOURS = ("#17becf", "#bcbd22", "#393b79", "#637939", "#8c6d31", "#843c39")


def squash(name: str) -> str:
    """Lower case, letters and digits only: ``"ALP-GMM"`` and ``"alp_gmm"`` both give ``"alpgmm"``."""
    return re.sub(r"[^a-z0-9]", "", str(name).lower())


def canonical_teacher(name: str) -> str:
    """The registry name of a teacher from any spelling of it (``"ALP-GMM"`` -> ``"alp_gmm"``)."""
    key = squash(name)
    for teacher in TEACHER_ORDER:
        if squash(teacher) == key or squash(teacher_label(teacher)) == key:
            return teacher
    return str(name)


def canonical_ek(name: str | None) -> str:
    if name is None:
        return "none"
    return EK_ALIASES.get(str(name).lower().replace(" ek", "").strip(), str(name).lower())


def canonical_experiment(name: str) -> str:
    return _EXPERIMENT_ALIASES.get(squash(name), str(name))


def experiment_label(name: str) -> str:
    return EXPERIMENT_LABELS.get(canonical_experiment(name), name)


def ek_label(name: str) -> str:
    return EK_LABELS.get(name, f"{name} EK")


def _ordered(names: Iterable[str], order: tuple[str, ...], canon=lambda n: n) -> list[str]:
    names = list(dict.fromkeys(names))
    rank = {name: i for i, name in enumerate(order)}
    return sorted(names, key=lambda n: (rank.get(canon(n), len(order)), str(n)))


def ordered_teachers(names: Iterable[str]) -> list[str]:
    return _ordered(names, TEACHER_ORDER)


def ordered_eks(names: Iterable[str]) -> list[str]:
    return _ordered(names, EK_ORDER)


def ordered_experiments(names: Iterable[str]) -> list[str]:
    return _ordered(names, EXPERIMENT_ORDER, canonical_experiment)


def teacher_colour(name: str) -> str:
    if name in TEACHER_ORDER:
        return _COLOURS[TEACHER_ORDER.index(name)]
    return _EXTRA_COLOURS[sum(map(ord, name)) % len(_EXTRA_COLOURS)]
