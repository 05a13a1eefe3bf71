"""The typed catalogue: profiles, experiments and the runs they expand into.

``experiments.toml`` (beside this module) holds the data; this module parses it, checks it against
the teacher registry and the task spaces of ``teacher_service``, and expands an experiment into
:class:`RunSpec` records, one per (student variant, level, teacher, [grid point,] seed).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import math
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import MappingProxyType
from typing import Any, Iterable, Mapping, Sequence

from teacher_service.knowledge import KnowledgeLevel
from teacher_service.spaces import NAME_PATTERN, TaskSpaceError, resolve_space
from teacher_service.teachers.base import HyperparameterError
from teacher_service.teachers.registry import TEACHERS

try:  # Python 3.11+
    import tomllib as _toml
except ModuleNotFoundError:  # pragma: no cover - Python 3.10 with the tomli backport
    try:
        import tomli as _toml  # type: ignore[no-redef]
    except ModuleNotFoundError:
        _toml = None  # type: ignore[assignment]

DATA_FILE = Path(__file__).resolve().parent / "experiments.toml"
LEVELS = ("none", "low", "high")
ALGOS = ("sac", "ppo")
STUMP_ENVS = ("stump_tracks",)
_SAFE = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_.-")


class CatalogueError(ValueError):
    """The catalogue data is invalid, or a request names something it does not hold."""


class ExperimentUnavailableError(CatalogueError):
    """The experiment is in the catalogue but cannot be run yet (Parkour)."""


def _freeze(mapping: Mapping[str, Any]) -> Mapping[str, Any]:
    return MappingProxyType(dict(mapping))


# ------------------------------------------------------------------------------------------ profiles

@dataclass(frozen=True, eq=False)
class Profile:
    """A budget: how long runs are, how often they are evaluated and monitored, how many seeds."""

    name: str
    description: str
    budget: int                         # steps of a run that takes paper_budget steps in the paper
    eval_every: int
    monitor_every: int
    eval_tasks: int | None = None       # None: the whole test set
    max_episode_steps: int | None = None  # None: the env's own cap (2000)
    seeds: int | None = None            # None: the experiment's paper seeds
    student_hp: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)  # algo -> overrides
    teacher_hp: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)  # teacher -> overrides
    paper_budget: int = 20_000_000

    @property
    def scale(self) -> float:
        """Factor applied to an experiment's step-valued fields (steps, reset_every)."""
        return self.budget / self.paper_budget

    def scaled(self, steps: int) -> int:
        """``steps`` of the paper's scale in this profile: rounded to the nearest step, at least 1
        (0 stays 0: "never")."""
        if steps == 0:
            return 0
        return max(1, int(round(steps * self.budget / self.paper_budget)))


# ------------------------------------------------------------------------------------------ experiments

@dataclass(frozen=True, eq=False)
class StudentVariant:
    algo: str
    body: str
    hp: Mapping[str, Any] = field(default_factory=dict)
    test_set: str | None = None

    @property
    def label(self) -> str:
        return f"{self.algo}-{self.body}"


