"""A synthetic-student process: trains a :class:`SyntheticStudent` against a remote teacher.

    python -m student_service.synthetic_worker --connect tcp/127.0.0.1:7447 --curriculum demo-adr \\
        --episodes 4000 --out runs/x/adr.json

It asks the daemon for tasks, "trains" on them, reports each episode, and records the student's
% mastered on the 10x10 test grid every ``--eval-every`` episodes.  Progress goes to stderr as one
JSON line per evaluation; the result file is written at the end (atomically).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from protocol import TeacherClient, TeacherError
from protocol.files import write_atomically
from protocol.session import DEFAULT_ENDPOINT

from .synthetic import SyntheticStudent, grid_test_set
from .synthetic_stump_tracks import STUMP_HIGH, STUMP_LOW, stump_tracks_student


def train(teacher: Any, student: SyntheticStudent, episodes: int, eval_every: int,
          progress: bool = False) -> dict[str, Any]:
    """Run ``episodes`` episodes with any teacher that has sample_task/report_episode (remote or local)."""
    test_set = grid_test_set(STUMP_LOW, STUMP_HIGH)
    curve = [(0, student.percent_mastered(test_set))]
    returns = []
    for episode in range(1, episodes + 1):
        task = teacher.sample_task()
        result = student.episode(task.params)
        teacher.report_episode(task, result.episodic_return, success=result.success, length=result.length)
        returns.append(result.episodic_return)
        if episode % eval_every == 0 or episode == episodes:
            curve.append((episode, student.percent_mastered(test_set)))
            if progress:
                print(json.dumps({"episode": episode, "mastered": curve[-1][1]}), file=sys.stderr, flush=True)
    teacher.flush()
    return {"episodes": episodes, "percent_mastered": curve[-1][1], "curve": curve,
            "mean_return": float(np.mean(returns)) if returns else None}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--connect", default=DEFAULT_ENDPOINT)
    parser.add_argument("--namespace", default=None)
    parser.add_argument("--curriculum", required=True)
    parser.add_argument("--episodes", type=int, default=4000)
    parser.add_argument("--eval-every", type=int, default=250)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--report-batch", type=int, default=1)
    parser.add_argument("--ready-timeout", type=float, default=30.0)
    parser.add_argument("--out", default=None, help="write the result JSON here")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.eval_every < 1:
        parser.error("--episodes and --eval-every must be >= 1")
    student = stump_tracks_student(args.seed)
    started = time.perf_counter()
    try:
        with TeacherClient(args.curriculum, connect=args.connect, namespace=args.namespace,
                           report_batch_size=args.report_batch) as teacher:
            teacher.wait_until_ready(args.ready_timeout)
            teacher.attach()
            result = train(teacher, student, args.episodes, args.eval_every, progress=True)
    except TeacherError as exc:
        print(f"synthetic_worker: {exc}", file=sys.stderr)
        return 1
    result.update(curriculum=args.curriculum, seed=args.seed, seconds=time.perf_counter() - started)
    if args.out:
        write_atomically(args.out, json.dumps(result, indent=2))
    else:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
