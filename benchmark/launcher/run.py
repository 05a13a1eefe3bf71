"""``tma bench run``: plan the seeds of some experiments, start one teacher daemon, run the seeds.

    specs = plan(["stump_tracks"], "quick", teachers=["random", "alp_gmm"])
    outcome = launch("runs/bench-quick", specs, ["stump_tracks"], "quick", LocalBackend(jobs=2))

The daemon keeps its state in ``RUN_DIR/daemon``, so a relaunch after a crash finds every
curriculum where its students left it; finished seeds are skipped, interrupted ones resume from
their checkpoints (see :mod:`benchmark.launcher.rundir`). :func:`work` is the same loop without a
daemon of its own, for ``tma bench worker`` replicas that share a daemon and a run directory.
"""

from __future__ import annotations

import hashlib
import signal
import socket
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any, Callable, Sequence

from .job import JobOptions, allow_starts, run_one, stop_all
from .progress import ProgressPrinter
from .rundir import BenchRunDir


def plan(experiments: Sequence[str], profile: str, teachers: Sequence[str] | None = None,
         levels: Sequence[str] | None = None, seeds: int | Sequence[int] | None = None,
         random_every_level: bool = False) -> list[dict[str, Any]]:
    """The run specs (JSON-safe dicts with ``run_id`` and ``curriculum_name``) of these experiments,
    seed-major: every configuration's seed 0 comes before any seed 1, so a benchmark stopped
    part-way (or still running) has its configurations at equal seed counts.

    Random uses no expert knowledge, so its runs at two levels of one experiment, student variant
    and seed would be the same run twice: only the first selected level's is kept (the report
    borrows it as the other levels' baseline) unless ``random_every_level``.
    Raises :class:`benchmark.catalogue.CatalogueError` for an unknown or unavailable experiment."""
    from benchmark.catalogue import get_experiment

    specs: list[dict[str, Any]] = []
    for name in experiments:
        experiment = get_experiment(name)
        for run in experiment.runs(profile=profile, teachers=list(teachers) if teachers else None,
                                   levels=list(levels) if levels else None, seeds=seeds):
            specs.append({**run.to_dict(), "run_id": run.run_id, "curriculum_name": run.curriculum_name})
    if not random_every_level:
        specs = _one_random_level(specs)
    specs.sort(key=lambda spec: spec["seed"])  # stable: within a seed, the catalogue's order
    return specs


