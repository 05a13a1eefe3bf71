"""Figures of Parkour tracks: from the easy, medium and hard CPPN input boxes, and one task of each
of the original's three test sets.

    python -m benchmark.parkour_terrains [--per-box 3] [--seed 0] [--out docs/parkour_terrains.png]
    python -m benchmark.parkour_terrains --test-sets [--out docs/parkour_test_sets.png]

One row per box, ``--per-box`` tasks each with the CPPN inputs drawn uniformly from the box (seeded),
creepers of mean height 1.5 m every 2 m, no water, delta = 10. Each panel shows the whole track:
ground (green) and ceiling (grey) filled to the panel's edges, creepers hanging from the ceiling,
the spawn and the finish line, so a reader sees what the task space means: tracks of the easy and
medium boxes mostly step and slope downhill under a ceiling that stays high (the smallest gap is
about 15-20 m), those of the hard box climb and plunge, and their ceiling often comes down onto the
ground, closing the track.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

CREEPERS = {"creepers_height": 1.5, "creepers_spacing": 2.0}


def tracks(per_box: int, seed: int) -> dict[str, list[dict]]:
    from env_service.parkour import terrain
    from env_service.parkour.tasks import validate_task
    from protocol.benchmark import PARKOUR_CPPN_BOXES

    rng = np.random.default_rng(seed)
    out = {}
    for box, limits in PARKOUR_CPPN_BOXES.items():
        rows = []
        for _ in range(per_box):
            theta = [float(rng.uniform(lo, hi)) for lo, hi in limits]
            task = validate_task({**{f"cppn_input_{i}": v for i, v in enumerate(theta)}, **CREEPERS})
            rows.append({"theta": theta, "terrain": terrain.generate(task, rng)})
        out[box] = rows
    return out


# One task of each test set: a walking task with water in its valleys, a swimming task, a climbing
# task with creepers.
TEST_SET_ROWS = {"parkour_walking": 28, "parkour_swimming": 3, "parkour_climbing": 12}


def _panel(ax, t, title: str) -> dict:
    """Draw one track (ground, ceiling, creepers, water, spawn and finish) on ``ax``; its summary."""
    from matplotlib.patches import Rectangle

    from env_service.parkour.constants import FINISH_X, SPAWN_X

    xs, g, c = np.array(t.xs), np.array(t.ground), np.array(t.ceiling)
    low, high = g.min() - 3.0, c.max() + 3.0
    if t.water_y > low:
        ax.fill_between(xs, low, min(t.water_y, high), color="#77ace5", alpha=0.8, lw=0)
    ax.fill_between(xs, low, g, color="#669944", lw=0)
    ax.fill_between(xs, c, high, color="#8a8a8a", lw=0)
    ax.plot(xs, g, color="#2f6b1f", lw=1)
    ax.plot(xs, c, color="#204040", lw=1)
    for cr in t.creepers:
        ax.add_patch(Rectangle((cr.x0, cr.y0), cr.x1 - cr.x0, cr.y1 - cr.y0, color="#6f8060", lw=0))
    for x, colour in ((SPAWN_X, "#e6c800"), (FINISH_X, "#e63c3c")):
        ax.axvline(x, color=colour, lw=1.2, ls="--")
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(low, high)
    ax.set_title(title, fontsize=9)
    ax.tick_params(labelsize=7)
    return {"ground_min": float(g.min()), "ground_max": float(g.max()), "ceiling_max": float(c.max()),
            "min_gap": float((c - g).min()), "creepers": len(t.creepers), "water_y": float(t.water_y)}


def draw_test_sets(out: str | Path = "docs/parkour_test_sets.png", rows=None) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from env_service.parkour import terrain
    from env_service.parkour.tasks import validate_task
    from env_service.test_sets import load_test_set

    rows = dict(TEST_SET_ROWS if rows is None else rows)
    fig, axes = plt.subplots(1, len(rows), figsize=(4.6 * len(rows), 3.3), squeeze=False)
    summary = {}
    for ax, (name, row) in zip(axes[0], rows.items()):
        task = validate_task(load_test_set(name)[row])
        t = terrain.generate(task, np.random.default_rng(0))
        title = (f"{name} #{row}: water {task['water_level']:.2f}, δ = {task['terrain_cppn_scale']:g}\n"
                 f"creepers w {task['creepers_width']:.2f} h {task['creepers_height']:.2f} "
                 f"Δ {task['creepers_spacing']:.2f}")
        summary[name] = {"row": row, "task": task, **_panel(ax, t, title)}
        ax.set_xlabel("x (m)", fontsize=8)
    axes[0][0].set_ylabel("height (m)", fontsize=8)
    fig.suptitle("One task of each Parkour test set (blue: water; yellow: spawn, red: finish)", fontsize=11)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return {"out": str(out), "tasks": summary}


def draw(per_box: int = 3, seed: int = 0, out: str | Path = "docs/parkour_terrains.png") -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = tracks(per_box, seed)
    fig, axes = plt.subplots(len(data), per_box, figsize=(4.2 * per_box, 2.9 * len(data)), squeeze=False)
    summary = {}
    for row, (box, items) in enumerate(data.items()):
        summary[box] = []
        for col, item in enumerate(items):
            ax = axes[row][col]
            theta = ", ".join(f"{v:+.2f}" for v in item["theta"])
            t = item["terrain"]
            gap = float((np.array(t.ceiling) - np.array(t.ground)).min())
            figures = _panel(ax, t, f"{box}: θ = ({theta})\nmin gap {gap:.1f} m")
            if col == 0:
                ax.set_ylabel("height (m)", fontsize=8)
            if row == len(data) - 1:
                ax.set_xlabel("x (m)", fontsize=8)
            figures.pop("water_y")
            summary[box].append({"theta": item["theta"], **figures})
    fig.suptitle("Parkour tracks (δ = 10; creepers 1.5 m every 2 m; yellow: spawn, red: finish)", fontsize=11)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return {"out": str(out), "per_box": per_box, "seed": seed, "tracks": summary}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-box", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--test-sets", action="store_true",
                        help="draw one task of each original test set instead")
    parser.add_argument("--out", default=None, help="default docs/parkour_terrains.png (docs/parkour_test_sets.png)")
    args = parser.parse_args(argv)
    if args.test_sets:
        print(json.dumps(draw_test_sets(args.out or "docs/parkour_test_sets.png")))
        return 0
    if args.per_box < 1:
        print("parkour_terrains: --per-box must be at least 1", file=sys.stderr)
        return 2
    print(json.dumps(draw(args.per_box, args.seed, args.out or "docs/parkour_terrains.png")))
    return 0


if __name__ == "__main__":
    sys.exit(main())
