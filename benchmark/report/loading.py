"""Finding run directories and reading them into :class:`~.model.Run` objects.

Two kinds of directory are accepted, in any mix, found recursively under every given path:

* a *benchmark run dir* (``manifest.json``, format ``tma-bench-run/*``): every run its manifest lists
  is read from ``<dir>/runs/<run_id>/``; a listed run with no log yet is reported as not started;
* a *single-run dir* (``config.json`` + ``log.jsonl``, as ``tma student train --run-dir`` writes).

A run's group ``(experiment, variant, ek, teacher)`` comes from its ``bench`` block (config.json) or
its manifest entry when it has one.  Otherwise it is derived from config.json: the teacher from the
teacher config (``teacher``) or ``teacher_source`` (``local:alp_gmm``); the level from the teacher
config's ``expert_knowledge``; the variant ``<algo>-<body>``; the seed from ``train.seed``; the
experiment from ``--experiment`` when given, else inferred where the config says it unambiguously
(the space ``stump_tracks_mostly_unfeasible`` / ``_mostly_trivial``, a ``rugged_seed``
(``rugged_difficulty``), a ``train.reset_every`` > 0 (``forgetting_student``), a ``parkour`` env),
else ``stump_tracks``.  Experiment names are the catalogue's (other spellings are mapped onto them).

``log.jsonl`` may be read while a run is writing it: a corrupt *last* line (a half-written record)
is skipped and counted in :attr:`Run.skipped_lines`; a corrupt line anywhere else is an error.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, NamedTuple, Sequence

import numpy as np

from .labels import ORIGINAL, canonical_ek, canonical_experiment, canonical_teacher
from .model import CurriculumRecord, Evaluation, MissingRun, ReportError, Run, SpaceInfo

MANIFEST, CONFIG, LOG, SUMMARY = "manifest.json", "config.json", "log.jsonl", "summary.json"
MANIFEST_FORMAT = "tma-bench-run/"


class Found(NamedTuple):
    path: Path
    spec: dict[str, Any] | None  # the manifest's RunSpec, for runs of a benchmark run dir
    bench_dir: Path | None


class Loaded(NamedTuple):
    runs: list[Run]
    missing: list[MissingRun]
    manifests: list[dict[str, Any]]


def is_run_dir(path: Path) -> bool:
    return (path / CONFIG).is_file() and (path / LOG).is_file()


def _read_json(path: Path, what: str) -> Any:
    try:
        return json.loads(path.read_text())
    except OSError as e:
        raise ReportError(f"{path}: cannot read {what}: {e.strerror or e}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ReportError(f"{path}: corrupt {what} ({e})") from None


# --------------------------------------------------------------------------------------- discovery
def discover(paths: Sequence[str | Path]) -> tuple[list[Found], list[MissingRun], list[dict[str, Any]]]:
    """Every run dir under ``paths`` (each once), the manifest runs not started, the manifests."""
    found: dict[Path, Found] = {}
    missing: dict[Path, MissingRun] = {}
    manifests: list[dict[str, Any]] = []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise ReportError(f"{path}: no such directory")
        if not path.is_dir():
            raise ReportError(f"{path}: not a directory (give run dirs or benchmark run dirs)")
        if (path / CONFIG).is_file() and not (path / LOG).is_file() and not (path / MANIFEST).is_file():
            raise ReportError(f"{path}: config.json but no log.jsonl: not a run dir (or the run has not started)")
        before = len(found) + len(missing)
        _walk(path, found, missing, manifests)
        if len(found) + len(missing) == before:
            raise ReportError(f"{path}: no run directories in it (a run dir holds config.json and log.jsonl, "
                              "a benchmark run dir manifest.json)")
    return list(found.values()), list(missing.values()), manifests


def _walk(root: Path, found: dict[Path, Found], missing: dict[Path, MissingRun],
          manifests: list[dict[str, Any]]) -> None:
    for dirpath, dirnames, filenames in os.walk(root):
        here = Path(dirpath)
        if MANIFEST in filenames:
            manifests.append(_read_manifest(here, found, missing))
            dirnames[:] = []
        elif CONFIG in filenames and LOG in filenames:
            found.setdefault(here.resolve(), Found(here, None, None))
            dirnames[:] = []
        else:
            dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))


def _read_manifest(root: Path, found: dict[Path, Found], missing: dict[Path, MissingRun]) -> dict[str, Any]:
    manifest = _read_json(root / MANIFEST, "manifest.json")
    if not isinstance(manifest, dict) or not str(manifest.get("format", "")).startswith(MANIFEST_FORMAT):
        raise ReportError(f"{root / MANIFEST}: not a benchmark manifest (format {MANIFEST_FORMAT}*)")
    specs = manifest.get("runs")
    if not isinstance(specs, list) or not all(isinstance(s, dict) and isinstance(s.get("run_id"), str) for s in specs):
        raise ReportError(f"{root / MANIFEST}: 'runs' must be a list of run specs, each with a run_id")
    for spec in specs:
        run_dir = root / "runs" / spec["run_id"]
        if is_run_dir(run_dir):
            found[run_dir.resolve()] = Found(run_dir, spec, root)  # the manifest's view wins over a bare find
        else:
            missing.setdefault(run_dir.resolve(), MissingRun(spec["run_id"], run_dir, spec))
    return {"path": str(root), **{k: v for k, v in manifest.items() if k != "runs"}, "n_runs": len(specs)}


# --------------------------------------------------------------------------------------- log reading
def read_log(path: Path) -> tuple[list[dict[str, Any]], int]:
    """The records of a log and how many trailing corrupt lines were skipped (0 or 1).

    A record must be a JSON object with a ``kind`` and, for the kinds the report uses, the fields it
    reads; anything else on a line before the last non-empty one raises :class:`ReportError`.
    """
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise ReportError(f"{path}: cannot read: {e.strerror or e}") from None
    lines = raw.split(b"\n")
    last = max((i for i, line in enumerate(lines) if line.strip()), default=-1)
    records, skipped = [], 0
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            _check_record(record)
        except (ValueError, KeyError, TypeError) as e:
            if i == last:
                skipped += 1
                continue
            raise ReportError(f"{path}:{i + 1}: corrupt log line ({e})") from None
        records.append(record)
    return records, skipped


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{what} is not a number")
    return float(value)


def _check_record(record: Any) -> None:
    if not isinstance(record, dict) or not isinstance(record.get("kind"), str):
        raise ValueError("not a JSON object with a 'kind'")
    kind = record["kind"]
    if kind in ("episode", "eval", "curriculum", "reset", "timing", "abandoned"):
        _number(record["step"], "step")
    if kind == "episode":
        _number(record["return"], "return")
    elif kind == "eval":
        _number(record["percent_mastered"], "percent_mastered")
        returns = record.get("returns")
        if returns is not None and not isinstance(returns, list):
            raise TypeError("returns is not a list")
    elif kind == "curriculum":
        samples = record["samples"]
        if not isinstance(samples, list) or not all(isinstance(s, list) for s in samples):
            raise TypeError("samples is not a list of tasks")


# --------------------------------------------------------------------------------------- one run
def infer_experiment(config: Mapping[str, Any]) -> str | None:
    """The challenge a plain run's config names unambiguously, else None."""
    teacher = config.get("teacher") if isinstance(config.get("teacher"), dict) else {}
    train = config.get("train") if isinstance(config.get("train"), dict) else {}
    env = str(config.get("env") or "")
    space = teacher.get("space")
    if "parkour" in env:
        return "parkour"
    if space == "stump_tracks_mostly_unfeasible":
        return "mostly_unfeasible"
    if space == "stump_tracks_mostly_trivial":
        return "mostly_trivial"
    if teacher.get("rugged_seed") is not None:
        return "rugged_difficulty"
    if (train.get("reset_every") or 0) > 0:
        return "forgetting_student"
    return None


