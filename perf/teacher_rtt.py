"""Round-trip latency of ``TeacherClient.sample_task()`` and ``report_episode()`` against raw zenoh.

What is measured (all in this client process, with ``time.perf_counter_ns`` around each call):

* ``p50_us`` / ``p99_us``: one ``TeacherClient.sample_task()`` (prefetch 0, so exactly one
  acknowledged zenoh query per call) to a real teacher daemon process, started with
  ``DaemonProcess`` on a free loopback port, in its own zenoh namespace, with a temporary state
  directory (default fsync policy "never": every sampled task is appended to the curriculum's log
  before the reply).  The curriculum uses teacher "random" on the built-in space "stump_tracks".
  The time includes the client's encode / validate-on-decode / ``Task`` construction and the
  daemon's decode, lock, log write, teacher call and encode.
* ``report_p50_us`` / ``report_p99_us``: one ``report_episode()`` with ``report_batch_size=1``
  (one acknowledged report round trip) of a task sampled in the matching sample block.
* ``raw_p50_us`` / ``raw_p99_us``: the baseline, one ``querier.get()`` to a callback queryable in a
  separate process (``perf._echo_server``) whose session is built the same way as the daemon's
  (``SessionOptions(listen=[free loopback port], namespace=<the same unique namespace>)``) and which
  replies with the request payload unchanged.  Payload: ``echo_bytes`` = max(size of an encoded
  ``SampleRequest`` of this client, size of an encoded one-task ``SampleReply``) zero bytes each way,
  i.e. the raw path carries at least as many bytes as the teacher path in both directions.  The
  client side reads the reply with ``reply.ok.payload.to_bytes()`` as ``TeacherClient`` does.

Both paths share one client zenoh session (connected to both servers) and both use a querier
declared with ``Session.declare_querier(key, timeout=...)``, the primitive ``TeacherClient`` uses.
After a warm-up, the N calls of each kind are split into ``--blocks`` blocks, and blocks alternate
(raw, sample, report / sample, report, raw / ...) so machine noise hits every path alike.
CPU seconds of the daemon, the echo server and this process are read from /proc around each kind
of block, giving the CPU cost per call on each side (clock-tick resolution, 10 ms).

The last stdout line is one JSON object; ``ratio`` = p50_us / raw_p50_us; targets: ratio <= 1.3
and p99 <= 1000 us.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from protocol.client import TeacherClient
from protocol.keys import Keys
from protocol.messages import SampleReply, SampleRequest, WireTask
from protocol.session import SessionOptions, add_zenoh_config_argument, open_session

from ._common import (ECHO_ROOT, cleanup_workdir, emit, process_cpu_s, raw_call, start_daemon, start_echo_server,
                      stop_daemon, stop_process, summarize_ns, unique_namespace, wait_for_route)

TARGET_RATIO = 1.3
TARGET_P99_US = 1000.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Teacher sample/report round trip vs a raw zenoh echo.")
    parser.add_argument("--n", type=int, default=5000, help="measured calls of each kind (default 5000)")
    parser.add_argument("--warmup", type=int, default=500, help="unmeasured calls of each kind first (default 500)")
    parser.add_argument("--blocks", type=int, default=10, help="alternating measurement blocks (default 10)")
    parser.add_argument("--fsync", choices=("never", "always"), default=None,
                        help="daemon fsync policy (default: the daemon's default, 'never')")
    parser.add_argument("--ephemeral", action="store_true", help="run the daemon without a state dir")
    parser.add_argument("--keep-dir", action="store_true", help="keep the temporary directory (logs, state)")
    add_zenoh_config_argument(parser)
    args = parser.parse_args(argv)
    if args.n < args.blocks or args.blocks < 1:
        parser.error("--n must be >= --blocks >= 1")

    namespace = unique_namespace("rtt")
    workdir = Path(tempfile.mkdtemp(prefix="tma-perf-rtt-"))
    daemon = echo = session = client = querier = None
    try:
        daemon = start_daemon(None if args.ephemeral else workdir / "state", namespace, workdir / "daemon.log",
                              fsync=args.fsync, zenoh_config=args.zenoh_config)
        echo, echo_endpoint = start_echo_server(namespace, workdir / "echo.log", zenoh_config=args.zenoh_config)
        session = open_session(SessionOptions(connect=[daemon.endpoint, echo_endpoint], namespace=namespace,
                                              config_file=args.zenoh_config))
        client = TeacherClient("rtt", session=session, report_batch_size=1)
        client.open()
        client.wait_until_ready(20)
        client.create(teacher="random", space="stump_tracks", seed=0)

        # Sizes of the messages the teacher path carries (a seq/task id of the magnitude reached in the run).
        probe = client.sample_task()
        client.report_episode(probe, 0.0, length=0)
        last = args.warmup + args.n + 1
        request_bytes = len(SampleRequest(client.client_id, last, 1).encode())
        reply_bytes = len(SampleReply([WireTask(last, [float(v) for v in probe.params])]).encode())
        echo_bytes = max(request_bytes, reply_bytes)
        payload = bytes(echo_bytes)
        querier = session.declare_querier(Keys(ECHO_ROOT).teacher("rtt", "sample"), timeout=client.request_timeout)
        wait_for_route(querier, payload)

        clock = time.perf_counter_ns
        for _ in range(args.warmup):
            raw_call(querier, payload)
            task = client.sample_task()
            client.report_episode(task, 0.0, length=0)

        raw_ns: list[int] = []
        sample_ns: list[int] = []
        report_ns: list[int] = []
        cpu = {k: {"daemon": 0.0, "echo": 0.0, "client": 0.0, "calls": 0} for k in ("raw", "teacher")}
        block_p50: dict[str, list[float]] = {"raw": [], "sample": [], "report": []}
        sizes = [args.n // args.blocks + (1 if i < args.n % args.blocks else 0) for i in range(args.blocks)]

        def cpu_now() -> tuple[float, float, float]:
            return process_cpu_s(daemon.process.pid), process_cpu_s(echo.pid), time.process_time()

        def account(kind: str, before: tuple[float, float, float], calls: int) -> None:
            after = cpu_now()
            for name, b, a in zip(("daemon", "echo", "client"), before, after):
                cpu[kind][name] += a - b
            cpu[kind]["calls"] += calls

        def raw_block(m: int) -> None:
            before = cpu_now()
            out = []
            for _ in range(m):
                t0 = clock()
                raw_call(querier, payload)
                out.append(clock() - t0)
            account("raw", before, m)
            raw_ns.extend(out)
            block_p50["raw"].append(summarize_ns(out)["p50"])

        def teacher_block(m: int) -> None:
            before = cpu_now()
            tasks, out_s, out_r = [], [], []
            for _ in range(m):
                t0 = clock()
                task = client.sample_task()
                out_s.append(clock() - t0)
                tasks.append(task)
            for task in tasks:
                t0 = clock()
                client.report_episode(task, 0.0, length=0)
                out_r.append(clock() - t0)
            account("teacher", before, m)
            sample_ns.extend(out_s)
            report_ns.extend(out_r)
            block_p50["sample"].append(summarize_ns(out_s)["p50"])
            block_p50["report"].append(summarize_ns(out_r)["p50"])

        started = time.perf_counter()
        for i, m in enumerate(sizes):
            if i % 2 == 0:
                raw_block(m)
                teacher_block(m)
            else:
                teacher_block(m)
                raw_block(m)
        elapsed = time.perf_counter() - started

        stats = client.stats()
        expected = 1 + args.warmup + args.n
        if stats["episodes"] != expected or stats["pending"] != 0:
            raise RuntimeError(f"daemon counted {stats['episodes']} episodes ({stats['pending']} pending), "
                               f"expected {expected}")

        s, r, rep = summarize_ns(sample_ns), summarize_ns(raw_ns), summarize_ns(report_ns)

        def per_call(kind: str, who: str) -> float:
            return round(cpu[kind][who] / max(1, cpu[kind]["calls"]) * 1e6, 1)

        print(f"teacher daemon {daemon.endpoint}, echo server {echo_endpoint}, namespace {namespace}")
        print(f"payloads: SampleRequest {request_bytes} B, SampleReply {reply_bytes} B, "
              f"raw echo {echo_bytes} B each way")
        print(f"sample_task  : {s}")
        print(f"report (b=1) : {rep}")
        print(f"raw echo     : {r}")
        print(f"block p50s   : {block_p50}")
        print(f"CPU per teacher block call (one sample + one report), us: daemon {per_call('teacher', 'daemon')}, "
              f"client {per_call('teacher', 'client')}; per raw call: echo server {per_call('raw', 'echo')}, "
              f"client {per_call('raw', 'client')}")
        result = {
            "p50_us": s["p50"], "p99_us": s["p99"],
            "raw_p50_us": r["p50"], "raw_p99_us": r["p99"],
            "ratio": round(s["p50"] / r["p50"], 3),
            "n": args.n,
            "target_ratio": TARGET_RATIO, "target_p99_us": TARGET_P99_US,
            "report_p50_us": rep["p50"], "report_p99_us": rep["p99"],
            "report_ratio": round(rep["p50"] / r["p50"], 3),
            "meets_ratio": s["p50"] / r["p50"] <= TARGET_RATIO, "meets_p99": s["p99"] <= TARGET_P99_US,
            "sample_mean_us": s["mean"], "raw_mean_us": r["mean"], "report_mean_us": rep["mean"],
            "request_bytes": request_bytes, "reply_bytes": reply_bytes, "echo_bytes": echo_bytes,
            "warmup": args.warmup, "blocks": args.blocks, "elapsed_s": round(elapsed, 2),
            "daemon_cpu_us_per_sample_plus_report": per_call("teacher", "daemon"),
            "echo_cpu_us_per_call": per_call("raw", "echo"),
            "client_cpu_us_per_sample_plus_report": per_call("teacher", "client"),
            "client_cpu_us_per_raw_call": per_call("raw", "client"),
            "fsync": args.fsync or "never", "state_dir": not args.ephemeral,
        }
    finally:
        try:
            if querier is not None:
                querier.undeclare()
            if client is not None:
                client.close(flush=False)
            if session is not None:
                session.close()
        finally:
            stop_process(echo)
            stop_daemon(daemon)
            cleanup_workdir(workdir, args.keep_dir, failed=sys.exc_info()[0] is not None)
    emit(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