@dataclass(frozen=True, eq=False)
class Experiment:
    name: str
    title: str
    tables: tuple[str, ...]
    short: str
    env: str
    space: str
    bounds: Mapping[str, tuple[float, float]]   # in the order of the space's dimensions
    easy: tuple[float, ...] | None
    rugged: bool
    steps: int                                  # at the paper's scale
    seeds: int                                  # per student variant, at the paper's scale
    reset_every: int                            # at the paper's scale; 0: never
    test_set: str
    students: tuple[StudentVariant, ...]
    levels: tuple[str, ...]
    teachers: Mapping[str, tuple[str, ...]]     # level -> teachers
    teacher_hp: Mapping[str, Mapping[str, Any]]  # teacher -> overrides of the registry defaults
    grid: Mapping[str, Mapping[str, tuple[Any, ...]]] | None = None       # grid_search only
    grid_best: Mapping[str, Mapping[str, Any]] | None = None
    available: bool = True
    unavailable_reason: str = ""
    rugged_seed_offset: int = 200_000
    scale_reward: bool = False
    monitor_samples: int = 100

    # -------------------------------------------------------------------------- queries

    @property
    def teacher_names(self) -> tuple[str, ...]:
        """Every teacher the experiment runs at some level, in first-seen order."""
        seen: dict[str, None] = {}
        for level in self.levels:
            for t in self.teachers.get(level, ()):
                seen.setdefault(t, None)
        return tuple(seen)

    @property
    def variants(self) -> tuple[str, ...]:
        return tuple(s.label for s in self.students)

    def grid_points(self, teacher: str) -> list[dict[str, Any]]:
        """The points of ``teacher``'s grid (grid_search), in product order; [] without a grid."""
        if not self.grid or teacher not in self.grid:
            return []
        names = list(self.grid[teacher])
        return [dict(zip(names, values)) for values in itertools.product(*(self.grid[teacher][n] for n in names))]

    def check_available(self) -> None:
        if not self.available:
            raise ExperimentUnavailableError(
                f"experiment {self.name!r}: {self.unavailable_reason or 'not available yet'}")

    def validate(self) -> None:
        """Check the experiment against the teacher registry and task spaces; raises CatalogueError."""
        self.check_available()
        _validate_available(self)

    # -------------------------------------------------------------------------- expansion

    def runs(self, profile: str = "quick", teachers: Iterable[str] | None = None,
             levels: Iterable[str] | None = None, seeds: int | Iterable[int] | None = None,
             variants: Iterable[str] | None = None) -> list["RunSpec"]:
        """The runs of this experiment in ``profile``, optionally restricted.

        ``teachers`` / ``levels`` / ``variants``: keep only these (each must belong to the
        experiment); ``seeds``: an int n keeps seeds 0..n-1, an iterable gives the seeds
        explicitly; None: the profile's seed count (the experiment's paper seeds when the profile
        has none).  Order: variant, level, teacher, grid point, seed.
        """
        self.validate()
        prof = get_profile(profile)
        level_list = self._pick(levels, self.levels, "level")
        teacher_set = set(self._pick(teachers, self.teacher_names, "teacher"))
        variant_set = set(self._pick(variants, self.variants, "variant"))
        seed_list = _seed_list(seeds, prof.seeds if prof.seeds is not None else self.seeds)
        steps = prof.scaled(self.steps)
        reset_every = prof.scaled(self.reset_every)
        out: list[RunSpec] = []
        for student in self.students:
            if student.label not in variant_set:
                continue
            student_hp = {**student.hp, **prof.student_hp.get(student.algo, {})}
            for level in level_list:
                for teacher in self.teachers.get(level, ()):
                    if teacher not in teacher_set:
                        continue
                    base_hp = _resolved_teacher_hp(teacher, self.teacher_hp.get(teacher, {}),
                                                   prof.teacher_hp.get(teacher, {}))
                    points: list[tuple[int | None, dict[str, Any]]] = [(None, {})]
                    if self.grid is not None:
                        points = list(enumerate(self.grid_points(teacher)))
                    for index, point in points:
                        hp = {**base_hp, **point}
                        variant = student.label if index is None else f"{student.label}.hp{index:03d}"
                        for seed in seed_list:
                            out.append(RunSpec(
                                experiment=self.name, variant=variant, teacher=teacher, ek=level, seed=seed,
                                env=self.env, body=student.body, algo=student.algo, space=self.space,
                                rugged=self.rugged, teacher_hp=dict(hp), student_hp=dict(student_hp),
                                steps=steps, eval_every=prof.eval_every, eval_tasks=prof.eval_tasks,
                                monitor_every=prof.monitor_every, reset_every=reset_every,
                                max_episode_steps=prof.max_episode_steps, profile=prof.name,
                                test_set=student.test_set or self.test_set,
                                monitor_samples=self.monitor_samples, scale_reward=self.scale_reward,
                                rugged_seed=self.rugged_seed_offset + seed if self.rugged else None,
                                hp_point=index, short=self.short, tables=tuple(self.tables)))
        return out

    def _pick(self, wanted: Iterable[str] | None, known: Sequence[str], what: str) -> list[str]:
        if wanted is None:
            return list(known)
        if isinstance(wanted, str):
            wanted = [wanted]
        wanted = list(wanted)
        unknown = [w for w in wanted if w not in known]
        if unknown:
            raise CatalogueError(f"experiment {self.name!r} has no {what} {', '.join(map(repr, unknown))}; "
                                 f"its {what}s: {', '.join(known)}")
        return [k for k in known if k in wanted]


