"""The cost of the daemon's durability policies: fsync "never" vs "always".

Two measurements per policy, in one run:

* store: ``CurriculumStore.append`` called directly (no bus, no daemon) on a fresh store in a
  temporary directory, N events alternating the two events an unbatched client makes the daemon
  log: a ``sample`` event ``{"op": "sample", "client", "seq", "n": 1}`` and a one-report ``report``
  event (return, success None, length), with a real-looking client id, growing seq and task id.
  Reported: appends/s over the whole run (N / elapsed) and p50/p99 of each append
  (``time.perf_counter_ns`` around the call).  "always" is much slower, so it gets its own, smaller
  N (``--n-always``); the policies are measured alternately in ``--rounds`` rounds.
* daemon: a teacher daemon process (``DaemonProcess``, unique namespace, state directory in the
  same place, ``--fsync <policy>``) and one ``TeacherClient`` in this process doing unbatched
  episodes (``sample_task()`` + acknowledged ``report_episode()``, report_batch_size=1, zero-length
  episode) for ``--duration`` seconds after ``--warmup``; then the same with batches of ``--batch``
  (``sample_tasks(B)`` + one report batch).  Reported: episodes/s; the daemon's episode count is
  checked against the client's.

fsync only means something on a real disk: the state directory defaults to the system temp dir
and its filesystem type is reported (``state_fs``; on tmpfs the two policies cost the same); use
``--dir`` to measure another disk.  The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import msgpack

from protocol.client import TeacherClient
from teacher_service.store import CurriculumStore

from ._common import emit, filesystem_of, start_daemon, stop_daemon, summarize_ns, unique_namespace
from .teacher_throughput import batched_episodes, unbatched_episode

POLICIES = ("never", "always")
CLIENT_ID = "client-3f9a1c07b2de"


def realistic_event(i: int) -> dict:
    """Event i of an unbatched client: even i a sample, odd i the report of the task it sampled."""
    seq, task_id = 1000 + i // 2, 50_000 + i // 2
    if i % 2 == 0:
        return {"op": "sample", "client": CLIENT_ID, "seq": seq, "n": 1}
    return {"op": "report", "client": CLIENT_ID, "seq": seq,
            "reports": [{"task_id": task_id, "return": 187.34159265 + i % 7, "success": None,
                         "length": 1600 + i % 400}]}


def store_append_ns(directory: Path, policy: str, n: int, offset: int) -> tuple[list[int], float]:
    """Per-append latencies (ns) and elapsed seconds of n appends to a fresh store."""
    store = CurriculumStore(directory, policy)
    store.create({"teacher": "random", "space": "stump_tracks"})
    events = [realistic_event(offset + i) for i in range(n)]
    clock = time.perf_counter_ns
    out = []
    try:
        started = time.perf_counter()
        for event in events:
            t0 = clock()
            store.append(event)
            out.append(clock() - t0)
        elapsed = time.perf_counter() - started
    finally:
        store.close()
    return out, elapsed


def daemon_eps(base: Path, policy: str, duration: float, warmup: float, batch: int) -> dict:
    """Episodes/s (unbatched and batched) through a daemon with ``--fsync policy`` and one client."""
    namespace = unique_namespace(f"fsync-{policy}")
    run_dir = Path(tempfile.mkdtemp(prefix=f"daemon-{policy}-", dir=base))
    daemon = None
    try:
        daemon = start_daemon(run_dir / "state", namespace, run_dir / "daemon.log", fsync=policy)
        out = {}
        acked = 0
        with TeacherClient("fsync", connect=daemon.endpoint, namespace=namespace, report_batch_size=1,
                           request_timeout=10.0) as single, \
                TeacherClient("fsync", connect=daemon.endpoint, namespace=namespace, report_batch_size=batch,
                              request_timeout=10.0) as batched:
            single.wait_until_ready(20)
            single.create(teacher="random", space="stump_tracks")
            batched.create(teacher="random", space="stump_tracks")
            for name, unit in (("unbatched", lambda: unbatched_episode(single)),
                               ("batched", lambda: batched_episodes(batched, batch))):
                end_warm = time.perf_counter() + warmup
                while time.perf_counter() < end_warm:
                    acked += unit()
                count = 0
                started = time.perf_counter()
                end = started + duration
                while time.perf_counter() < end:
                    count += unit()
                elapsed = time.perf_counter() - started
                acked += count
                out[name] = count / elapsed
            stats = single.stats()
        out["counts_match"] = stats["episodes"] == acked and stats["pending"] == 0
        return out
    finally:
        stop_daemon(daemon)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Cost of fsync 'never' vs 'always' for the teacher's event log.")
    parser.add_argument("--n", type=int, default=20000, help="store appends with fsync 'never' (default 20000)")
    parser.add_argument("--n-always", type=int, default=600, help="store appends with fsync 'always' (default 600)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating store rounds per policy (default 3)")
    parser.add_argument("--duration", type=float, default=3.0, help="daemon seconds per policy and mode (default 3)")
    parser.add_argument("--warmup", type=float, default=0.5, help="daemon warm-up seconds per mode (default 0.5)")
    parser.add_argument("--batch", type=int, default=256, help="batch size of the daemon's batched mode (default 256)")
    parser.add_argument("--dir", default=None, help="where state goes (default: the system temp dir)")
    parser.add_argument("--skip-daemon", action="store_true", help="only the direct store measurement")
    args = parser.parse_args(argv)
    if min(args.n, args.n_always, args.rounds) < 1:
        parser.error("--n, --n-always and --rounds must be >= 1")

    base = Path(tempfile.mkdtemp(prefix="tma-perf-fsync-", dir=args.dir))
    try:
        fs = filesystem_of(base)
        print(f"state under {base} ({fs})")
        sizes = [len(msgpack.packb(realistic_event(i), use_bin_type=True)) + 8 for i in range(2)]
        print(f"record sizes on disk (header + msgpack): sample {sizes[0]} B, report {sizes[1]} B")

        lat = {p: [] for p in POLICIES}
        elapsed = {p: 0.0 for p in POLICIES}
        counts = {"never": args.n, "always": args.n_always}
        for r in range(args.rounds):
            for policy in (POLICIES if r % 2 == 0 else POLICIES[::-1]):
                m = counts[policy] // args.rounds + (1 if r < counts[policy] % args.rounds else 0)
                if m == 0:
                    continue
                ns, secs = store_append_ns(base / f"store-{policy}-{r}", policy, m, offset=r * 1_000_000)
                lat[policy].extend(ns)
                elapsed[policy] += secs
        store = {p: {**summarize_ns(lat[p]), "appends_per_s": len(lat[p]) / elapsed[p]} for p in POLICIES}
        for p in POLICIES:
            print(f"store fsync={p:6s}: {len(lat[p])} appends, {store[p]['appends_per_s']:,.0f} appends/s, "
                  f"latency us {summarize_ns(lat[p])}")

        daemon = {}
        if not args.skip_daemon:
            for policy in POLICIES:
                daemon[policy] = daemon_eps(base, policy, args.duration, args.warmup, args.batch)
                d = daemon[policy]
                print(f"daemon fsync={policy:6s}, 1 client: {d['unbatched']:,.0f} episodes/s unbatched, "
                      f"{d['batched']:,.0f} episodes/s batched (B={args.batch}); counts match: {d['counts_match']}")
    finally:
        shutil.rmtree(base, ignore_errors=True)

    result = {
        "store_never_p50_us": store["never"]["p50"], "store_never_p99_us": store["never"]["p99"],
        "store_never_appends_per_s": round(store["never"]["appends_per_s"]),
        "store_always_p50_us": store["always"]["p50"], "store_always_p99_us": store["always"]["p99"],
        "store_always_appends_per_s": round(store["always"]["appends_per_s"]),
        "store_n_never": len(lat["never"]), "store_n_always": len(lat["always"]),
    }
    if daemon:
        result.update({
            "daemon_never_eps": round(daemon["never"]["unbatched"]),
            "daemon_always_eps": round(daemon["always"]["unbatched"]),
            "daemon_never_batched_eps": round(daemon["never"]["batched"]),
            "daemon_always_batched_eps": round(daemon["always"]["batched"]),
            "daemon_counts_match": daemon["never"]["counts_match"] and daemon["always"]["counts_match"],
            "batch": args.batch, "duration_s": args.duration,
        })
    result["state_fs"] = fs
    emit(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
