"""Per-episode cost of a teacher as its history grows, and whether its deferred work stalls the daemon.

    python -m perf.teacher_update --teacher alp_gmm --episodes 100000
    python -m perf.teacher_update --teacher goal_gan        # also spdl, setter_solver (torch extra)

The requirement checked: a refit or training step never stalls a daemon request for more than
2 ms.  Teachers with deferred results (the GMM teachers' refits; GoalGAN, Setter-Solver and SPDL's
training steps) compute them in a fit worker and install each one ``fit_lag`` / ``train_lag``
episodes later; an install whose result is not ready yet waits for it, and the teacher records
that wait itself (``teacher.install_waits``, shown by ``describe()``), which is what is read here.

Part 1, in-process: the teacher, built as the daemon builds it (Table 2 defaults, then
``DEFAULTS`` for the teacher, then ``--hp``), with its deferred work in a one-process pool set up
as the daemon's fit worker, is driven flat out for ``--episodes`` episodes.  The student is the
synthetic Stump Tracks student, or :class:`BinaryStudent` for GoalGAN and Setter-Solver, which
learn from binary success.  Every ``sample_task`` and ``episodic_update`` call is timed; the time
an update waited for an install is taken out of it and reported apart (``install_wait_*``).  A
teacher that needs steps (SPDL) also gets per-step records and value estimates from a local value
function (the student's noise-free expected return); ``step_update`` and ``value_update`` are
timed apart.

Part 2, through the daemon (``--daemon-episodes``; 0 skips it): a client drives the same teacher
over zenoh, once flat out and once with episodes of ``--paced-episode-ms``, while a second client
samples the same curriculum every 2 ms (``probe_sample_*``).

Output: progress on stderr; the last line of stdout is one JSON object: the settings (teacher,
level, episodes, hyperparameters, student); the in-process figures (``sample_*_us``,
``update_*_us``, ``update_mean_us_by_history`` at 1k, 10k and 100k episodes, the pool's
``fit_*_ms``, ``lag_episodes``, ``min_episode_ms_without_waits`` = longest step / lag, the install
record); the daemon figures (``max_request_wait_ms``, ``request_p99_ms``, ``requests_over_2ms``,
their ``_paced`` twins, ``daemon_install_*``, ``probe_*``); and ``target_met_flat_out`` /
``target_met_paced``: no install waited over 2 ms in the daemon (None when the teacher defers
nothing).
"""

from __future__ import annotations

import argparse
import importlib
import json
import multiprocessing
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from protocol import TeacherClient
from protocol.messages import CreateSpec, StepRecord
from protocol.name_value import parse_name_values
from student_service.synthetic import EpisodeResult
from student_service.synthetic_worker import stump_tracks_student
from teacher_service.curriculum import build_teacher_parts
from teacher_service.fit_pool import init_fit_worker
from teacher_service.teachers import Teacher
from teacher_service.testing import success_probability

from ._common import start_daemon, stop_daemon, unique_namespace

SPACE = "stump_tracks"
HISTORY_POINTS = (1_000, 10_000, 100_000)
WINDOW = 1_000
TARGET_MAX_REQUEST_WAIT_MS = 2.0
# Per-teacher defaults of --episodes / --daemon-episodes / --paced-episode-ms, the student and
# hyperparameters other than Table 2's (--hp adds more).  The neural teachers' training steps are
# slow, so their runs are shorter; a paced student is about twice as slow as the fastest one that
# never waits (step time / lag).  GoalGAN and Setter-Solver get the binary student, which succeeds
# on some tasks from the start: the synthetic student succeeds nowhere for thousands of episodes,
# and GoalGAN skips every training until it does.  GoalGAN also gets "high" expert knowledge: with
# "low" and seed 0 its initial goals sit on stumps no student passes and it never trains.  SPDL's
# Table 2 schedule (200k steps, then every 100k) assumes RL episodes of ~1,000 steps; the synthetic
# student's failed episodes last ~50, hence n_offset=20,000 and n_step=10,000.
DEFAULTS: dict[str, dict[str, Any]] = {
    "goal_gan": {"episodes": 5_000, "daemon_episodes": 2_000, "paced_episode_ms": 40.0, "student": "binary",
                 "level": "high"},
    "setter_solver": {"episodes": 5_000, "daemon_episodes": 2_000, "paced_episode_ms": 10.0, "student": "binary"},
    "spdl": {"episodes": 5_000, "daemon_episodes": 2_000, "paced_episode_ms": 10.0,
             "hp": {"n_offset": 20_000, "n_step": 10_000}},
}
FALLBACK_DEFAULTS: dict[str, Any] = {"episodes": 100_000, "daemon_episodes": 3_000, "paced_episode_ms": 5.0,
                                     "level": "low"}