def _one_random_level(specs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    kept: list[dict[str, Any]] = []
    seen: set[tuple[Any, ...]] = set()
    for spec in specs:
        if spec["teacher"] == "random":
            key = (spec["experiment"], spec["variant"], spec["seed"])
            if key in seen:
                continue
            seen.add(key)
        kept.append(spec)
    return kept


def bench_namespace(bench_dir: str | Path) -> str:
    """A zenoh namespace of this run dir's own, the same at every relaunch."""
    digest = hashlib.sha1(str(Path(bench_dir).resolve()).encode()).hexdigest()[:12]
    return f"tma-bench-{digest}"


def _advertised(endpoint: str) -> str:
    """What students connect to for a daemon listening on ``endpoint`` (0.0.0.0: this host's name)."""
    return endpoint.replace("0.0.0.0", socket.gethostbyname(socket.gethostname()))


Say = Callable[[str], None]


def _print(line: str) -> None:
    print(line, flush=True)


def _describe(result: dict[str, Any], index: int, total: int) -> str:
    status = result["status"]
    line = f"[{index}/{total}] {result['run_id']}: {status}"
    if status == "done":
        mastered = result.get("percent_mastered")
        line += f" in {result['seconds']:.0f} s" + (" (resumed)" if result.get("resumed") else "")
        line += f", {mastered:.1f}% mastered" if mastered is not None else ""
    elif status == "failed":
        line += f" (exit {result['returncode']}; see {result['log']})"
    return line


def launch(bench_dir: str | Path, specs: Sequence[dict[str, Any]], experiments: Sequence[str], profile: str,
           backend: Any, *, daemon_host: str = "127.0.0.1", daemon_port: int | None = None,
           connect: Sequence[str] | None = None, namespace: str | None = None, threads: int = 1,
           device: str = "cpu", checkpoint_every: int | None = None, progress_every: float = 0.0,
           zenoh_config: str | None = None, say: Say = _print) -> dict[str, Any]:
    """Run every seed of ``specs`` not done yet; returns ``{"counts": {...}, "results": [...],
    "interrupted": bool}``. With ``connect`` the seeds use that daemon instead of starting one.
    ``zenoh_config`` goes to the started daemon and to every student."""
    from teacher_service.launcher import DaemonProcess, free_tcp_port

    run_dir = BenchRunDir(bench_dir)
    run_dir.record(experiments, profile, specs)
    before = Counter(run_dir.status(spec) for spec in specs)
    todo = [spec for spec in specs if run_dir.status(spec) != "done"]
    say(f"{run_dir.path}: {len(specs)} runs ({before['done']} done, {before['partial']} to resume, "
        f"{before['new']} new), backend {backend.name}")
    outcome: dict[str, Any] = {"counts": dict(before), "results": [], "interrupted": False}
    if not todo:
        return outcome
    stop_requested = False

    def on_signal(*_: Any) -> None:
        nonlocal stop_requested
        stop_requested = True
        backend.stop()  # every student checkpoints and exits; the daemon stops after them

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    daemon = None
    try:
        if connect is None:
            namespace = namespace or bench_namespace(run_dir.path)
            daemon = DaemonProcess(daemon_port or free_tcp_port(), run_dir.daemon_state, namespace=namespace,
                                   log_path=run_dir.path / "daemon.log", host=daemon_host,
                                   extra_args=["--zenoh-config", zenoh_config] if zenoh_config else ()
                                   ).start(timeout=60)
            connect = [_advertised(daemon.endpoint)]
        options = JobOptions(connect=list(connect), namespace=namespace, threads=threads, device=device,
                             checkpoint_every=checkpoint_every, zenoh_config=zenoh_config)
        started = time.monotonic()
        with ProgressPrinter(run_dir, todo, progress_every, say):
            for index, result in enumerate(backend.run(todo, str(run_dir.path), options), 1):
                outcome["results"].append(result)
                say(_describe(result, index, len(todo)))
        outcome["seconds"] = round(time.monotonic() - started, 1)
    finally:
        if daemon is not None:
            daemon.terminate()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    outcome["interrupted"] = stop_requested
    outcome["counts"] = dict(Counter(run_dir.status(spec) for spec in specs))
    return outcome


def work(bench_dir: str | Path, specs: Sequence[dict[str, Any]], experiments: Sequence[str], profile: str,
         options: JobOptions, progress_every: float = 0.0, poll_s: float = 30.0,
         say: Say = _print) -> dict[str, Any]:
    """One ``tma bench worker``: take the runs nobody holds, one after another. While runs that
    other workers hold are left, look again every ``poll_s``: a worker that died leaves a claim that
    goes stale, and its seed is taken over from its checkpoint. Ends when every run is done, or
    failed in this worker (not retried here), or on SIGTERM / SIGINT."""
    run_dir = BenchRunDir(bench_dir)
    run_dir.record(experiments, profile, specs)
    results: list[dict[str, Any]] = []
    failed: set[str] = set()
    stop = threading.Event()
    last_said = 0

    def on_signal(*_: Any) -> None:
        stop.set()
        stop_all()

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    allow_starts()
    try:
        with ProgressPrinter(run_dir, specs, progress_every, say):
            while not stop.is_set():
                held_elsewhere = 0
                for spec in specs:
                    if stop.is_set():
                        break
                    if spec["run_id"] in failed or run_dir.status(spec) == "done":
                        continue
                    result = run_one(spec, str(run_dir.path), options)
                    if result["status"] == "busy":
                        held_elsewhere += 1
                        continue
                    if result["status"] == "failed":
                        failed.add(spec["run_id"])
                    results.append(result)
                    say(_describe(result, len(results), len(specs)))
                if not held_elsewhere:
                    break
                if held_elsewhere != last_said:
                    say(f"waiting: {held_elsewhere} run(s) held by other workers; looking every {poll_s:g} s")
                    last_said = held_elsewhere
                stop.wait(poll_s)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return {"results": results, "interrupted": stop.is_set(),
            "counts": dict(Counter(run_dir.status(spec) for spec in specs))}


def exit_code(outcome: dict[str, Any]) -> int:
    if outcome.get("interrupted"):
        return 130
    return 1 if any(r["status"] == "failed" for r in outcome["results"]) else 0

