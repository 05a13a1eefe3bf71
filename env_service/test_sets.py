"""Fixed evaluation task sets, stored as JSON under env_service/data/, shared by students and the
benchmark.

stump_tracks v1: the 100 tasks of the original test set, a 10 x 10 grid with
stump_height = np.linspace(0, 3, 10) and obstacle_spacing = np.linspace(0, 6, 10) (both ends
included), ordered with stump_height as the outer loop. `make_stump_tracks_v1()` regenerates the
list; the JSON file is the reference copy.
"""

from __future__ import annotations

import json
from pathlib import Path

DATA_DIR = Path(__file__).resolve().parent / "data"
KNOWN = {("stump_tracks", 1): "stump_tracks_test_set_v1.json"}


def make_stump_tracks_v1() -> list[dict[str, float]]:
    import numpy as np

    heights = np.linspace(0.0, 3.0, 10)
    spacings = np.linspace(0.0, 6.0, 10)
    return [{"stump_height": float(h), "obstacle_spacing": float(s)}
            for h in heights for s in spacings]


def load_test_set(name: str = "stump_tracks", version: int = 1) -> list[dict[str, float]]:
    """The tasks of a named test set, as a list of {parameter: value} dicts (a fresh copy)."""
    try:
        filename = KNOWN[(name, version)]
    except KeyError:
        known = ", ".join(f"{n} v{v}" for n, v in sorted(KNOWN))
        raise ValueError(f"unknown test set {name!r} version {version!r}; known: {known}") from None
    with open(DATA_DIR / filename, encoding="utf-8") as f:
        data = json.load(f)
    return [dict(task) for task in data["tasks"]]
