"""``make demo`` / ``tma demo``: a real, short training run with every part in its own process.

On loopback, in its own namespace, it starts

* a teacher daemon (``tma teacher serve``) holding one curriculum (ALP-GMM, high expert knowledge,
  on the Stump Tracks task space by default),
* an env worker (``tma env serve``) with one classic-bipedal Stump Tracks env,
* a SAC student (``tma student train``) that asks the daemon for a task at every reset, runs its
  episodes in the env worker, reports each one, evaluates on test tasks and records the teacher's
  curriculum samples,

then writes a report (``tma bench report``: learning curve, % mastered, curriculum samples over the
task space, Markdown + HTML) into ``runs/demo-<time>/report``. The default budget (25,000 steps, the
paper's SAC hyperparameters, the first 10,000 steps random) takes about 3 minutes on 2 cores: long
enough for the walker to go from falling within a hundred steps to staying up for whole episodes,
far too short to walk or master tasks (the paper trains 20M steps). ``--synthetic`` runs the older
demo instead: the daemon with synthetic students, ADR against Random (:mod:`benchmark.demo_synthetic`).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from env_service.launcher import WorkerProcess
from protocol import TeacherClient
from teacher_service.launcher import DaemonProcess, free_tcp_port

from . import demo_synthetic

CURRICULUM = "demo"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--synthetic", action="store_true",
                        help="the synthetic-student demo (ADR vs Random, seconds) instead of SAC")
    parser.add_argument("--teacher", default="alp_gmm", help="SAC demo: the teacher (default alp_gmm)")
    parser.add_argument("--steps", type=int, default=25_000, help="SAC demo: env steps (default 25000)")
    parser.add_argument("--eval-every", type=int, default=12_500, help="SAC demo: steps between evaluations")
    parser.add_argument("--eval-tasks", type=int, default=10, help="SAC demo: evenly spaced test tasks per evaluation")
    parser.add_argument("--monitor-every", type=int, default=5_000, help="SAC demo: steps between curriculum samples")
    parser.add_argument("--hp", action="append", default=[], metavar="NAME=VALUE",
                        help="SAC demo: student hyperparameter override (repeatable)")
    parser.add_argument("--teachers", nargs="+", default=list(demo_synthetic.DEFAULT_TEACHERS),
                        help="synthetic demo: the teachers")
    parser.add_argument("--episodes", type=int, default=4000, help="synthetic demo: episodes per teacher")
    parser.add_argument("--expert-knowledge", default="high", choices=("none", "low", "high"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-episode-steps", type=int, default=None,
                        help="SAC demo: shorter episodes (default: the env's 2000)")
    parser.add_argument("--runs-dir", default="runs")
    parser.add_argument("--no-progress", action="store_true")


def run(teacher: str, steps: int, expert_knowledge: str, seed: int, runs_dir: str, *, eval_every: int,
        eval_tasks: int, monitor_every: int, student_hp: list[str] = (), progress: bool = True,
        max_episode_steps: int | None = None) -> dict[str, Any]:
    run_dir = Path(runs_dir) / f"demo-{time.strftime('%Y%m%d-%H%M%S')}"
    run_dir.mkdir(parents=True, exist_ok=False)
    namespace = f"tma-demo-{run_dir.name}"
    student_dir = run_dir / "student"
    started = time.perf_counter()
    # monitor messages every 0.5 s: the student's curriculum records fill within seconds
    with DaemonProcess(free_tcp_port(), run_dir / "state", namespace=namespace, log_path=run_dir / "daemon.log",
                       extra_args=["--monitor-interval", "0.5"]) as daemon, \
            WorkerProcess(namespace=namespace, log_path=run_dir / "env-worker.log") as worker:
        with TeacherClient("demo-control", connect=daemon.endpoint, namespace=namespace) as control:
            control.wait_until_ready(30)
        cmd = [sys.executable, "-m", "tma", "student", "train", "--teacher-curriculum", CURRICULUM,
               "--create", teacher, "--ek", expert_knowledge, "--connect", daemon.endpoint, "--namespace", namespace,
               "--env-worker", worker.worker_id, "--env-connect", worker.endpoint, "--algo", "sac",
               "--steps", str(steps), "--seed", str(seed), "--eval-every", str(eval_every),
               "--eval-tasks", str(eval_tasks), "--monitor-every", str(monitor_every), "--checkpoint-every", "0",
               "--threads", "1", "--run-dir", str(student_dir)]
        for item in student_hp:
            cmd += ["--hp", item]
        if max_episode_steps:
            cmd += ["--max-episode-steps", str(max_episode_steps)]
        if not progress:
            cmd.append("--no-progress")
        with open(run_dir / "student.log", "wb") as student_log:
            # the progress bar goes to the terminal (stderr); the summary line to student.log
            student = subprocess.run(cmd, stdout=student_log, stderr=None if progress else student_log)
        if student.returncode != 0:
            raise RuntimeError(f"the student process failed (exit {student.returncode}); see {run_dir}/student.log")
        with TeacherClient(CURRICULUM, connect=daemon.endpoint, namespace=namespace) as control:
            teacher_stats = control.stats()
    train_summary = json.loads((student_dir / "summary.json").read_text())
    report_dir = _write_report(student_dir, run_dir / "report")
    summary = {
        "teacher": teacher, "expert_knowledge": expert_knowledge, "steps": train_summary["steps"],
        "episodes": train_summary["episodes"], "seed": seed, "seconds": round(time.perf_counter() - started, 2),
        "steps_per_s": train_summary["steps_per_s"], "percent_mastered": train_summary["percent_mastered"],
        "curve": train_summary["curve"], "mean_recent_return": train_summary["mean_recent_return"],
        "episodes_seen_by_teacher": teacher_stats["episodes"], "run_dir": str(run_dir), "report": str(report_dir),
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _write_report(student_dir: Path, out: Path) -> Path:
    from .report.build import ReportOptions, build_report
    build_report([student_dir], ReportOptions(out=out))
    return out


def run_from_args(args: argparse.Namespace) -> int:
    if args.synthetic:
        return demo_synthetic.run_from_args(args)
    if args.steps < 1:
        print("tma demo: --steps must be >= 1", file=sys.stderr)
        return 2
    summary = run(args.teacher, args.steps, args.expert_knowledge, args.seed, args.runs_dir,
                  eval_every=args.eval_every, eval_tasks=args.eval_tasks, monitor_every=args.monitor_every,
                  student_hp=args.hp, progress=not args.no_progress, max_episode_steps=args.max_episode_steps)
    print(f"\nSAC on Stump Tracks taught by {summary['teacher']} ({summary['expert_knowledge']} expert knowledge, "
          f"seed {summary['seed']}): {summary['steps']} steps, {summary['episodes']} episodes, "
          f"{summary['steps_per_s']} steps/s")
    recent = summary["mean_recent_return"]
    print("  mean return of the last 20 episodes: "
          + ("no episode has ended yet" if recent is None else f"{recent:.1f}"))
    print("  % of the evaluation tasks mastered: "
          + ", ".join(f"{pct:.0f}% at {step}" for step, pct in summary["curve"]))
    print(f"report: {summary['report']}/report.html ({summary['seconds']} s in all)")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmark.demo", description=__doc__.split("\n\n")[0])
    add_arguments(parser)
    return run_from_args(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
