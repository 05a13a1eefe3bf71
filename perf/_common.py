"""Helpers shared by the perf scripts: child environments, daemons, percentiles, CPU accounting."""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Any, Iterable, Sequence

from protocol.keys import Keys
from teacher_service.launcher import DaemonProcess, free_tcp_port

# Two cores: keep BLAS/OpenMP pools out of the way in every process we start.
CHILD_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

_CLK_TCK = os.sysconf("SC_CLK_TCK")
ECHO_ROOT = "perfecho"
WARM_UP_S = 3.0  # key root of perf._echo_server (same key layout as the teacher's)


def child_env() -> dict[str, str]:
    """This process's environment with single-threaded BLAS and the repository on the path."""
    env = {**os.environ, **CHILD_THREAD_ENV}
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def unique_namespace(prefix: str) -> str:
    return f"perf-{prefix}-{os.getpid()}-{uuid.uuid4().hex[:8]}"


def start_daemon(state_dir: Path | None, namespace: str, log_path: Path, fsync: str | None = None,
                 extra_args: Sequence[str] = (), zenoh_config: str | None = None) -> DaemonProcess:
    """A teacher daemon process on a free loopback port, in ``namespace``, ready to serve."""
    args = list(extra_args)
    if fsync is not None:
        args += ["--fsync", fsync]
    if zenoh_config is not None:
        args += ["--zenoh-config", zenoh_config]
    daemon = DaemonProcess(free_tcp_port(), state_dir, namespace=namespace, extra_args=args,
                           log_path=log_path, env=dict(CHILD_THREAD_ENV))
    daemon.start(timeout=60.0)
    # The daemon's fit worker imports scikit-learn for a second or two after "ready"; measure the
    # steady state, not that start-up burst on a 2-core machine.
    time.sleep(WARM_UP_S)
    return daemon


def stop_daemon(daemon: DaemonProcess | None) -> None:
    if daemon is None:
        return
    try:
        daemon.terminate(timeout=15.0)
    finally:
        daemon.kill()  # also closes its stdout pipe


def start_echo_server(namespace: str, log_path: Path, timeout: float = 30.0,
                      zenoh_config: str | None = None) -> tuple[subprocess.Popen, str]:
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    cmd = [sys.executable, "-m", "perf._echo_server", "--listen", endpoint, "--namespace", namespace,
           "--key", Keys(ECHO_ROOT).teacher_any("sample")]
    cmd += ["--zenoh-config", zenoh_config] if zenoh_config is not None else []
    with open(log_path, "ab") as log:
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, env=child_env())
    deadline = time.monotonic() + timeout
    assert proc.stdout is not None
    while True:
        line = proc.stdout.readline().decode(errors="replace")
        if "ready" in line:
            return proc, endpoint
        if proc.poll() is not None or time.monotonic() > deadline:
            stop_process(proc)
            raise RuntimeError(f"echo server did not become ready; see {log_path}")


def stop_process(proc: subprocess.Popen | None, timeout: float = 10.0) -> None:
    if proc is None:
        return
    try:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    finally:
        for stream in (proc.stdin, proc.stdout):
            if stream is not None:
                try:
                    stream.close()
                except OSError:
                    pass


def raw_call(querier, payload: bytes) -> bytes:
    for reply in querier.get(payload=payload):
        if reply.ok is not None:
            return reply.ok.payload.to_bytes()
        raise RuntimeError(f"echo server replied an error: {reply.err.payload.to_bytes()[:200]!r}")
    raise RuntimeError("echo server gave no reply")


def wait_for_route(querier, payload: bytes, timeout: float = 20.0) -> None:
    """Until the echo queryable is reachable (a get with no matching queryable returns nothing)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            if raw_call(querier, payload) == payload:
                return
        except RuntimeError:
            pass
        if time.monotonic() > deadline:
            raise RuntimeError("the echo server's queryable never became reachable")
        time.sleep(0.02)


def cleanup_workdir(path: Path, keep: bool, failed: bool) -> None:
    """Remove a run's temporary directory, unless asked to keep it or the run failed (its logs explain why)."""
    if keep or failed:
        print(f"{'run failed; ' if failed else ''}logs and state kept in {path}", file=sys.stderr)
        return
    shutil.rmtree(path, ignore_errors=True)