BINARY_EPISODE_LENGTH = 20  # drive_binary's
# After create, before timing: the daemon's fit worker imports scikit-learn, or torch for the neural
# teachers (--warm-up-s).
WARM_UP_S = 3.0
TORCH_WARM_UP_S = 8.0


class TimedPool:
    """A fit executor that records how long each submitted call ran in the pool."""

    def __init__(self, pool: ProcessPoolExecutor):
        self.pool = pool
        self.durations: list[float] = []

    def submit(self, fn, *args):
        return _Unwrap(self.pool.submit(_timed_call, fn, *args), self.durations)


class _Unwrap:
    def __init__(self, future, durations):
        self.future, self.durations = future, durations
        self.recorded = False

    def result(self, timeout=None):
        value, seconds = self.future.result(timeout)
        if not self.recorded:
            self.durations.append(seconds)
            self.recorded = True
        return value

    def done(self) -> bool:
        return self.future.done()


def _timed_call(fn, *args):
    started = time.perf_counter()
    value = fn(*args)
    return value, time.perf_counter() - started


def _warm_worker(module: str, needs_torch: bool) -> None:
    """Import the teacher's module (and torch, on one thread) in the worker before timing."""
    importlib.import_module(module)
    if needs_torch:
        from teacher_service.teachers.torch_utils import fit_worker_threads

        fit_worker_threads()


def step_records(task_id: int, task: np.ndarray, episodic_return: float, length: int) -> list[dict[str, Any]]:
    """What a student sends for one episode: one record a step, the return spread evenly over them,
    done on the last, the first carrying the initial observation (here: the task itself)."""
    length = max(1, int(length))
    reward = float(episodic_return) / length
    records = [{"task_id": task_id, "reward": reward, "done": False, "obs": None} for _ in range(length)]
    records[0]["obs"] = [float(v) for v in task]
    records[-1]["done"] = True
    return records


class BinaryStudent:
    """The student of ``teacher_service.testing.drive_binary`` with the synthetic student's interface:
    success with probability ``success_probability(task)`` (low stumps succeed, high ones fail), drawn
    from an RNG seeded by (seed, episode index); return 250 on success, else a slowly rising negative
    value; 20 steps.  It gives GoalGAN goals of intermediate difficulty from the first episodes, so
    the GAN trains every ~n x n_rollouts episodes, as it would with a learning agent."""

    def __init__(self, seed: int):
        self.seed = seed
        self.episodes = 0

    def _failure_return(self) -> float:
        return -100.0 + 50.0 * min(1.0, self.episodes / 1000)

    def episode(self, task: Any) -> EpisodeResult:
        task = np.asarray(task, dtype=np.float64)
        success = bool(np.random.default_rng((self.seed, self.episodes)).random() < success_probability(task))
        ret = 250.0 if success else self._failure_return()
        self.episodes += 1
        return EpisodeResult(ret, success, BINARY_EPISODE_LENGTH)

    def expected_return(self, task: Any) -> float:
        p = success_probability(np.asarray(task, dtype=np.float64))
        return p * 250.0 + (1.0 - p) * self._failure_return()

    def percent_mastered(self) -> None:
        return None


def make_student(kind: str, seed: int):
    return BinaryStudent(seed) if kind == "binary" else stump_tracks_student(seed)


def value_function(student):
    """The local value function SPDL is answered with: the student's noise-free expected return."""
    def estimate(tasks: np.ndarray, obs: list[Any] | None = None) -> list[float]:
        return [student.expected_return(task) for task in np.asarray(tasks, dtype=np.float64)]
    return estimate


def install_lag(teacher: Teacher) -> int | None:
    """Episodes between submitting a deferred step and installing it (``fit_lag`` / ``train_lag``)."""
    for name in ("train_lag", "fit_lag"):
        if name in teacher.hp:
            return int(teacher.hp[name])
    return None