def _teacher_name(config: Mapping[str, Any]) -> str:
    teacher = config.get("teacher")
    if isinstance(teacher, dict):
        for key in ("teacher", "name"):
            if isinstance(teacher.get(key), str):
                return canonical_teacher(teacher[key])
    source = str(config.get("teacher_source") or "")
    if source.startswith("local:"):
        return canonical_teacher(source.split(":", 1)[1])
    return "unknown"


def _space(config: Mapping[str, Any], bench: Mapping[str, Any]) -> SpaceInfo | None:
    teacher = config.get("teacher") if isinstance(config.get("teacher"), dict) else {}
    spec = teacher.get("space") or bench.get("space") or config.get("env")
    if spec is None:
        return None
    try:
        from teacher_service.spaces import resolve_space

        space = resolve_space(spec)
    except Exception:  # an unknown or malformed space: the figures fall back to the samples' range
        return None
    return SpaceInfo(tuple(space.names), tuple(map(float, space.low)), tuple(map(float, space.high)))


def load_run(found: Found, experiment: str | None = None) -> Run:
    """Read one run dir; ``experiment`` overrides the experiment of runs without a bench block."""
    path = found.path
    config = _read_json(path / CONFIG, "config.json")
    if not isinstance(config, dict):
        raise ReportError(f"{path / CONFIG}: not a JSON object")
    bench = config.get("bench") if isinstance(config.get("bench"), dict) else None
    bench = bench or found.spec or {}
    train = config.get("train") if isinstance(config.get("train"), dict) else {}
    teacher_cfg = config.get("teacher") if isinstance(config.get("teacher"), dict) else {}
    algo = bench.get("algo") or config.get("algo")
    body = bench.get("body") or config.get("body")
    seed = bench.get("seed", train.get("seed"))
    exp = canonical_experiment(bench.get("experiment") or experiment or infer_experiment(config) or ORIGINAL)
    run = Run(
        path=path, run_id=str(bench.get("run_id") or ""), experiment=str(exp),
        variant=str(bench.get("variant") or f"{algo or 'student'}-{body or 'body'}"),
        ek=canonical_ek(bench.get("ek") or teacher_cfg.get("expert_knowledge") or "unknown"),
        teacher=canonical_teacher(bench["teacher"]) if bench.get("teacher") else _teacher_name(config),
        seed=int(seed) if isinstance(seed, (int, float)) and not isinstance(seed, bool) else None,
        algo=algo, body=body, source="bench" if bench else "single",
        target_steps=train.get("steps") if isinstance(train.get("steps"), int) else None,
        eval_every=train.get("eval_every") if isinstance(train.get("eval_every"), int) else None,
        test_tasks=[dict(t) for t in config.get("test_tasks") or [] if isinstance(t, dict)],
        space=_space(config, bench),
    )
    if not run.run_id:
        run.run_id = f"{run.experiment}/{run.variant}/{run.teacher}-{run.ek}/seed-{run.seed}"
    records, run.skipped_lines = read_log(path / LOG)
    if run.skipped_lines:
        run.warnings.append(f"skipped {run.skipped_lines} corrupt trailing log line (a record being written)")
    _fill_from_log(run, records)
    _fill_from_summary(run, path / SUMMARY)
    return run