def percentile(sorted_values: Sequence[float], q: float) -> float:
    """Nearest-rank percentile (q in [0, 100]) of already sorted values."""
    if not sorted_values:
        return float("nan")
    rank = max(1, min(len(sorted_values), int(-(-q * len(sorted_values) // 100))))
    return float(sorted_values[rank - 1])


def summarize_ns(samples_ns: Iterable[int]) -> dict[str, float]:
    """p50 / p90 / p99 / max / mean in microseconds of nanosecond samples."""
    values = sorted(samples_ns)
    us = [v / 1000.0 for v in values]
    return {
        "p50": round(percentile(us, 50), 2),
        "p90": round(percentile(us, 90), 2),
        "p99": round(percentile(us, 99), 2),
        "max": round(us[-1], 2) if us else float("nan"),
        "mean": round(statistics.fmean(us), 2) if us else float("nan"),
    }


def process_cpu_s(pid: int) -> float:
    """User + system CPU seconds used so far by process ``pid`` (all its threads), from /proc."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _CLK_TCK  # utime, stime (fields 14, 15)
    except (OSError, IndexError, ValueError):
        return float("nan")


def filesystem_of(path: Path) -> str:
    """The filesystem type holding ``path`` (longest mount-point prefix in /proc/self/mounts)."""
    path = Path(path).resolve()
    best, kind = "", "unknown"
    try:
        with open("/proc/self/mounts") as f:
            for line in f:
                parts = line.split()
                if len(parts) >= 3:
                    mount = parts[1]
                    if (str(path) == mount or str(path).startswith(mount.rstrip("/") + "/")) and len(mount) > len(best):
                        best, kind = mount, parts[2]
    except OSError:
        pass
    return kind


def sleep_until_wall(t: float) -> None:
    while True:
        left = t - time.time()
        if left <= 0:
            return
        time.sleep(min(left, 0.05))


def emit(result: dict[str, Any]) -> None:
    """The single machine-readable line every perf script ends with."""
    sys.stdout.flush()
    print(json.dumps(result, sort_keys=False), flush=True)


class WorkerProcess:
    """The parent's handle on one client process of a perf script: ``python -m MODULE --worker
    CONFIG_JSON``, spoken to by JSON lines (its stdout) and text lines (its stdin)."""

    def __init__(self, module: str, config: dict[str, Any], log_path: Path, name: str = "client process"):
        self.config = config
        self.log_path = log_path
        self.name = name
        with open(log_path, "ab") as log:
            self.proc = subprocess.Popen([sys.executable, "-m", module, "--worker", json.dumps(config)],
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log,
                                         env=child_env(), text=True, bufsize=1)

    def read(self) -> dict[str, Any]:
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"{self.name} exited (code {self.proc.poll()}); see {self.log_path}")
        return json.loads(line)

    def send(self, text: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(text + "\n")
        self.proc.stdin.flush()

    def stop(self, timeout: float = 10.0, exit_line: str | None = None) -> None:
        """Wait for the process to end (after sending ``exit_line``, if given), then terminate or
        kill it; closes its pipes."""
        try:
            if self.proc.poll() is None:
                if exit_line is not None:
                    try:
                        self.send(exit_line)
                    except (OSError, ValueError):
                        pass
                try:
                    self.proc.wait(timeout)
                except subprocess.TimeoutExpired:
                    self.proc.terminate()
                    try:
                        self.proc.wait(5)
                    except subprocess.TimeoutExpired:
                        self.proc.kill()
                        self.proc.wait()
        finally:
            for stream in (self.proc.stdin, self.proc.stdout):
                if stream is not None:
                    try:
                        stream.close()
                    except OSError:
                        pass