def _us(ns: np.ndarray, q: float | None = None) -> float | None:
    if not len(ns):
        return None
    value = float(ns.mean()) if q is None else float(np.percentile(ns, q))
    return round(value / 1e3, 2)


def in_process(teacher_name: str, level: str, episodes: int, seed: int, hp: dict[str, Any],
               student_kind: str) -> dict:
    # built as the daemon builds it, so both parts run the same teacher (expert knowledge included)
    _, _, teacher = build_teacher_parts(CreateSpec(teacher_name, SPACE, level, hp, seed=seed))
    student = make_student(student_kind, seed)
    values = value_function(student)
    needs_torch = "torch" in teacher.requires
    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                               initializer=init_fit_worker, initargs=(os.getpid(),))
    timed_pool = TimedPool(pool)
    teacher.fit_executor = timed_pool
    pool.submit(_warm_worker, type(teacher).__module__, needs_torch).result()  # start the worker before timing
    waits = teacher.install_waits
    sample_ns = np.empty(episodes, dtype=np.int64)
    update_ns = np.empty(episodes, dtype=np.int64)
    step_ns: list[int] = []
    value_ns: list[int] = []
    answered: int | None = None
    clock = time.perf_counter_ns
    try:
        for i in range(episodes):
            t0 = clock()
            task = teacher.sample_task()
            t1 = clock()
            result = student.episode(task)
            if teacher.needs_steps:
                records = step_records(i, task, result.episodic_return, result.length)
                before = waits.total_s
                s0 = clock()
                teacher.step_update(records)
                step_ns.append(clock() - s0 - round((waits.total_s - before) * 1e9))
                teacher.observe_episode(i, result.length)
            before = waits.total_s
            t2 = clock()
            teacher.episodic_update(task, teacher.knowledge.reward_scale(result.episodic_return), result.success)
            t3 = clock()
            sample_ns[i] = t1 - t0
            update_ns[i] = t3 - t2 - round((waits.total_s - before) * 1e9)  # a wait is not teacher work
            request = teacher.value_request()
            if request is not None and request["update"] != answered:
                answered = request["update"]
                estimates = values(request["tasks"], request["obs"])
                before = waits.total_s
                v0 = clock()
                teacher.value_update(request["update"], estimates, "perf")
                value_ns.append(clock() - v0 - round((waits.total_s - before) * 1e9))
    finally:
        pool.shutdown(cancel_futures=True)
    by_history = {}
    for point in HISTORY_POINTS:
        if point <= episodes:
            window = update_ns[max(0, point - WINDOW):point]
            by_history[str(point)] = round(float(window.mean()) / 1e3, 2)
    fits = np.array(timed_pool.durations) * 1e3
    lag = install_lag(teacher)
    out = {
        "sample_mean_us": _us(sample_ns),
        "sample_p99_us": _us(sample_ns, 99),
        "update_mean_us": _us(update_ns),
        "update_p99_us": _us(update_ns, 99),
        "update_max_us": round(float(update_ns.max()) / 1e3, 2),
        "update_mean_us_by_history": by_history,
        "fits": int(len(fits)),
        "fit_first_ms": round(float(fits[0]), 2) if len(fits) else None,
        "fit_mean_ms": round(float(fits.mean()), 2) if len(fits) else None,
        "fit_p99_ms": round(float(np.percentile(fits, 99)), 2) if len(fits) else None,
        "fit_max_ms": round(float(fits.max()), 2) if len(fits) else None,
        "lag_episodes": lag,
        "min_episode_ms_without_waits": round(float(fits.max()) / lag, 2) if len(fits) and lag else None,
        **waits.describe(),
        "install_wait_s_total": round(waits.total_s, 2),
        "final_percent_mastered": student.percent_mastered(),
    }
    if teacher.needs_steps:
        steps, vals = np.array(step_ns), np.array(value_ns)
        out.update(step_update_mean_us=_us(steps), step_update_p99_us=_us(steps, 99),
                   value_updates=len(vals), value_update_mean_us=_us(vals),
                   value_update_max_us=round(float(vals.max()) / 1e3, 2) if len(vals) else None,
                   teacher_updates=teacher.describe().get("updates"),
                   value_source=teacher.describe().get("value_source"))
    return out