def _seed_list(seeds: int | Iterable[int] | None, default: int) -> list[int]:
    if seeds is None:
        return list(range(default))
    if isinstance(seeds, bool):
        raise CatalogueError("seeds must be a count or a list of seeds")
    if isinstance(seeds, int):
        if seeds < 0:
            raise CatalogueError(f"seed count must be >= 0, got {seeds}")
        return list(range(seeds))
    out = []
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s < 2 ** 32:
            raise CatalogueError(f"a seed must be an int in [0, 2**32), got {s!r}")
        if s not in out:
            out.append(s)
    return out


def _resolved_teacher_hp(teacher: str, *overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Every hyperparameter of ``teacher``: registry defaults, then each override (validated)."""
    cls = TEACHERS[teacher]
    out = {h.name: h.default for h in cls.hyperparameters}
    for layer in overrides:
        out.update(_validated_teacher_hp(teacher, layer))
    return out


def _validated_teacher_hp(teacher: str, hp: Mapping[str, Any]) -> dict[str, Any]:
    try:
        cls = TEACHERS[teacher]
    except KeyError:
        raise CatalogueError(f"unknown teacher {teacher!r}; registered: {', '.join(TEACHERS)}") from None
    declared = {h.name: h for h in cls.hyperparameters}
    out = {}
    for name, value in hp.items():
        if name not in declared:
            raise CatalogueError(f"teacher {teacher!r} has no hyperparameter {name!r}; "
                                 f"it has: {', '.join(declared) or 'none'}")
        try:
            out[name] = declared[name].validate(value)
        except HyperparameterError as exc:
            raise CatalogueError(f"teacher {teacher!r}: {exc}") from None
    return out


# ------------------------------------------------------------------------------------------ runs

@dataclass(frozen=True)
class RunSpec:
    """One training run: a student variant taught by a teacher at a level, with a seed, in a profile.

    Plain values only, so that ``to_dict`` is JSON-safe and ``from_dict`` rebuilds it exactly.
    """

    experiment: str
    variant: str                  # student variant label, e.g. "sac-classic_bipedal" (grid: "...hpNNN")
    teacher: str                  # teacher registry name
    ek: str                       # "none" | "low" | "high"
    seed: int                     # run seed: student, env and teacher
    env: str
    body: str
    algo: str                     # "sac" | "ppo"
    space: str                    # teacher_service space name
    rugged: bool
    teacher_hp: dict[str, Any]    # every hyperparameter of the teacher, resolved
    student_hp: dict[str, Any]    # overrides of the SAC/PPO defaults (field names of SACConfig/PPOConfig)
    steps: int
    eval_every: int
    eval_tasks: int | None
    monitor_every: int
    reset_every: int
    max_episode_steps: int | None
    profile: str
    test_set: str = "stump_tracks"
    monitor_samples: int = 100
    scale_reward: bool = False
    rugged_seed: int | None = None
    hp_point: int | None = None   # index of the grid point (grid_search), else None
    short: str = ""               # the experiment's short code (curriculum names)
    tables: tuple[str, ...] = ()  # the paper tables the experiment reproduces

    def __hash__(self) -> int:  # dict fields: hash on the identity of the run
        return hash((self.profile, self.run_id))

    @property
    def teacher_seed(self) -> int:
        return self.seed

    @property
    def run_id(self) -> str:
        """``experiment/variant/teacher-ek/seed-N``: unique within a profile, filesystem-safe."""
        return f"{self.experiment}/{self.variant}/{self.teacher}-{self.ek}/seed-{self.seed}"

    @property
    def curriculum_name(self) -> str:
        """A daemon curriculum name, unique per run and profile, matching teacher_service's
        ``NAME_PATTERN`` (``^[A-Za-z_][A-Za-z0-9_]{0,63}$``)."""
        point = "" if self.hp_point is None else f"_h{self.hp_point:03d}"
        short = self.short or self.experiment
        name = f"{short}_{self.algo}_{self.body}{point}_{self.teacher}_{self.ek}_s{self.seed}_{self.profile}"
        name = "".join(c if c.isalnum() or c == "_" else "_" for c in name)
        if not (name[0].isalpha() or name[0] == "_"):
            name = "_" + name
        if len(name) > 64:
            digest = hashlib.sha1(f"{self.profile}|{self.run_id}".encode()).hexdigest()[:8]
            name = f"{name[:55]}_{digest}"
        return name

    def create_kwargs(self) -> dict[str, Any]:
        """Keyword arguments of ``TeacherClient.create`` (and of ``LocalTeacher``):
        ``client.create(**spec.create_kwargs())``."""
        return {"teacher": self.teacher, "space": self.space, "expert_knowledge": self.ek,
                "hyperparameters": dict(self.teacher_hp), "seed": self.teacher_seed,
                "scale_reward": self.scale_reward, "rugged_seed": self.rugged_seed}

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["teacher_hp"] = dict(self.teacher_hp)
        d["student_hp"] = dict(self.student_hp)
        d["tables"] = list(self.tables)
        d["run_id"] = self.run_id
        d["curriculum_name"] = self.curriculum_name
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "RunSpec":
        names = {f.name for f in dataclasses.fields(cls)}
        derived = {"run_id", "curriculum_name"}
        unknown = set(data) - names - derived
        if unknown:
            raise CatalogueError(f"unknown RunSpec fields: {', '.join(sorted(unknown))}")
        required = {f.name for f in dataclasses.fields(cls)
                    if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
        missing = required - set(data)
        if missing:
            raise CatalogueError(f"missing RunSpec fields: {', '.join(sorted(missing))}")
        kwargs = {k: v for k, v in data.items() if k in names}
        kwargs["teacher_hp"] = dict(kwargs["teacher_hp"])
        kwargs["student_hp"] = dict(kwargs["student_hp"])
        if "tables" in kwargs:
            kwargs["tables"] = tuple(kwargs["tables"])
        spec = cls(**kwargs)
        for key in derived & set(data):
            if data[key] != getattr(spec, key):
                raise CatalogueError(f"RunSpec {key} {data[key]!r} does not match its fields ({getattr(spec, key)!r})")
        return spec


# ------------------------------------------------------------------------------------------ parsing

def _need(table: Mapping[str, Any], key: str, kind: type, where: str) -> Any:
    if key not in table:
        raise CatalogueError(f"{where}: missing {key!r}")
    value = table[key]
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise CatalogueError(f"{where}.{key}: expected {kind.__name__}, got {type(value).__name__}")
    return value


def _opt_int(table: Mapping[str, Any], key: str, where: str, minimum: int = 1) -> int | None:
    if key not in table:
        return None
    value = _need(table, key, int, where)
    if value < minimum:
        raise CatalogueError(f"{where}.{key} must be >= {minimum}, got {value}")
    return value


def _check_known_keys(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    unknown = set(table) - allowed
    if unknown:
        raise CatalogueError(f"{where}: unknown keys {', '.join(sorted(unknown))}")


def _parse_profile(name: str, t: Mapping[str, Any], paper_budget: int) -> Profile:
    where = f"profiles.{name}"
    _check_known_keys(t, {"description", "budget", "eval_every", "monitor_every", "eval_tasks",
                          "max_episode_steps", "seeds", "student_hp", "teacher_hp"}, where)
    student_hp = dict(t.get("student_hp", {}))
    for algo in student_hp:
        if algo not in ALGOS:
            raise CatalogueError(f"{where}.student_hp: unknown algorithm {algo!r}; use {', '.join(ALGOS)}")
    teacher_hp = {teacher: _validated_teacher_hp(teacher, hp) for teacher, hp in t.get("teacher_hp", {}).items()}
    budget = _need(t, "budget", int, where)
    eval_every = _need(t, "eval_every", int, where)
    monitor_every = _need(t, "monitor_every", int, where)
    if budget < 1 or eval_every < 0 or monitor_every < 0:
        raise CatalogueError(f"{where}: budget must be >= 1, eval_every and monitor_every >= 0")
    return Profile(
        name=name, description=str(t.get("description", "")), budget=budget, eval_every=eval_every,
        monitor_every=monitor_every, eval_tasks=_opt_int(t, "eval_tasks", where),
        max_episode_steps=_opt_int(t, "max_episode_steps", where), seeds=_opt_int(t, "seeds", where, 0),
        student_hp=_freeze({a: _freeze(hp) for a, hp in student_hp.items()}),
        teacher_hp=_freeze({k: _freeze(v) for k, v in teacher_hp.items()}), paper_budget=paper_budget)


_EXPERIMENT_KEYS = {"title", "tables", "short", "env", "space", "bounds", "easy", "rugged", "steps", "seeds",
                    "reset_every", "test_set", "students", "levels", "teachers", "teacher_hp", "grid",
                    "grid_best", "available", "unavailable_reason"}


def _parse_experiment(name: str, t: Mapping[str, Any], top: Mapping[str, Any]) -> Experiment:
    where = f"experiments.{name}"
    if not NAME_PATTERN.match(name):
        raise CatalogueError(f"{where}: invalid experiment name (letters, digits, '_')")
    _check_known_keys(t, _EXPERIMENT_KEYS, where)
    bounds_raw = _need(t, "bounds", dict, where)
    bounds: dict[str, tuple[float, float]] = {}
    for dim, pair in bounds_raw.items():
        if (not isinstance(pair, list) or len(pair) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in pair)):
            raise CatalogueError(f"{where}.bounds.{dim}: expected [low, high]")
        lo, hi = float(pair[0]), float(pair[1])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise CatalogueError(f"{where}.bounds.{dim}: need finite low < high, got {pair}")
        bounds[dim] = (lo, hi)
    easy = t.get("easy")
    if easy is not None:
        if not isinstance(easy, list) or len(easy) != len(bounds):
            raise CatalogueError(f"{where}.easy: expected one value per dimension")
        easy = tuple(float(v) for v in easy)
    students = []
    raw_students = _need(t, "students", list, where)
    if not raw_students:
        raise CatalogueError(f"{where}.students: at least one student variant is needed")
    for i, s in enumerate(raw_students):
        sw = f"{where}.students[{i}]"
        if not isinstance(s, dict):
            raise CatalogueError(f"{sw}: expected a table")
        _check_known_keys(s, {"algo", "body", "hp", "test_set"}, sw)
        algo = _need(s, "algo", str, sw)
        if algo not in ALGOS:
            raise CatalogueError(f"{sw}.algo: unknown algorithm {algo!r}; use {', '.join(ALGOS)}")
        students.append(StudentVariant(algo=algo, body=_need(s, "body", str, sw), hp=_freeze(s.get("hp", {})),
                                       test_set=s.get("test_set")))
    labels = [s.label for s in students]
    if len(set(labels)) != len(labels):
        raise CatalogueError(f"{where}.students: duplicate variants {labels}")
    levels = tuple(_need(t, "levels", list, where))
    bad = [lvl for lvl in levels if lvl not in LEVELS]
    if bad or not levels or len(set(levels)) != len(levels):
        raise CatalogueError(f"{where}.levels: expected distinct levels among {', '.join(LEVELS)}, got {list(levels)}")
    teachers_raw = _need(t, "teachers", dict, where)
    if set(teachers_raw) != set(levels):
        raise CatalogueError(f"{where}.teachers: levels {sorted(teachers_raw)} differ from levels {sorted(levels)}")
    teachers = {}
    for level in levels:
        names = teachers_raw[level]
        if not isinstance(names, list) or not names or len(set(names)) != len(names):
            raise CatalogueError(f"{where}.teachers.{level}: expected a non-empty list of distinct teachers")
        teachers[level] = tuple(names)
    steps = _need(t, "steps", int, where)
    seeds = _need(t, "seeds", int, where)
    reset_every = _need(t, "reset_every", int, where)
    if steps < 1 or seeds < 1 or reset_every < 0:
        raise CatalogueError(f"{where}: steps and seeds must be >= 1, reset_every >= 0")
    short = _need(t, "short", str, where)
    if not NAME_PATTERN.match(short) or len(short) > 8:
        raise CatalogueError(f"{where}.short: 1-8 letters, digits or '_'")
    grid = t.get("grid")
    grid_best = t.get("grid_best")
    return Experiment(
        name=name, title=_need(t, "title", str, where), tables=tuple(str(x) for x in _need(t, "tables", list, where)),
        short=short, env=_need(t, "env", str, where), space=_need(t, "space", str, where),
        bounds=_freeze(bounds), easy=easy, rugged=_need(t, "rugged", bool, where), steps=steps, seeds=seeds,
        reset_every=reset_every, test_set=_need(t, "test_set", str, where), students=tuple(students),
        levels=levels, teachers=_freeze(teachers),
        teacher_hp=_freeze({k: _freeze(v) for k, v in t.get("teacher_hp", {}).items()}),
        grid=None if grid is None else _freeze({k: _freeze({n: tuple(v) for n, v in g.items()})
                                                for k, g in grid.items()}),
        grid_best=None if grid_best is None else _freeze({k: _freeze(v) for k, v in grid_best.items()}),
        available=bool(t.get("available", True)), unavailable_reason=str(t.get("unavailable_reason", "")),
        rugged_seed_offset=int(top.get("rugged_seed_offset", 200_000)),
        scale_reward=bool(top.get("scale_reward", False)), monitor_samples=int(top.get("monitor_samples", 100)))


def _validate_structure(exp: Experiment) -> None:
    """Checks that hold for every entry, available or not: teachers and their levels, hyperparameters."""
    where = f"experiment {exp.name!r}"
    for level, names in exp.teachers.items():
        lvl = KnowledgeLevel.parse(level)
        for teacher in names:
            cls = TEACHERS.get(teacher)
            if cls is None:
                raise CatalogueError(f"{where}: unknown teacher {teacher!r}; registered: {', '.join(TEACHERS)}")
            if lvl not in cls.levels:
                runs_at = ", ".join(v.value for v in KnowledgeLevel if v in cls.levels)
                raise CatalogueError(f"{where}: teacher {teacher!r} cannot run at expert knowledge {level!r} "
                                     f"(the registry allows: {runs_at})")
    for teacher, hp in exp.teacher_hp.items():
        if teacher not in exp.teacher_names:
            raise CatalogueError(f"{where}: teacher_hp for {teacher!r}, which the experiment does not run")
        _validated_teacher_hp(teacher, hp)
    if exp.grid is not None:
        if set(exp.grid) != set(exp.teacher_names):
            raise CatalogueError(f"{where}: grid teachers {sorted(exp.grid)} differ from its teachers "
                                 f"{sorted(exp.teacher_names)}")
        for teacher, axes in exp.grid.items():
            if not axes:
                raise CatalogueError(f"{where}: empty grid for {teacher!r}")
            for hp_name, values in axes.items():
                if not values or len(set(values)) != len(values):
                    raise CatalogueError(f"{where}: grid {teacher}.{hp_name} needs distinct values")
                for v in values:
                    _validated_teacher_hp(teacher, {hp_name: v})
        if exp.grid_best is not None:
            for teacher, best in exp.grid_best.items():
                axes = exp.grid.get(teacher, {})
                for hp_name, value in best.items():
                    if hp_name not in axes or value not in axes[hp_name]:
                        raise CatalogueError(f"{where}: grid_best {teacher}.{hp_name}={value!r} is not in its grid")
    for s in exp.students:
        if not set(s.label) <= _SAFE:
            raise CatalogueError(f"{where}: variant {s.label!r} is not filesystem-safe")


def _validate_available(exp: Experiment) -> None:
    """Checks for a runnable entry: env, task space and its bounds as teacher_service knows them."""
    where = f"experiment {exp.name!r}"
    if exp.env not in STUMP_ENVS:
        raise CatalogueError(f"{where}: unknown env {exp.env!r}; available: {', '.join(STUMP_ENVS)}")
    try:
        space = resolve_space(exp.space)
    except TaskSpaceError as exc:
        raise CatalogueError(f"{where}: {exc}") from None
    if tuple(exp.bounds) != space.names:
        raise CatalogueError(f"{where}: dimensions {list(exp.bounds)} differ from space {exp.space!r}'s "
                             f"{list(space.names)}")
    for (dim, (lo, hi)), s_lo, s_hi in zip(exp.bounds.items(), space.low, space.high):
        if (lo, hi) != (s_lo, s_hi):
            raise CatalogueError(f"{where}: bounds of {dim!r} are [{lo}, {hi}] in the catalogue but "
                                 f"[{s_lo}, {s_hi}] in space {exp.space!r}")
    if exp.easy is not None and tuple(exp.easy) != tuple(space.easy or ()):
        raise CatalogueError(f"{where}: easy point {list(exp.easy)} differs from space {exp.space!r}'s {space.easy}")
    if "high" in exp.levels and space.easy is None:
        raise CatalogueError(f"{where}: level 'high' needs an easy point, and space {exp.space!r} has none")


def catalogue_from_dict(data: Mapping[str, Any]) -> tuple[dict[str, Profile], dict[str, Experiment]]:
    """Parse and check catalogue data (the TOML's content); raises CatalogueError."""
    if data.get("schema") != 1:
        raise CatalogueError(f"unsupported catalogue schema {data.get('schema')!r} (expected 1)")
    _check_known_keys(data, {"schema", "paper_budget", "rugged_seed_offset", "scale_reward", "monitor_samples",
                             "profiles", "experiments"}, "catalogue")
    paper_budget = _need(data, "paper_budget", int, "catalogue")
    offset = data.get("rugged_seed_offset", 200_000)
    if not isinstance(offset, int) or isinstance(offset, bool) or not 0 <= offset < 2 ** 31:
        raise CatalogueError("catalogue.rugged_seed_offset must be an int in [0, 2**31)")
    profiles = {name: _parse_profile(name, t, paper_budget) for name, t in _need(data, "profiles", dict, "catalogue").items()}
    if "paper" not in profiles or profiles["paper"].budget != paper_budget:
        raise CatalogueError("the catalogue needs a 'paper' profile whose budget is paper_budget")
    experiments = {}
    shorts: dict[str, str] = {}
    for name, t in _need(data, "experiments", dict, "catalogue").items():
        exp = _parse_experiment(name, t, data)
        _validate_structure(exp)
        if exp.available:
            _validate_available(exp)
        if exp.short in shorts:
            raise CatalogueError(f"experiments {shorts[exp.short]!r} and {name!r} share the short code {exp.short!r}")
        shorts[exp.short] = name
        experiments[name] = exp
    return profiles, experiments


def read_catalogue_file(path: str | Path = DATA_FILE) -> dict[str, Any]:
    if _toml is None:  # pragma: no cover
        raise CatalogueError("reading the catalogue needs Python 3.11+ (tomllib) or the 'tomli' package")
    try:
        with open(path, "rb") as f:
            return _toml.load(f)
    except _toml.TOMLDecodeError as exc:
        raise CatalogueError(f"{path}: invalid TOML: {exc}") from None


@lru_cache(maxsize=None)
def _builtin() -> tuple[Mapping[str, Profile], Mapping[str, Experiment]]:
    profiles, experiments = catalogue_from_dict(read_catalogue_file(DATA_FILE))
    return MappingProxyType(profiles), MappingProxyType(experiments)


def load_catalogue(path: str | Path | None = None) -> dict[str, Experiment]:
    """Every experiment by name (the built-in catalogue, or the TOML file at ``path``)."""
    if path is None:
        return dict(_builtin()[1])
    return catalogue_from_dict(read_catalogue_file(path))[1]


def get_experiment(name: str) -> Experiment:
    experiments = _builtin()[1]
    try:
        return experiments[name]
    except KeyError:
        raise CatalogueError(f"unknown experiment {name!r}; known experiments: {', '.join(experiments)}") from None


def get_profile(name: str) -> Profile:
    profiles = _builtin()[0]
    try:
        return profiles[name]
    except KeyError:
        raise CatalogueError(f"unknown profile {name!r}; known profiles: {', '.join(profiles)}") from None


def check_students(experiments: Iterable[Experiment] | None = None) -> None:
    """Deeper checks that import student_service and env_service (torch, pymunk): student
    hyperparameter names, and bodies of the available experiments; raises CatalogueError."""
    from env_service.bodies import BODIES
    from student_service.ppo import PPOConfig
    from student_service.sac import SACConfig

    configs = {"sac": SACConfig, "ppo": PPOConfig}
    known = {algo: {f.name for f in dataclasses.fields(c)} for algo, c in configs.items()}
    def check(algo: str, hp: Mapping[str, Any], where: str) -> None:
        bad = set(hp) - known[algo]
        if bad:
            raise CatalogueError(f"{where}: unknown {algo} hyperparameters {', '.join(sorted(bad))}")
        try:
            configs[algo](**hp)
        except (TypeError, ValueError) as exc:
            raise CatalogueError(f"{where}: {exc}") from None

    profiles = _builtin()[0]
    for profile in profiles.values():
        for algo, hp in profile.student_hp.items():
            check(algo, hp, f"profile {profile.name!r}")
    for exp in experiments if experiments is not None else _builtin()[1].values():
        for s in exp.students:
            check(s.algo, s.hp, f"experiment {exp.name!r}, {s.label}")
            for profile in profiles.values():
                check(s.algo, {**s.hp, **profile.student_hp.get(s.algo, {})},
                      f"experiment {exp.name!r}, {s.label}, profile {profile.name!r}")
            if exp.available and s.body not in BODIES:
                raise CatalogueError(f"experiment {exp.name!r}: unknown body {s.body!r}; bodies: {', '.join(BODIES)}")
