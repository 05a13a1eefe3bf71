"""Encode and decode cost of the hot protocol messages, in microseconds per message.

Usage: python -m perf.codec [--repeats 9] [--min-time 0.02] [--messages sample_request,...]

Each hot message is built with a realistic payload: a teacher sample request and its reply (one
task of Stump Tracks' two parameters, and a batch of 256 as ``perf.teacher_throughput``'s batched
mode asks), a report request (one report, and 256) and its reply, the per-step records of one
200-step episode (the first carrying a 24-value observation), and an env step request and reply
for 8 Stump Tracks envs (float32 actions 8 x 4, observations 8 x 24, float64 rewards, flags, and
the env's per-step infos).  Per message:

* ``encode_us``: the protocol's ``encode()``, message object to bytes;
* ``decode_us``: the protocol's ``decode()``, bytes to a validated message object (every check the
  receiver makes, numpy arrays rebuilt from their bytes);
* ``msgpack_pack_us`` / ``msgpack_unpack_us``: msgpack-python packing the same map and unpacking the
  same bytes with no validation at all, the floor that any validating codec sits on.

Everything runs in this one process.  A timing is the mean of a loop long enough to last
``--min-time`` seconds; the repeats go round every message and operation in turn, so machine
noise hits all of them alike, and each figure is the median over ``--repeats``.  ``backend`` says
which codec ``protocol.messages`` is built on.  The last line is one JSON object.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from typing import Any, Callable

import msgpack
import numpy as np

import protocol.messages
from protocol.env_messages import EnvStepReply, EnvStepRequest
from protocol.messages import (EpisodeReport, ReportReply, ReportRequest, SampleReply, SampleRequest, StepBatch,
                               StepRecord, WireTask)

from ._common import emit

NUM_ENVS, OBS_DIM, ACTION_DIM, EPISODE_STEPS, BATCH = 8, 24, 4, 200, 256


def hot_messages() -> dict[str, Any]:
    """The measured messages, by name (deterministic contents)."""
    rng = np.random.default_rng(0)
    seq = 123_456  # ids and sequence numbers of the magnitude a long run reaches

    def task(i: int) -> WireTask:
        return WireTask(seq + i, [float(v) for v in rng.uniform(0.0, 3.0, size=2)])

    def report(i: int) -> EpisodeReport:
        return EpisodeReport(seq + i, float(rng.normal(100.0, 80.0)), None, int(rng.integers(50, 2000)))

    obs = rng.normal(size=(NUM_ENVS, OBS_DIM)).astype(np.float32)
    records = [StepRecord(seq, float(rng.normal()), k == EPISODE_STEPS - 1,
                          [float(v) for v in obs[0]] if k == 0 else None) for k in range(EPISODE_STEPS)]
    infos = [{"return": float(rng.normal(50.0, 10.0)), "success": False, "x": float(rng.uniform(4.0, 80.0)),
              "steps": int(rng.integers(0, 2000)), "task": {"stump_height": 1.0, "obstacle_spacing": 3.0}}
             for _ in range(NUM_ENVS)]
    return {
        "sample_request": SampleRequest("student-0", seq, 1),
        "sample_reply": SampleReply([task(0)]),
        "sample_reply_256": SampleReply([task(i) for i in range(BATCH)]),
        "report_request": ReportRequest("student-0", seq, [report(0)]),
        "report_request_256": ReportRequest("student-0", seq, [report(i) for i in range(BATCH)]),
        "report_reply": ReportReply(seq, 1, False),
        "step_batch_200": StepBatch("student-0", seq, records),
        "env_step_request": EnvStepRequest("student-0", seq,
                                           rng.uniform(-1.0, 1.0, size=(NUM_ENVS, ACTION_DIM)).astype(np.float32)),
        "env_step_reply": EnvStepReply(obs, rng.normal(size=NUM_ENVS), [False] * NUM_ENVS, [False] * NUM_ENVS, infos),
    }


def backend() -> str:
    """The codec ``protocol.messages`` is built on: msgspec if it uses it, else msgpack-python alone."""
    msgspec = getattr(protocol.messages, "msgspec", None)
    if msgspec is not None:
        return f"msgspec {msgspec.__version__}"
    return f"msgpack {'.'.join(map(str, msgpack.version))} + hand-written checks"


def per_call_us(fn: Callable[[], Any], min_time: float) -> float:
    """Mean microseconds of ``fn()`` over a loop that lasts at least ``min_time`` seconds."""
    clock = time.perf_counter
    loops = 1
    while True:
        start = clock()
        for _ in range(loops):
            fn()
        elapsed = clock() - start
        if elapsed >= min_time:
            return elapsed / loops * 1e6
        loops = max(loops * 2, int(loops * min_time / max(elapsed, 1e-9) * 1.2))


def operations(message: Any) -> dict[str, Callable[[], Any]]:
    payload = message.encode()
    plain_map = msgpack.unpackb(payload, raw=False)
    decode = type(message).decode
    return {
        "encode_us": message.encode,
        "decode_us": lambda: decode(payload),
        "msgpack_pack_us": lambda: msgpack.packb(plain_map, use_bin_type=True),
        "msgpack_unpack_us": lambda: msgpack.unpackb(payload, raw=False),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=9, help="timings of each figure; the median is kept")
    parser.add_argument("--min-time", type=float, default=0.02, help="seconds each timing lasts at least")
    parser.add_argument("--messages", default=None, help="comma-separated subset of the message names")
    args = parser.parse_args(argv)
    messages = hot_messages()
    if args.messages:
        unknown = set(args.messages.split(",")) - set(messages)
        if unknown:
            parser.error(f"unknown message(s) {sorted(unknown)}; known: {', '.join(messages)}")
        messages = {k: v for k, v in messages.items() if k in args.messages.split(",")}

    ops = {name: operations(m) for name, m in messages.items()}
    for name, m in messages.items():  # a decode that does not give the message back measures nothing
        again = type(m).decode(m.encode())
        if again.encode() != m.encode():
            raise RuntimeError(f"{name} does not survive a round trip")
    samples: dict[str, dict[str, list[float]]] = {n: {op: [] for op in o} for n, o in ops.items()}
    for _ in range(args.repeats):
        for name, named_ops in ops.items():
            for op, fn in named_ops.items():
                samples[name][op].append(per_call_us(fn, args.min_time))

    figures: dict[str, dict[str, Any]] = {}
    print(f"codec: {backend()}; median of {args.repeats} timings, microseconds per message")
    print(f"{'message':20s} {'bytes':>7s} {'encode':>9s} {'decode':>9s} {'pack':>9s} {'unpack':>9s}")
    for name, m in messages.items():
        row: dict[str, Any] = {"bytes": len(m.encode())}
        row.update({op: round(statistics.median(v), 3) for op, v in samples[name].items()})
        figures[name] = row
        print(f"{name:20s} {row['bytes']:7d} {row['encode_us']:9.2f} {row['decode_us']:9.2f} "
              f"{row['msgpack_pack_us']:9.2f} {row['msgpack_unpack_us']:9.2f}")
    emit({"backend": backend(), "repeats": args.repeats, "min_time_s": args.min_time,
          "python": platform.python_version(), "numpy": np.__version__, "messages": figures})
    return 0


if __name__ == "__main__":
    sys.exit(main())
