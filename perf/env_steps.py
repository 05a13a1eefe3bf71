"""Random-action steps/s of Stump Tracks or Parkour per body, reset time, and their baselines.

Usage: python -m perf.env_steps [--env stump_tracks|parkour] [--body classic_bipedal] [--steps 20000]
                                [--body-steps 5000] [--bodies all] [--resets 300] [--repeats 3]
                                [--water LEVEL]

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

``--env parkour`` times Parkour (the medium box's centre task, no water, sparse low creepers) for
``--body`` and, in ``per_body``, for every body, against targets of 10,000 steps/s for walkers (the
amphibian too) and 5,000 for climbers and the fish and resets under 5 ms (climbers, whose reset
includes 6 hanging steps: 10 ms). Its baseline is Stump Tracks' classic_bipedal timed in the same
run, interleaved (the original's own Parkour figures on Box2D are 6,681 steps/s for the walker and
2,772 for the climbing chimpanzee, resets 6-8 and 22-24 ms; they are quoted in the output, not
measured here). ``--water LEVEL`` (Parkour, > 0) also times the same task with that water level, in
the same run: ``wet_steps_per_s`` for ``--body`` (interleaved with the dry runs) and a ``wet`` entry
per body, against targets of 5,000 steps/s for walkers and the fish and 2,500 for climbers, resets
under 10 ms (the original's water made them 900, 800 and 357 steps/s; quoted, not measured). At
level 1 every part is under water; near 0.85 the start pad is 1.5 m deep, parts cross the surface.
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


PARKOUR_TARGETS = {"walker": (10000.0, 5.0), "amphibian": (10000.0, 5.0), "climber": (5000.0, 10.0),
                   "swimmer": (5000.0, 5.0)}  # steps/s, reset ms
WET_TARGETS = {"walker": (5000.0, 10.0), "amphibian": (5000.0, 10.0), "climber": (2500.0, 10.0),
               "swimmer": (5000.0, 10.0)}
ORIGINAL_PARKOUR = {"walker": {"steps_per_s": 6681, "reset_ms": "6-8"},
                    "climber": {"steps_per_s": 2772, "reset_ms": "22-24"},
                    "swimmer": {"steps_per_s": 4897, "reset_ms": "6-8"}}
ORIGINAL_PARKOUR_WET = {"walker": {"steps_per_s": 900}, "climber": {"steps_per_s": 357},
                        "swimmer": {"steps_per_s": "784-820"}}


def _parkour(body: str, seed: int, water: float = 0.0):
    from env_service.parkour.env import ParkourEnv

    env = ParkourEnv(body=body, task={"water_level": water})
    env.reset(seed=seed)
    return env


def measure_parkour(args: argparse.Namespace) -> dict[str, Any]:
    from env_service.bodies import ENV_BODIES, get_body

    rng = np.random.default_rng(args.seed)
    wet = args.water > 0.0
    ours = _parkour(args.body, args.seed)
    ours_wet = _parkour(args.body, args.seed, args.water) if wet else None
    stump = _ours("classic_bipedal", {"stump_height": args.stump_height, "obstacle_spacing": args.obstacle_spacing},
                  args.seed)
    actions = rng.uniform(-1, 1, (args.steps, ours.action_space.shape[0])).astype(np.float32)
    stump_actions = rng.uniform(-1, 1, (args.steps, 4)).astype(np.float32)
    _steps_per_s(ours, actions[:500], ours.reset)
    _steps_per_s(stump, stump_actions[:500], stump.reset)
    if wet:
        _steps_per_s(ours_wet, actions[:500], ours_wet.reset)
    chunk = max(1, args.steps // args.repeats)
    ours_runs, stump_runs, wet_runs = [], [], []
    for r in range(args.repeats):
        part = slice(r * chunk, (r + 1) * chunk)
        ours_runs.append(_steps_per_s(ours, actions[part], ours.reset))
        stump_runs.append(_steps_per_s(stump, stump_actions[part], stump.reset))
        if wet:
            wet_runs.append(_steps_per_s(ours_wet, actions[part], ours_wet.reset))
    bodies = list(ENV_BODIES["parkour"]) if args.bodies == "all" else [b for b in args.bodies.split(",") if b]
    per_body = {}
    resets = max(20, args.resets // 5)
    for body in bodies:
        env = _parkour(body, args.seed)
        kind = get_body(body).kind
        acts = rng.uniform(-1, 1, (args.body_steps, env.action_space.shape[0])).astype(np.float32)
        _steps_per_s(env, acts[:200], env.reset)
        target_sps, target_reset = PARKOUR_TARGETS[kind]
        per_body[body] = {"kind": kind, "steps_per_s": round(_steps_per_s(env, acts, env.reset), 1),
                          "reset_ms": round(_reset_ms(env, resets, None), 3),
                          "target_steps_per_s": target_sps, "target_reset_ms": target_reset,
                          "obs": int(env.observation_space.shape[0]), "actions": int(env.action_space.shape[0])}
        if wet:
            env = _parkour(body, args.seed, args.water)
            _steps_per_s(env, acts[:200], env.reset)
            target_sps, target_reset = WET_TARGETS[kind]
            per_body[body]["wet"] = {"water_level": args.water,
                                     "steps_per_s": round(_steps_per_s(env, acts, env.reset), 1),
                                     "reset_ms": round(_reset_ms(env, resets, None), 3),
                                     "target_steps_per_s": target_sps, "target_reset_ms": target_reset}
    kind = get_body(args.body).kind
    extra = {}
    if wet:
        extra = {"water_level": args.water, "wet_steps_per_s": round(statistics.median(wet_runs), 1),
                 "wet_reset_ms": round(_reset_ms(ours_wet, args.resets, None), 3),
                 "wet_target_steps_per_s": WET_TARGETS[kind][0], "original_box2d_wet": ORIGINAL_PARKOUR_WET}
    return {
        "env": "parkour", "body": args.body, "kind": kind, "task": ours.task, "steps": args.steps,
        "repeats": args.repeats,
        "steps_per_s": round(statistics.median(ours_runs), 1),
        "reset_ms": round(_reset_ms(ours, args.resets, None), 3),
        "target_steps_per_s": PARKOUR_TARGETS[kind][0], "target_reset_ms": PARKOUR_TARGETS[kind][1],
        "baseline": "our Stump Tracks, classic_bipedal, same run, interleaved",
        "baseline_steps_per_s": round(statistics.median(stump_runs), 1),
        "ratio": round(statistics.median(ours_runs) / statistics.median(stump_runs), 3),
        "original_box2d": ORIGINAL_PARKOUR,
        **extra,
        "per_body": per_body,
        "python": platform.python_version(), "cpu_count": os.cpu_count(),
    }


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
    parser.add_argument("--env", default="stump_tracks", choices=("stump_tracks", "parkour"))
    parser.add_argument("--body", default="classic_bipedal")
    parser.add_argument("--steps", type=int, default=20000, help="timed steps of --body and of the baseline")
    parser.add_argument("--body-steps", type=int, default=5000, help="timed steps per body for per_body")
    parser.add_argument("--bodies", default="all", help="'all' or a comma-separated list ('' for none)")
    parser.add_argument("--resets", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stump-height", type=float, default=1.0)
    parser.add_argument("--obstacle-spacing", type=float, default=3.0)
    parser.add_argument("--water", type=float, default=0.0, metavar="LEVEL",
                        help="Parkour: also time the task with this water level (0 < LEVEL <= 1), same run")
    args = parser.parse_args(argv)
    result = measure_parkour(args) if args.env == "parkour" else measure(args)
    for body, fig in result["per_body"].items():
        line = f"{body:>20}: {fig['steps_per_s']:>9.1f} steps/s, reset {fig['reset_ms']:.3f} ms"
        if "wet" in fig:
            line += f"; water {fig['wet']['water_level']:g}: {fig['wet']['steps_per_s']:>9.1f} steps/s, " \
                    f"reset {fig['wet']['reset_ms']:.3f} ms"
        print(line)
    print(json.dumps(result), flush=True)
    return result


if __name__ == "__main__":
    main()
