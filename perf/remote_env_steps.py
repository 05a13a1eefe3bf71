"""Steps/s of a batch of envs served by one env worker over zenoh, against the same batch in-process.

Usage: python -m perf.remote_env_steps [--body classic_bipedal] [--num-envs 8] [--steps 3000] [--repeats 3]

The worker is a separate process (``tma env serve``) on a free loopback port in a unique namespace;
the learner side is ``protocol.RemoteVectorEnv``.  In-process means ``env_service.vector.EnvBatch``,
the very object the worker serves, stepped directly.  Both get the same seed, task and pre-drawn
random float32 actions, with NEXT_STEP autoreset.  A "step" is one env step: a batched call counts
``num_envs``.  Steps/s is the median of ``--repeats`` timed runs, remote and local interleaved.  Also
reported: the round-trip time of a batched step (p50/p90/p99, microseconds) and the median remote
reset time.  On two cores the worker and the learner each have one; the remote path pays the bus
round trip and msgpack on top of the same env work.  The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from perf._common import CHILD_THREAD_ENV, summarize_ns, unique_namespace


def _run_remote(remote, actions: np.ndarray, rtts: list[int]) -> float:
    start = time.perf_counter()
    for a in actions:
        t0 = time.perf_counter_ns()
        remote.step(a)
        rtts.append(time.perf_counter_ns() - t0)
    return len(actions) * actions.shape[1] / (time.perf_counter() - start)


def _run_local(batch, actions: np.ndarray) -> float:
    start = time.perf_counter()
    for a in actions:
        batch.step(a)
    return len(actions) * actions.shape[1] / (time.perf_counter() - start)


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--body", default="classic_bipedal")
    parser.add_argument("--num-envs", type=int, default=8)
    parser.add_argument("--steps", type=int, default=3000, help="timed batched steps per side (all repeats)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stump-height", type=float, default=1.0)
    parser.add_argument("--obstacle-spacing", type=float, default=3.0)
    parser.add_argument("--keep", action="store_true", help="keep the worker's log directory")
    args = parser.parse_args(argv)

    from env_service.launcher import WorkerProcess
    from env_service.vector import EnvBatch
    from protocol.remote_env import RemoteVectorEnv

    task = {"stump_height": args.stump_height, "obstacle_spacing": args.obstacle_spacing}
    n = args.num_envs
    local = EnvBatch("stump_tracks", args.body, n)
    act_dim = local.action_space.shape[0]
    actions = np.random.default_rng(args.seed).uniform(-1, 1, (args.steps + 200, n, act_dim)).astype(np.float32)
    workdir = Path(tempfile.mkdtemp(prefix="perf-remote-env-"))
    namespace = unique_namespace("remote-env")
    worker = WorkerProcess(body=args.body, num_envs=n, namespace=namespace, log_path=workdir / "worker.log",
                           env=dict(CHILD_THREAD_ENV))
    failed = True
    try:
        worker.start(timeout=60.0)
        with RemoteVectorEnv(worker.worker_id, connect=worker.endpoint, namespace=namespace) as remote:
            seeds = [args.seed + i for i in range(n)]
            resets = []
            for _ in range(5):
                t0 = time.perf_counter()
                remote.reset(seed=args.seed, options={"task": task})
                resets.append(time.perf_counter() - t0)
            local.reset(seeds, [task] * n)
            _run_remote(remote, actions[:200], [])  # warm-up: routes, caches
            _run_local(local, actions[:200])
            chunk = max(1, args.steps // args.repeats)
            remote_runs, local_runs, rtts = [], [], []
            for r in range(args.repeats):
                part = actions[200 + r * chunk:200 + (r + 1) * chunk]
                remote_runs.append(_run_remote(remote, part, rtts))
                local_runs.append(_run_local(local, part))
        failed = False
    finally:
        worker.terminate(timeout=15)
        worker.kill()
        local.close()
        if failed or args.keep:
            print(f"worker log kept in {workdir}", file=sys.stderr)
        else:
            shutil.rmtree(workdir, ignore_errors=True)
    remote_sps, local_sps = statistics.median(remote_runs), statistics.median(local_runs)
    result = {
        "body": args.body, "num_envs": n, "batched_steps": args.steps, "repeats": args.repeats, "task": task,
        "remote_steps_per_s": round(remote_sps, 1),
        "local_steps_per_s": round(local_sps, 1),
        "ratio": round(remote_sps / local_sps, 3),
        "step_rtt_us": summarize_ns(rtts),
        "remote_reset_ms": round(1000 * statistics.median(resets), 3),
        "python": platform.python_version(), "cpu_count": os.cpu_count(),
    }
    print(json.dumps(result), flush=True)
    return result


if __name__ == "__main__":
    main()
