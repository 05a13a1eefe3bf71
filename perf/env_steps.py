"""Random-action throughput of StumpTracksEnv on one core; prints one JSON object last.

Usage: python -m perf.env_steps [--body classic_bipedal] [--steps 20000] [--seed 0]
Actions are uniform in [-1, 1]; resets (timed too) happen whenever an episode ends. The task
defaults to stump_height 1.0, obstacle_spacing 3.0 (a mid-range Stump Tracks task).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--body", default="classic_bipedal")
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--stump-height", type=float, default=1.0)
    parser.add_argument("--obstacle-spacing", type=float, default=3.0)
    args = parser.parse_args(argv)

    from env_service.stump_tracks import StumpTracksEnv

    env = StumpTracksEnv(body=args.body)
    task = {"stump_height": args.stump_height, "obstacle_spacing": args.obstacle_spacing}
    env.reset(seed=args.seed, options={"task": task})
    rng = np.random.default_rng(args.seed)
    actions = rng.uniform(-1.0, 1.0, size=(args.steps, env.action_space.shape[0]))
    actions = actions.astype(np.float32)
    episodes = 0
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
            episodes += 1
    elapsed = time.perf_counter() - start
    result = {
        "body": args.body,
        "steps": args.steps,
        "episodes_ended": episodes,
        "seconds": round(elapsed, 3),
        "steps_per_s": round(args.steps / elapsed, 1),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
    }
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
