"""``tma demo --synthetic``: a teacher daemon and synthetic students as separate processes (seconds).

It starts a daemon on loopback (its own port and namespace), creates one curriculum per teacher
(ADR and Random by default, on the Stump Tracks task space), runs one synthetic-student process per
curriculum concurrently, shows their progress, and writes ``runs/demo-<time>/summary.json`` with
% mastered per teacher (plus the daemon's state directory and log beside it).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from protocol import TeacherClient
from teacher_service.launcher import DaemonProcess, free_tcp_port

DEFAULT_TEACHERS = ("adr", "random")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--teachers", nargs="+", default=list(DEFAULT_TEACHERS))
    parser.add_argument("--episodes", type=int, default=4000, help="episodes per teacher")
    parser.add_argument("--expert-knowledge", default="high", choices=("none", "low", "high"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--runs-dir", default="runs")
    parser.add_argument("--no-progress", action="store_true")


def run(teachers: list[str], episodes: int, expert_knowledge: str, seed: int, runs_dir: str,
        progress: bool = True) -> dict[str, Any]:
    run_dir = Path(runs_dir) / f"demo-{time.strftime('%Y%m%d-%H%M%S')}"
    run_dir.mkdir(parents=True, exist_ok=False)
    namespace = f"tma-demo-{run_dir.name}"
    port = free_tcp_port()
    started = time.perf_counter()
    with DaemonProcess(port, run_dir / "state", namespace=namespace, log_path=run_dir / "daemon.log") as daemon:
        with TeacherClient("demo-control", connect=daemon.endpoint, namespace=namespace) as control:
            control.wait_until_ready(30)
        for name in teachers:
            with TeacherClient(f"demo-{name}", connect=daemon.endpoint, namespace=namespace) as client:
                client.create(name, "stump_tracks", expert_knowledge, seed=seed)
        workers = {
            name: subprocess.Popen(
                [sys.executable, "-m", "student_service.synthetic_worker", "--connect", daemon.endpoint,
                 "--namespace", namespace, "--curriculum", f"demo-{name}", "--episodes", str(episodes),
                 "--seed", str(seed), "--out", str(run_dir / f"{name}.json")],
                stderr=open(run_dir / f"student-{name}.log", "wb"))
            for name in teachers
        }
        _show_progress(daemon, namespace, teachers, episodes, workers, progress)
        failed = {name: w.wait() for name, w in workers.items() if w.wait() != 0}
        if failed:
            raise RuntimeError(f"student processes failed: {failed}; see {run_dir}/student-*.log")
    results = {name: json.loads((run_dir / f"{name}.json").read_text()) for name in teachers}
    summary = {
        "task_space": "stump_tracks", "expert_knowledge": expert_knowledge, "episodes_per_teacher": episodes,
        "seed": seed, "seconds": round(time.perf_counter() - started, 2),
        "percent_mastered": {name: r["percent_mastered"] for name, r in results.items()},
        "curves": {name: r["curve"] for name, r in results.items()},
        "run_dir": str(run_dir),
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _show_progress(daemon: DaemonProcess, namespace: str, teachers: list[str], episodes: int,
                   workers: dict[str, subprocess.Popen], progress: bool) -> None:
    from tqdm import tqdm

    clients = {name: TeacherClient(f"demo-{name}", connect=daemon.endpoint, namespace=namespace).open()
               for name in teachers}
    bars = {name: tqdm(total=episodes, desc=f"{name:>8}", unit="ep", position=i, disable=not progress,
                       leave=True, dynamic_ncols=True) for i, name in enumerate(teachers)}
    try:
        while True:
            done = all(w.poll() is not None for w in workers.values())
            for name, client in clients.items():
                stats = client.stats()
                bar = bars[name]
                bar.update(stats["episodes"] - bar.n)
                rate = stats["recent_success_rate"]
                bar.set_postfix_str(f"recent success {rate:.0%}" if rate is not None else "")
            if done:
                break
            time.sleep(0.25)
    finally:
        for bar in bars.values():
            bar.close()
        for client in clients.values():
            client.close()


def run_from_args(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        print("tma demo: --episodes must be >= 1", file=sys.stderr)
        return 2
    summary = run(args.teachers, args.episodes, args.expert_knowledge, args.seed, args.runs_dir,
                  progress=not args.no_progress)
    print(f"\n% of the 100 test tasks mastered after {summary['episodes_per_teacher']} episodes "
          f"({summary['expert_knowledge']} expert knowledge, seed {summary['seed']}):")
    for name, value in summary["percent_mastered"].items():
        print(f"  {name:>8}: {value:5.1f}%")
    print(f"summary: {summary['run_dir']}/summary.json ({summary['seconds']} s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmark.demo_synthetic", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
