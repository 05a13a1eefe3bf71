"""Random-action steps/s of Stump Tracks per body, reset time, and Gymnasium's Box2D BipedalWalker as baseline.

Usage: python -m perf.env_steps [--env stump_tracks] [--body classic_bipedal] [--steps 20000]
                                [--body-steps 5000] [--bodies all] [--resets 300] [--repeats 3]

Everything runs in this one process, one after the other, so each figure is one core's.  Actions are
uniform in [-1, 1] (float32, pre-drawn); an episode that ends is reset inside the timed loop, as a
learner would.  Our env is ``StumpTracksEnv`` itself and the baseline ``BipedalWalker-v3`` unwrapped
(no checker or time-limit wrappers on either side).  Steps/s is the median of ``--repeats`` timed
runs, ours and the baseline's interleaved so that machine noise hits both alike.  ``reset_ms`` is the
median of ``--resets`` timed resets with a fresh seed each (a new pymunk space, terrain and walker).
The baseline needs the box2d extra (``pip install "gymnasium[box2d]"``); without it the baseline
figures are null and ``baseline_error`` says why.  The task defaults to a mid-range one (stump height
1.0, spacing 3.0).  The last line is one JSON object with ``steps_per_s``, ``baseline_steps_per_s``,
``ratio`` (ours / baseline), ``reset_ms`` for the chosen body and ``per_body`` figures.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from typing import Any, Callable

import numpy as np

TARGET_RATIO = 2.5
TARGET_RESET_MS = 2.0


def _steps_per_s(env: Any, actions: np.ndarray, reset: Callable[[], Any]) -> float:
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            reset()
    return len(actions) / (time.perf_counter() - start)


def _reset_ms(env: Any, n: int, options: dict | None) -> float:
    times = []
    for seed in range(n):
        start = time.perf_counter()
        env.reset(seed=seed, options=options)
        times.append(time.perf_counter() - start)
    return 1000.0 * statistics.median(times)


def _ours(body: str, task: dict, seed: int):
    from env_service.stump_tracks import StumpTracksEnv

    env = StumpTracksEnv(body=body)
    env.reset(seed=seed, options={"task": task})
    return env


def _baseline(seed: int):
    """(env, None) or (None, reason)."""
    try:
        import gymnasium as gym

        env = gym.make("BipedalWalker-v3").unwrapped
        env.reset(seed=seed)
        return env, None
    except Exception as exc:  # gymnasium raises DependencyNotInstalled without Box2D
        return None, f"{type(exc).__name__}: {exc}".strip()[:300]


def measure(args: argparse.Namespace) -> dict[str, Any]:
    from env_service.bodies import BODIES

    task = {"stump_height": args.stump_height, "obstacle_spacing": args.obstacle_spacing}
    rng = np.random.default_rng(args.seed)
    ours = _ours(args.body, task, args.seed)
    actions = rng.uniform(-1, 1, (args.steps, ours.action_space.shape[0])).astype(np.float32)
    base, base_error = _baseline(args.seed)
    _steps_per_s(ours, actions[:500], ours.reset)  # warm-up: imports, caches, allocator
    if base is not None:
        _steps_per_s(base, actions[:500], base.reset)
    chunk = max(1, args.steps // args.repeats)
    ours_runs, base_runs = [], []
    for r in range(args.repeats):
        part = actions[r * chunk:(r + 1) * chunk]
        ours_runs.append(_steps_per_s(ours, part, ours.reset))
        if base is not None:
            base_runs.append(_steps_per_s(base, part, base.reset))
    steps_per_s = statistics.median(ours_runs)
    baseline = statistics.median(base_runs) if base_runs else None
    reset_ms = _reset_ms(ours, args.resets, {"task": task})
    baseline_reset_ms = _reset_ms(base, args.resets, None) if base is not None else None

    bodies = sorted(BODIES) if args.bodies == "all" else [b for b in args.bodies.split(",") if b]
    per_body = {}
    for body in bodies:
        env = _ours(body, task, args.seed)
        acts = rng.uniform(-1, 1, (args.body_steps, env.action_space.shape[0])).astype(np.float32)
        _steps_per_s(env, acts[:200], env.reset)
        per_body[body] = {"steps_per_s": round(_steps_per_s(env, acts, env.reset), 1),
                          "reset_ms": round(_reset_ms(env, max(20, args.resets // 5), {"task": task}), 3),
                          "obs": int(env.observation_space.shape[0]), "actions": int(env.action_space.shape[0])}
    ratio = steps_per_s / baseline if baseline else None
    return {
        "env": args.env, "body": args.body, "task": task, "steps": args.steps, "repeats": args.repeats,
        "steps_per_s": round(steps_per_s, 1),
        "baseline": "gymnasium BipedalWalker-v3 (Box2D), unwrapped, random actions",
        "baseline_steps_per_s": None if baseline is None else round(baseline, 1),
        "baseline_error": base_error,
        "ratio": None if ratio is None else round(ratio, 3),
        "target_ratio": TARGET_RATIO,
        "reset_ms": round(reset_ms, 3),
        "baseline_reset_ms": None if baseline_reset_ms is None else round(baseline_reset_ms, 3),
        "target_reset_ms": TARGET_RESET_MS,
        "per_body": per_body,
        "python": platform.python_version(), "cpu_count": os.cpu_count(),
    }


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="stump_tracks", choices=("stump_tracks",))
    parser.add_argument("--body", default="classic_bipedal")
    parser.add_argument("--steps", type=int, default=20000, help="timed steps of --body and of the baseline")
    parser.add_argument("--body-steps", type=int, default=5000, help="timed steps per body for per_body")
    parser.add_argument("--bodies", default="all", help="'all' or a comma-separated list ('' for none)")
    parser.add_argument("--resets", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stump-height", type=float, default=1.0)
    parser.add_argument("--obstacle-spacing", type=float, default=3.0)
    args = parser.parse_args(argv)
    result = measure(args)
    for body, fig in result["per_body"].items():
        print(f"{body:>20}: {fig['steps_per_s']:>9.1f} steps/s, reset {fig['reset_ms']:.3f} ms")
    print(json.dumps(result), flush=True)
    return result


if __name__ == "__main__":
    main()
