"""``tma env ...``: serve an env worker, write a video of a policy, list the bodies."""

from __future__ import annotations

import argparse
import logging
import sys

DEFAULT_ENV_LISTEN = "tcp/127.0.0.1:7448"  # the teacher daemon's default is 7447


def add_parser(sub: argparse._SubParsersAction) -> None:
    from protocol.session import add_zenoh_config_argument

    env = sub.add_parser("env", help="environments: env workers, videos, bodies")
    esub = env.add_subparsers(dest="env_cmd", required=True)

    serve = esub.add_parser("serve", help="serve a batch of envs over the bus (spec, reset, batched step)")
    serve.add_argument("--env", default="stump_tracks", choices=("stump_tracks", "parkour"))
    serve.add_argument("--body", default="classic_bipedal")
    serve.add_argument("--num-envs", type=int, default=1)
    serve.add_argument("--listen", action="append", default=None,
                       help=f"zenoh endpoint to listen on (repeatable; default {DEFAULT_ENV_LISTEN})")
    serve.add_argument("--connect", action="append", default=[], help="zenoh endpoint to connect to (repeatable)")
    serve.add_argument("--mode", choices=("peer", "client", "router"), default=None, help="zenoh mode (default peer)")
    serve.add_argument("--namespace", default=None, help="zenoh namespace prefixing every key")
    add_zenoh_config_argument(serve)
    serve.add_argument("--worker-id", default=None, help="id under env/<id>/... (default: env-<random>)")
    serve.add_argument("--log-level", default="INFO")
    serve.set_defaults(func=cmd_serve)

    video = esub.add_parser("video", help="write a GIF (or MP4 with imageio-ffmpeg) of a policy on one task")
    video.add_argument("--env", default="stump_tracks", choices=("stump_tracks", "parkour"))
    video.add_argument("--body", default="classic_bipedal")
    video.add_argument("--task", default=None,
                       help="e.g. stump_height=1.0,obstacle_spacing=2.0 (Parkour: cppn_input_0=-0.2,...)")
    video.add_argument("--steps", type=int, default=300)
    video.add_argument("--policy", default="random", choices=("random", "zero", "heuristic"),
                       help="'heuristic' is the scripted gait of classic_bipedal")
    video.add_argument("--seed", type=int, default=0)
    video.add_argument("--fps", type=int, default=50)
    video.add_argument("--out", default="out.gif", help=".gif or .mp4")
    video.set_defaults(func=cmd_video)

    bodies = esub.add_parser("bodies", help="the embodiments with their observation and action sizes per env")
    bodies.set_defaults(func=cmd_bodies)


def cmd_serve(args: argparse.Namespace) -> int:
    from protocol.session import SessionOptions

    from .worker import EnvWorker

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        options = SessionOptions(listen=args.listen or (), default_listen=[DEFAULT_ENV_LISTEN], connect=args.connect,
                                 mode=args.mode, namespace=args.namespace, config_file=args.zenoh_config)
        worker = EnvWorker(options, env=args.env, body=args.body, num_envs=args.num_envs, worker_id=args.worker_id)
    except ValueError as exc:
        print(f"tma env serve: {exc}", file=sys.stderr)
        return 2
    from protocol.service_process import serve_until_signalled

    return serve_until_signalled(worker, "tma env serve", lambda: f"env worker {worker.worker_id} ready")


def cmd_video(args: argparse.Namespace) -> int:
    from .video import parse_task, record, write

    try:
        task = parse_task(args.task)
        frames = record(body=args.body, task=task, steps=args.steps, policy=args.policy, seed=args.seed,
                        env=args.env)
        out = write(frames, args.out, fps=args.fps)
    except (ValueError, RuntimeError) as exc:
        print(f"tma env video: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {len(frames)} frames to {out}")
    return 0


def cmd_bodies(args: argparse.Namespace) -> int:
    from .bodies import ENV_BODIES, get_body

    for name in ENV_BODIES["parkour"]:
        spec = get_body(name)
        sizes = f"Parkour {spec.parkour_obs_size} observations, {spec.action_size} actions"
        if spec.kind in ("walker", "amphibian"):
            sizes = f"Stump Tracks {spec.obs_size} observations, {sizes}"
        print(f"{name} ({spec.kind}): {sizes}. {spec.description}")
    return 0
