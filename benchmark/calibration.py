"""Calibration of Stump Tracks: the return of a reference policy over the test grid, as a heatmap.

    python -m benchmark.calibration [--seeds 2] [--out runs/calibration]

The reference policy is the scripted flat-ground gait of ``env_service.scripted_gait`` (classic
bipedal).  Each of the 100 test tasks (stump height x spacing) is run for ``--seeds`` episodes;
the mean return per task is written to ``calibration.json`` and drawn as ``calibration.png``, with
the 230 mastery threshold marked.  The gait was tuned on flat ground only, so the figure shows
where an untrained-for-obstacles walker still succeeds (no stumps or tiny ones); the geometric
limit of about 3 for the classic bipedal is explained in ``env_service.scripted_gait``.  The same
figure for a trained SAC student comes with the benchmark.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from protocol.benchmark import STUMP_TRACKS, SUCCESS_THRESHOLD, TEST_GRID_POINTS


def evaluate(tasks: list[dict[str, float]], seeds: int) -> list[dict]:
    import gymnasium as gym

    import env_service  # noqa: F401  (registers tma/StumpTracks-v0)
    from env_service.scripted_gait import run_episode

    env = gym.make("tma/StumpTracks-v0", body="classic_bipedal").unwrapped
    rows = []
    for task in tasks:
        returns = [run_episode(env, seed=seed, task=task)["return"] for seed in range(seeds)]
        rows.append({**task, "mean_return": float(np.mean(returns)), "returns": returns})
    env.close()
    return rows


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    heights = sorted({r["stump_height"] for r in rows})
    spacings = sorted({r["obstacle_spacing"] for r in rows})
    grid = np.full((len(spacings), len(heights)), np.nan)
    for r in rows:
        grid[spacings.index(r["obstacle_spacing"]), heights.index(r["stump_height"])] = r["mean_return"]
    fig, ax = plt.subplots(figsize=(6.4, 5.0))
    vmin, vmax = STUMP_TRACKS.reward_range
    image = ax.imshow(grid, origin="lower", cmap="viridis", vmin=vmin, vmax=vmax, aspect="auto",
                      extent=(heights[0], heights[-1], spacings[0], spacings[-1]))
    if len(heights) > 1 and len(spacings) > 1:
        ax.contour(heights, spacings, grid, levels=[SUCCESS_THRESHOLD], colors="white", linewidths=1.5)
    fig.colorbar(image, ax=ax, label="mean episodic return")
    ax.set_xlabel("stump height (mean)")
    ax.set_ylabel("obstacle spacing")
    mastered = sum(r["mean_return"] > SUCCESS_THRESHOLD for r in rows)
    ax.set_title(f"Scripted gait, classic bipedal: {mastered}/{len(rows)} tasks above {SUCCESS_THRESHOLD:g} "
                 "(white line)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmark.calibration", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=2, help="episodes per test task")
    parser.add_argument("--points", type=int, default=None,
                        help="use a points x points sub-grid of the test set (default: all 100 tasks)")
    parser.add_argument("--out", default="runs/calibration")
    args = parser.parse_args(argv)
    if args.seeds < 1 or (args.points is not None and not 1 <= args.points <= TEST_GRID_POINTS):
        parser.error(f"--seeds must be >= 1 and --points in 1..{TEST_GRID_POINTS}")
    from env_service.test_sets import load_test_set

    tasks = load_test_set("stump_tracks", 1)
    if args.points is not None:
        heights = sorted({t["stump_height"] for t in tasks})
        spacings = sorted({t["obstacle_spacing"] for t in tasks})
        keep_h = {heights[i] for i in np.linspace(0, len(heights) - 1, args.points).round().astype(int)}
        keep_s = {spacings[i] for i in np.linspace(0, len(spacings) - 1, args.points).round().astype(int)}
        tasks = [t for t in tasks if t["stump_height"] in keep_h and t["obstacle_spacing"] in keep_s]
    rows = evaluate(tasks, args.seeds)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    mastered = sum(r["mean_return"] > SUCCESS_THRESHOLD for r in rows)
    summary = {"policy": "scripted_gait", "body": "classic_bipedal", "seeds": args.seeds, "tasks": rows,
               "percent_mastered": 100.0 * mastered / len(rows)}
    (out / "calibration.json").write_text(json.dumps(summary, indent=2))
    plot(rows, out / "calibration.png")
    print(f"{mastered}/{len(rows)} test tasks above {SUCCESS_THRESHOLD:g}; wrote {out}/calibration.json and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
