"""``tma student train``: a SAC or PPO student trained on the tasks of a teacher.

    tma student train --teacher-curriculum demo --connect tcp/127.0.0.1:7447 [--namespace NS] \\
        --env stump_tracks --body classic_bipedal --algo sac --steps 1000000 --seed 0 \\
        --eval-every 500000 --reset-every 0 --run-dir runs/sac-demo
    tma student train --teacher local:alp_gmm --ek low ...        # in-process teacher, no daemon

``--teacher local:NAME`` needs an in-process teacher factory, which the caller injects
(``add_parser(sub, local_teacher=...)``; ``tma`` passes one that builds ``teacher_service``'s
``LocalTeacher``): this package never imports teacher_service.

``--env-worker ID`` trains in the env of an env worker (``tma env serve``, one env) instead of an
in-process one; evaluation always runs in-process. With ``--create TEACHER`` the remote curriculum
is created when absent (``--ek``, ``--teacher-seed``, ``--teacher-hp``, ``--space``, ``--rugged-seed``). ``--resume`` continues the
run in ``--run-dir`` from its checkpoint; SIGINT and SIGTERM stop after the current step with a
checkpoint. Torch is imported only when a command runs.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import uuid
from pathlib import Path
from typing import Any, Protocol

from protocol.name_value import parse_name_values
from protocol.session import DEFAULT_ENDPOINT, SessionOptions, add_zenoh_config_argument

ENVS = ("stump_tracks", "parkour")
# The test set a student is evaluated on when --test-set is not given: Stump Tracks has one; in
# Parkour it follows the body's kind, as in the paper (walkers, climbers and swimmers each have theirs).
PARKOUR_TEST_SETS = {"walker": "parkour_walking", "climber": "parkour_climbing", "swimmer": "parkour_swimming",
                     "amphibian": "parkour_walking"}


class LocalTeacherFactory(Protocol):
    """Builds an in-process teacher (the methods of ``protocol.TeacherClient``) for ``--teacher local:NAME``;
    raises a ``protocol.TeacherError`` for an unknown teacher or space, or bad hyperparameters."""

    def __call__(self, teacher: str, space: str, expert_knowledge: str, *, hyperparameters: dict[str, Any],
                 seed: int, rugged_seed: int | None, client_id: str) -> Any: ...


def add_parser(sub: argparse._SubParsersAction, local_teacher: LocalTeacherFactory | None = None) -> None:
    """Add ``student train``; ``local_teacher`` builds the teacher of ``--teacher local:NAME``."""
    student = sub.add_parser("student", help="DRL students (SAC, PPO) trained by a teacher")
    ssub = student.add_subparsers(dest="student_cmd", required=True)
    tr = ssub.add_parser("train", help="train a student on the tasks of a teacher")
    who = tr.add_mutually_exclusive_group(required=True)
    who.add_argument("--teacher-curriculum", metavar="NAME", help="curriculum on a teacher daemon")
    who.add_argument("--teacher", metavar="local:NAME", help="an in-process teacher, e.g. local:alp_gmm")
    tr.add_argument("--connect", action="append", default=None, help=f"daemon endpoint (default {DEFAULT_ENDPOINT})")
    tr.add_argument("--namespace", default=None)
    add_zenoh_config_argument(tr)
    tr.add_argument("--create", metavar="TEACHER", default=None,
                    help="create the remote curriculum with this teacher when it does not exist")
    tr.add_argument("--ek", default="low", choices=("none", "low", "high"), help="expert knowledge (created teachers)")
    tr.add_argument("--teacher-seed", type=int, default=None, help="seed of a created teacher (default: --seed)")
    tr.add_argument("--space", default=None,
                    help="task space of a created or local teacher (default: the env's, e.g. stump_tracks; "
                         "tma teacher spaces lists them)")
    tr.add_argument("--rugged-seed", type=int, default=None,
                    help="created or local teacher: the rugged difficulty landscape with this shuffle seed")
    tr.add_argument("--teacher-hp", action="append", default=[], metavar="NAME=VALUE")
    tr.add_argument("--env", default="stump_tracks", choices=ENVS)
    tr.add_argument("--env-worker", metavar="ID", default=None,
                    help="train in the env of this env worker (tma env serve --num-envs 1); evaluation stays local")
    tr.add_argument("--env-connect", action="append", default=None,
                    help="env worker endpoint (default tcp/127.0.0.1:7448; --namespace applies)")
    tr.add_argument("--body", default="classic_bipedal")
    tr.add_argument("--test-set", default=None,
                    help="evaluation test set (default: the env's; Parkour: parkour_walking, parkour_climbing or "
                         "parkour_swimming by the body's kind)")
    tr.add_argument("--max-episode-steps", type=int, default=None, help="shorter episodes (default: the env's 2000)")
    tr.add_argument("--algo", default="sac", choices=("sac", "ppo"))
    tr.add_argument("--hp", action="append", default=[], metavar="NAME=VALUE",
                    help="student hyperparameter override, e.g. random_steps=1000 (repeatable)")
    tr.add_argument("--steps", type=int, required=True)
    tr.add_argument("--seed", type=int, default=0)
    tr.add_argument("--eval-every", type=int, default=500_000, help="env steps between evaluations (0: never)")
    tr.add_argument("--eval-tasks", type=int, default=None, help="evaluate on k evenly spaced test tasks (default all)")
    tr.add_argument("--no-final-eval", action="store_true")
    tr.add_argument("--reset-every", type=int, default=0, help="forgetting student: re-initialise every R steps")
    tr.add_argument("--monitor-every", type=int, default=250_000, help="steps between curriculum samples (0: never)")
    tr.add_argument("--monitor-samples", type=int, default=100)
    tr.add_argument("--checkpoint-every", type=int, default=100_000)
    tr.add_argument("--run-dir", required=True)
    tr.add_argument("--resume", action="store_true", help="continue from the run dir's checkpoint")
    tr.add_argument("--device", default="auto", help="auto (CUDA when available), cpu, cuda, cuda:1, ...")
    tr.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    tr.add_argument("--no-progress", action="store_true")
    tr.add_argument("--run-info", metavar="JSON", default=None,
                    help="a JSON object stored in the run's config.json (tma bench run puts the experiment there)")
    tr.add_argument("--tensorboard", metavar="DIR", default=None,
                    help="also write TensorBoard scalars to DIR (needs pip install '.[tensorboard]')")
    tr.set_defaults(func=cmd_train, local_teacher=local_teacher)


def _parse_pairs(items: list[str], what: str) -> dict[str, Any]:
    try:
        return parse_name_values(items, what)
    except ValueError as exc:
        raise SystemExit(f"tma student train: {exc}") from None


def make_env_factory(env: str, body: str, max_episode_steps: int | None):
    import gymnasium

    import env_service

    env_id = {"stump_tracks": env_service.ENV_ID, "parkour": env_service.PARKOUR_ENV_ID}[env]
    kwargs: dict[str, Any] = {"body": body, "disable_env_checker": True}
    if max_episode_steps:
        kwargs["max_episode_steps"] = max_episode_steps
    return lambda: gymnasium.make(env_id, **kwargs)


def _remote_env(args: argparse.Namespace):
    import gymnasium

    from protocol.remote_env import DEFAULT_ENV_ENDPOINT, RemoteEnv

    options = _session_options(args, args.env_connect, DEFAULT_ENV_ENDPOINT)
    env = RemoteEnv(args.env_worker, session_options=options, ready_timeout=30.0)
    if args.max_episode_steps:
        return gymnasium.wrappers.TimeLimit(env, args.max_episode_steps)
    return env


def _session_options(args: argparse.Namespace, connect: list[str] | None, default: str) -> SessionOptions:
    """The session of the teacher client or of the remote env (ValueError: bad namespace or zenoh config)."""
    return SessionOptions(connect=connect or (), default_connect=[default], namespace=args.namespace,
                          config_file=args.zenoh_config)


def _env_failure(exc: Exception) -> str:
    from protocol import EnvWorkerDied
    return "is gone (killed, crashed or stopped)" if isinstance(exc, EnvWorkerDied) else "stopped answering"


def default_test_set(env: str, body: str) -> str:
    """The test set of ``env`` for ``body`` (ValueError for an unknown body)."""
    if env != "parkour":
        return env
    from env_service.bodies import get_body

    return PARKOUR_TEST_SETS[get_body(body).kind]


def _test_tasks(args: argparse.Namespace) -> list[dict[str, float]]:
    from env_service.test_sets import load_test_set
    return load_test_set(args.test_set or default_test_set(args.env, args.body))


def _build_teacher(args: argparse.Namespace, resumes: int):
    if args.teacher is not None:
        kind, _, name = args.teacher.partition(":")
        if kind != "local" or not name:
            raise SystemExit("tma student train: --teacher expects local:<teacher name>")
        make_local = getattr(args, "local_teacher", None)
        if make_local is None:
            raise SystemExit("tma student train: --teacher local:NAME needs an in-process teacher; "
                             "run it as 'tma student train'")
        return make_local(name, args.space or args.env, args.ek,
                          hyperparameters=_parse_pairs(args.teacher_hp, "--teacher-hp"),
                          seed=args.seed if args.teacher_seed is None else args.teacher_seed,
                          rugged_seed=args.rugged_seed, client_id=f"local-r{resumes}")
    from protocol import TeacherClient
    options = _session_options(args, args.connect, DEFAULT_ENDPOINT)
    client = TeacherClient(args.teacher_curriculum, session_options=options,
                           client_id=f"student-{args.seed}-{uuid.uuid4().hex[:8]}")
    client.open()
    try:
        client.wait_until_ready(30)
        if args.create:
            client.create(args.create, args.space or args.env, args.ek,
                          hyperparameters=_parse_pairs(args.teacher_hp, "--teacher-hp"),
                          seed=args.seed if args.teacher_seed is None else args.teacher_seed,
                          rugged_seed=args.rugged_seed)
        else:
            client.attach()
    except BaseException:
        client.close(flush=False)
        raise
    return client


def cmd_train(args: argparse.Namespace) -> int:
    run_dir = Path(args.run_dir)
    if (run_dir / "checkpoint.pt").exists() and not args.resume:
        print(f"tma student train: {run_dir} holds a checkpoint: add --resume, or use another --run-dir",
              file=sys.stderr)
        return 2

    extra_info: dict[str, Any] = {}
    if args.run_info is not None:
        try:
            extra_info = json.loads(args.run_info)
        except json.JSONDecodeError:
            extra_info = None  # type: ignore[assignment]
        if not isinstance(extra_info, dict):
            print(f"tma student train: --run-info must be a JSON object, got {args.run_info!r}", file=sys.stderr)
            return 2
    if args.tensorboard:
        import importlib.util

        from .tensorboard import INSTALL_HINT
        if importlib.util.find_spec("tensorboard") is None:
            print(f"tma student train: {INSTALL_HINT}", file=sys.stderr)
            return 2

    try:
        test_tasks = _test_tasks(args)
        _session_options(args, args.connect, DEFAULT_ENDPOINT)  # fail here, not after torch loads
    except ValueError as e:  # unknown body or test set, bad namespace or zenoh config
        print(f"tma student train: {e}", file=sys.stderr)
        return 2

    import torch

    from .train import CHECKPOINT, Trainer, TrainConfig, make_student

    if args.threads:
        torch.set_num_threads(args.threads)
    resumes = 0
    if args.resume and (run_dir / CHECKPOINT).exists():
        resumes = int(torch.load(run_dir / CHECKPOINT, map_location="cpu", weights_only=False)["loop"]["resumes"]) + 1
    make_eval_env = make_env_factory(args.env, args.body, args.max_episode_steps)
    train_env = _remote_env(args) if args.env_worker else make_eval_env()
    if args.env_worker:
        probe = make_eval_env()
        local_shapes = (probe.observation_space.shape, probe.action_space.shape)
        probe.close()
        if local_shapes != (train_env.observation_space.shape, train_env.action_space.shape):
            train_env.close()
            print(f"tma student train: env worker {args.env_worker!r} serves another body than --body {args.body} "
                  "(observation/action sizes differ from the evaluation envs)", file=sys.stderr)
            return 2
    try:
        student = make_student(args.algo, train_env.observation_space, train_env.action_space, seed=args.seed,
                               device=args.device, hyperparameters=_parse_pairs(args.hp, "--hp"))
    except (TypeError, ValueError) as e:
        train_env.close()
        print(f"tma student train: {e}", file=sys.stderr)
        return 2
    config = TrainConfig(steps=args.steps, seed=args.seed, eval_every=args.eval_every, eval_tasks=args.eval_tasks,
                         final_eval=not args.no_final_eval, reset_every=args.reset_every,
                         monitor_every=args.monitor_every, monitor_samples=args.monitor_samples,
                         checkpoint_every=args.checkpoint_every, progress=not args.no_progress)
    from protocol import EnvUnavailable, TeacherError
    try:
        teacher = _build_teacher(args, resumes)
    except TeacherError as e:  # unknown teacher or space, bad hyperparameters, no daemon, ...
        train_env.close()
        print(f"tma student train: {e}", file=sys.stderr)
        return 2
    except BaseException:
        train_env.close()
        raise
    try:
        run_info = {"env": args.env, "body": args.body, "test_set": args.test_set or default_test_set(args.env, args.body),
                    "max_episode_steps": args.max_episode_steps,
                    "env_worker": args.env_worker, "teacher_source": args.teacher or f"remote:{args.teacher_curriculum}",
                    "device": str(student.device), **extra_info}
        trainer = Trainer(student, teacher, lambda: train_env, run_dir, config, test_tasks=test_tasks,
                          resume=args.resume, run_info=run_info, make_eval_env=make_eval_env,
                          replayable_env=not args.env_worker, tensorboard_dir=args.tensorboard)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: trainer.request_stop())
        try:
            summary = trainer.run()
        except EnvUnavailable as e:  # the trainer released the cut episode's task and checkpointed
            print(f"tma student train: env worker {args.env_worker!r} {_env_failure(e)} at step {trainer.step}; "
                  f"a checkpoint of that step is in {run_dir}: restart the worker, then run the same command "
                  "with --resume", file=sys.stderr)
            return 1
    finally:
        teacher.close()
        train_env.close()
    print(json.dumps({k: v for k, v in summary.items() if k != "curve"}))
    return 130 if summary["interrupted"] else 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="tma")
    add_parser(parser.add_subparsers(dest="command", required=True))
    ns = parser.parse_args()
    sys.exit(ns.func(ns))