def _fill_from_log(run: Run, records: Iterable[dict[str, Any]]) -> None:
    evals: dict[int, Evaluation] = {}
    ep_steps, ep_returns = [], []
    for r in records:
        kind, step = r["kind"], r.get("step")
        if isinstance(step, (int, float)):
            run.steps_reached = max(run.steps_reached, int(step))
        if kind == "episode":
            ep_steps.append(int(r["step"]))
            ep_returns.append(float(r["return"]))
        elif kind == "eval":
            returns = r.get("returns")
            evals[int(step)] = Evaluation(int(step), float(r["percent_mastered"]),
                                          tuple(float(x) for x in returns) if returns is not None else None,
                                          bool(r.get("final", False)))
        elif kind == "curriculum":
            samples = np.asarray(r["samples"], dtype=float)
            if samples.size:
                run.curriculum.append(CurriculumRecord(int(step), samples.reshape(len(r["samples"]), -1),
                                                       bool(r.get("complete", True))))
        elif kind == "reset":
            run.resets.append(int(step))
    run.evaluations = [evals[s] for s in sorted(evals)]
    run.episode_steps = np.asarray(ep_steps, dtype=np.int64)
    run.episode_returns = np.asarray(ep_returns, dtype=float)
    run.episodes = len(ep_steps)
    run.curriculum.sort(key=lambda c: c.step)


def _fill_from_summary(run: Run, path: Path) -> None:
    if not path.is_file():
        return
    try:
        summary = json.loads(path.read_text())
        if not isinstance(summary, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as e:  # a summary being written: treat the run as unfinished
        run.warnings.append(f"unreadable summary.json ({e}); run treated as unfinished")
        return
    run.interrupted = bool(summary.get("interrupted", False))
    run.finished = not run.interrupted
    if isinstance(summary.get("steps"), int):
        run.steps_reached = max(run.steps_reached, summary["steps"])
    if isinstance(summary.get("episodes"), int):
        run.episodes = max(run.episodes, summary["episodes"])
    if not run.evaluations and isinstance(summary.get("curve"), list):  # a log without evals: the summary's curve
        run.evaluations = [Evaluation(int(s), float(p)) for s, p in summary["curve"]]


def load_runs(paths: Sequence[str | Path], experiment: str | None = None) -> Loaded:
    """Discover and read every run under ``paths``; at least one run (started or not) must exist."""
    found, missing, manifests = discover(paths)
    runs = [load_run(f, experiment) for f in found]
    seen: dict[str, int] = {}
    for run in runs:  # two plain run dirs of the same group and seed: keep both, apart
        seen[run.run_id] = seen.get(run.run_id, 0) + 1
        if seen[run.run_id] > 1:
            run.warnings.append(f"same run id as another run dir; listed as #{seen[run.run_id]}")
            run.run_id = f"{run.run_id}#{seen[run.run_id]}"
    runs.sort(key=lambda r: (r.experiment, r.variant, r.ek, r.teacher, r.seed if r.seed is not None else -1, r.run_id))
    return Loaded(runs, missing, manifests)