def through_daemon(teacher_name: str, level: str, episodes: int, seed: int, episode_s: float, workdir: Path,
                   hp: dict[str, Any], student_kind: str, warm_up_s: float) -> dict:
    namespace = unique_namespace("update")
    workdir.mkdir(parents=True, exist_ok=True)
    daemon = start_daemon(workdir / "state", namespace, workdir / "daemon.log")
    waits = []
    try:
        with TeacherClient("update", connect=daemon.endpoint, namespace=namespace) as client:
            client.wait_until_ready(30)
            student = make_student(student_kind, seed)
            created = client.create(teacher_name, SPACE, level, hyperparameters=hp, seed=seed)
            needs_steps = bool(created["teacher"].get("needs_steps"))
            if needs_steps:
                client.serve_value_estimator(value_function(student))
            time.sleep(warm_up_s)  # let the daemon's fit worker import scikit-learn or torch
            probe = SampleProbe(daemon.endpoint, namespace)
            probe.start()
            for i in range(episodes):
                t0 = time.perf_counter()
                task = client.sample_task()
                t1 = time.perf_counter()
                result = student.episode(task.params)
                if needs_steps:  # published, not acknowledged: not a request wait
                    client.report_steps(StepRecord(**r) for r in
                                        step_records(task.id, task.params, result.episodic_return, result.length))
                if episode_s:
                    time.sleep(episode_s)
                t2 = time.perf_counter()
                client.report_episode(task, result.episodic_return, success=result.success, length=result.length)
                t3 = time.perf_counter()
                waits += [t1 - t0, t3 - t2]
            probe.stop()
            description = client.describe()["teacher"]
    finally:
        stop_daemon(daemon)
    state = description["state"]
    waits_ms = np.array(waits) * 1e3
    return {"install_wait_max_ms": state.get("install_wait_max_ms"),
            "install_waits_over_2ms": state.get("install_waits_over_2ms"), "installs": state.get("installs"),
            "max_ms": round(float(waits_ms.max()), 2), "p99_ms": round(float(np.percentile(waits_ms, 99)), 3),
            "over_2ms": int((waits_ms > TARGET_MAX_REQUEST_WAIT_MS).sum()), "requests": len(waits),
            "value_source": state.get("value_source"), **probe.summary()}


class SampleProbe:
    """Another client sampling the same curriculum every 2 ms while the student runs: how long a
    sample request waits when the student's reports need a deferred result (the daemon holds those
    reports, off its lock, so samples should not wait). Its tasks are never reported."""

    def __init__(self, endpoint: str, namespace: str, period_s: float = 0.002):
        import threading

        self.client = TeacherClient("update", connect=endpoint, namespace=namespace, client_id="probe").open()
        self.period_s = period_s
        self.waits: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sample-probe")

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            t0 = time.perf_counter()
            self.client.sample_task()
            self.waits.append(time.perf_counter() - t0)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()
        self.client.close()

    def summary(self) -> dict[str, Any]:
        ms = np.array(self.waits) * 1e3
        if not len(ms):
            return {"probe_samples": 0}
        return {"probe_samples": len(ms), "probe_sample_max_ms": round(float(ms.max()), 2),
                "probe_sample_p99_ms": round(float(np.percentile(ms, 99)), 3),
                "probe_samples_over_2ms": int((ms > TARGET_MAX_REQUEST_WAIT_MS).sum())}


