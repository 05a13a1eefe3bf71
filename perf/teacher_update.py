"""Per-episode cost of a teacher (sample_task + episodic_update) as its history grows, and how long
daemon requests wait while the teacher refits.

    python -m perf.teacher_update --teacher alp_gmm --episodes 100000

Part 1, in-process: the teacher (Table 2 defaults) is driven by a synthetic student on Stump Tracks
for ``--episodes`` episodes, with its model fits in a one-process pool exactly as the daemon runs
them.  Every ``sample_task`` and ``episodic_update`` call is timed.  When a deferred fit is due and
not finished, the wait for it happens *before* the timed update and is reported apart
(``fit_wait``): it is the time a student faster than the fit would lose, not teacher work.
Reported: mean and p99 of both calls over the whole run (the episodes that close a batch and submit
a fit included), the update's mean in windows at 1k, 10k and 100k episodes of history, and the fit
durations.

Part 2, through the daemon: a client drives the same teacher over zenoh and the longest single
request (sample or report round trip) is reported as ``max_request_wait_ms``, once as fast as the
client can go and once with a student whose episodes take ``--paced-episode-ms``.  A request can
only wait for a fit when episodes come faster than ``fit time / fit_lag``.  The teacher's own
record of how long installs waited for their fit (``describe()``: ``fit_wait_max_ms``) separates
those waits from the machine's scheduling noise.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from protocol import TeacherClient
from student_service.synthetic_worker import stump_tracks_student
from teacher_service.knowledge import ExpertKnowledge
from teacher_service.spaces import BUILTIN_SPACES
from teacher_service.teachers import make_teacher
from teacher_service.teachers.gmm import GMMTeacher

from ._common import start_daemon, stop_daemon, unique_namespace

SPACE = BUILTIN_SPACES["stump_tracks"]
HISTORY_POINTS = (1_000, 10_000, 100_000)
WINDOW = 1_000


class TimedPool:
    """A fit executor that records how long each fit took in the pool."""

    def __init__(self, pool: ProcessPoolExecutor):
        self.pool = pool
        self.durations: list[float] = []

    def submit(self, fn, *args):
        future = self.pool.submit(_timed_call, fn, *args)
        result: "multiprocessing.Future" = _Unwrap(future, self.durations)
        return result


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


def in_process(teacher_name: str, episodes: int, seed: int) -> dict:
    knowledge = ExpertKnowledge.build(SPACE, "low", np.random.default_rng(seed))
    teacher = make_teacher(teacher_name, SPACE, knowledge, seed)
    student = stump_tracks_student(seed)
    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
    timed_pool = TimedPool(pool)
    teacher.fit_executor = timed_pool
    pool.submit(int).result()  # start the worker before timing
    sample_ns = np.empty(episodes, dtype=np.int64)
    update_ns = np.empty(episodes, dtype=np.int64)
    fit_wait_ns = 0
    clock = time.perf_counter_ns
    try:
        for i in range(episodes):
            t0 = clock()
            task = teacher.sample_task()
            t1 = clock()
            result = student.episode(task)
            if isinstance(teacher, GMMTeacher) and teacher._pending is not None \
                    and teacher.episodes + 1 >= teacher._pending.install_at:
                w0 = clock()
                teacher._pending.future.result()  # a student faster than the fit waits here
                fit_wait_ns += clock() - w0
            t2 = clock()
            teacher.episodic_update(task, result.episodic_return, result.success)
            t3 = clock()
            sample_ns[i] = t1 - t0
            update_ns[i] = t3 - t2
    finally:
        pool.shutdown(cancel_futures=True)
    by_history = {}
    for point in HISTORY_POINTS:
        if point <= episodes:
            window = update_ns[max(0, point - WINDOW):point]
            by_history[str(point)] = round(float(window.mean()) / 1e3, 2)
    fits = np.array(timed_pool.durations) * 1e3
    return {
        "sample_mean_us": round(float(sample_ns.mean()) / 1e3, 2),
        "sample_p99_us": round(float(np.percentile(sample_ns, 99)) / 1e3, 2),
        "update_mean_us": round(float(update_ns.mean()) / 1e3, 2),
        "update_p99_us": round(float(np.percentile(update_ns, 99)) / 1e3, 2),
        "update_max_us": round(float(update_ns.max()) / 1e3, 2),
        "update_mean_us_by_history": by_history,
        "fits": int(len(fits)),
        "fit_mean_ms": round(float(fits.mean()), 2) if len(fits) else None,
        "fit_max_ms": round(float(fits.max()), 2) if len(fits) else None,
        "fit_wait_s_total": round(fit_wait_ns / 1e9, 2),
        "final_percent_mastered": student.percent_mastered(),
    }


def through_daemon(teacher_name: str, episodes: int, seed: int, episode_s: float, workdir: Path) -> dict:
    namespace = unique_namespace("update")
    workdir.mkdir(parents=True, exist_ok=True)
    daemon = start_daemon(workdir / "state", namespace, workdir / "daemon.log")
    waits = []
    try:
        with TeacherClient("update", connect=daemon.endpoint, namespace=namespace) as client:
            client.wait_until_ready(30)
            client.create(teacher_name, "stump_tracks", "low", seed=seed)
            student = stump_tracks_student(seed)
            time.sleep(3.0)  # let the daemon's fit worker import scikit-learn
            for _ in range(episodes):
                t0 = time.perf_counter()
                task = client.sample_task()
                t1 = time.perf_counter()
                result = student.episode(task.params)
                if episode_s:
                    time.sleep(episode_s)
                t2 = time.perf_counter()
                client.report_episode(task, result.episodic_return, success=result.success)
                t3 = time.perf_counter()
                waits += [t1 - t0, t3 - t2]
            teacher_state = client.describe()["teacher"]["state"]
    finally:
        stop_daemon(daemon)
    waits_ms = np.array(waits) * 1e3
    return {"fit_wait_max_ms": teacher_state.get("fit_wait_max_ms"),
            "fit_waits_over_2ms": teacher_state.get("fit_waits_over_2ms"),
            "max_ms": round(float(waits_ms.max()), 2), "p99_ms": round(float(np.percentile(waits_ms, 99)), 3),
            "over_2ms": int((waits_ms > 2.0).sum()), "requests": len(waits)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m perf.teacher_update", description=__doc__.split("\n\n")[0])
    parser.add_argument("--teacher", default="alp_gmm")
    parser.add_argument("--episodes", type=int, default=100_000)
    parser.add_argument("--daemon-episodes", type=int, default=3_000)
    parser.add_argument("--paced-episode-ms", type=float, default=5.0,
                        help="episode duration of the paced daemon run (a fast RL episode is ~1 s)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(f"in-process: {args.teacher}, {args.episodes} episodes ...", file=sys.stderr, flush=True)
    result = {"teacher": args.teacher, "episodes": args.episodes, **in_process(args.teacher, args.episodes, args.seed)}
    with tempfile.TemporaryDirectory(prefix="tma-perf-update-") as tmp:
        print("through the daemon, as fast as possible ...", file=sys.stderr, flush=True)
        fast = through_daemon(args.teacher, args.daemon_episodes, args.seed, 0.0, Path(tmp) / "fast")
        print(f"through the daemon, {args.paced_episode_ms} ms episodes ...", file=sys.stderr, flush=True)
        paced = through_daemon(args.teacher, args.daemon_episodes, args.seed, args.paced_episode_ms / 1e3,
                               Path(tmp) / "paced")
    result.update(max_request_wait_ms=fast["max_ms"], request_p99_ms=fast["p99_ms"],
                  requests_over_2ms=fast["over_2ms"], paced_episode_ms=args.paced_episode_ms,
                  max_request_wait_ms_paced=paced["max_ms"], requests_over_2ms_paced=paced["over_2ms"],
                  daemon_fit_wait_max_ms=fast["fit_wait_max_ms"], daemon_fit_waits_over_2ms=fast["fit_waits_over_2ms"],
                  daemon_fit_wait_max_ms_paced=paced["fit_wait_max_ms"],
                  daemon_fit_waits_over_2ms_paced=paced["fit_waits_over_2ms"],
                  daemon_requests=fast["requests"], target_update_mean_us=300, target_max_request_wait_ms=2)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