def _no_slow_install(run: dict) -> bool | None:
    """Whether no install waited over 2 ms in a daemon run (None: the teacher defers nothing)."""
    return None if run["install_waits_over_2ms"] is None else run["install_waits_over_2ms"] == 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m perf.teacher_update", description=__doc__.split("\n\n")[0])
    parser.add_argument("--teacher", default="alp_gmm")
    parser.add_argument("--episodes", type=int, default=None,
                        help=f"in-process episodes (default {FALLBACK_DEFAULTS['episodes']}; "
                             f"{DEFAULTS['goal_gan']['episodes']} for the neural teachers)")
    parser.add_argument("--daemon-episodes", type=int, default=None,
                        help=f"episodes of each daemon run (default {FALLBACK_DEFAULTS['daemon_episodes']}; "
                             f"{DEFAULTS['goal_gan']['daemon_episodes']} for the neural teachers; 0 skips them)")
    parser.add_argument("--paced-episode-ms", type=float, default=None,
                        help="episode duration of the paced daemon run in ms (default 5; "
                             + ", ".join(f"{k} {v['paced_episode_ms']:g}" for k, v in DEFAULTS.items())
                             + "; a fast RL episode is ~1 s)")
    parser.add_argument("--hp", action="append", default=[], metavar="NAME=VALUE",
                        help="a hyperparameter (repeatable; the value is read as JSON)")
    parser.add_argument("--warm-up-s", type=float, default=None,
                        help=f"wait after creating the daemon's curriculum, before timing (default {WARM_UP_S}; "
                             f"{TORCH_WARM_UP_S} for the neural teachers)")
    parser.add_argument("--level", default=None, choices=("none", "low", "high"),
                        help="expert-knowledge level (default low; high for goal_gan)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    defaults = DEFAULTS.get(args.teacher, FALLBACK_DEFAULTS)
    try:
        hp = {**defaults.get("hp", {}), **parse_name_values(args.hp, "--hp")}
    except ValueError as exc:
        parser.error(str(exc))
    student_kind = defaults.get("student", "synthetic")
    level = args.level or defaults.get("level", "low")
    warm_up_s = args.warm_up_s if args.warm_up_s is not None else TORCH_WARM_UP_S if args.teacher in DEFAULTS \
        else WARM_UP_S
    episodes = defaults["episodes"] if args.episodes is None else args.episodes
    daemon_episodes = defaults["daemon_episodes"] if args.daemon_episodes is None else args.daemon_episodes
    paced_ms = defaults["paced_episode_ms"] if args.paced_episode_ms is None else args.paced_episode_ms
    if episodes < 1 or daemon_episodes < 0 or paced_ms < 0:
        parser.error("--episodes must be >= 1, --daemon-episodes and --paced-episode-ms >= 0")
    print(f"in-process: {args.teacher}, {episodes} episodes ...", file=sys.stderr, flush=True)
    result = {"teacher": args.teacher, "level": level, "episodes": episodes, "hyperparameters": hp,
              "student": student_kind, **in_process(args.teacher, level, episodes, args.seed, hp, student_kind)}
    if daemon_episodes:
        with tempfile.TemporaryDirectory(prefix="tma-perf-update-") as tmp:
            print(f"through the daemon, {daemon_episodes} episodes as fast as possible ...", file=sys.stderr,
                  flush=True)
            fast = through_daemon(args.teacher, level, daemon_episodes, args.seed, 0.0, Path(tmp) / "fast", hp,
                                  student_kind, warm_up_s)
            print(f"through the daemon, {paced_ms} ms episodes ...", file=sys.stderr, flush=True)
            paced = through_daemon(args.teacher, level, daemon_episodes, args.seed, paced_ms / 1e3,
                                   Path(tmp) / "paced", hp, student_kind, warm_up_s)
        result.update(max_request_wait_ms=fast["max_ms"], request_p99_ms=fast["p99_ms"],
                      requests_over_2ms=fast["over_2ms"], paced_episode_ms=paced_ms,
                      max_request_wait_ms_paced=paced["max_ms"], request_p99_ms_paced=paced["p99_ms"],
                      requests_over_2ms_paced=paced["over_2ms"],
                      daemon_installs=fast["installs"], daemon_install_wait_max_ms=fast["install_wait_max_ms"],
                      daemon_install_waits_over_2ms=fast["install_waits_over_2ms"],
                      daemon_installs_paced=paced["installs"],
                      daemon_install_wait_max_ms_paced=paced["install_wait_max_ms"],
                      daemon_install_waits_over_2ms_paced=paced["install_waits_over_2ms"],
                      daemon_requests=fast["requests"],
                      **{k: fast[k] for k in fast if k.startswith("probe_")},
                      **{f"{k}_paced": paced[k] for k in paced if k.startswith("probe_")})
        if fast["value_source"] is not None:
            result.update(daemon_value_source=fast["value_source"], daemon_value_source_paced=paced["value_source"])
        # The requirement: no install (a fit or training step) stalls the daemon's requests over 2 ms:
        # no install waited inline, holding the daemon's lock (the probe's samples show the effect).
        result.update(target_met_flat_out=_no_slow_install(fast), target_met_paced=_no_slow_install(paced))
    result.update(target_update_mean_us=300, target_max_request_wait_ms=TARGET_MAX_REQUEST_WAIT_MS)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
