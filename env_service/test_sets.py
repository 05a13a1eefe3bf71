"""Fixed evaluation task sets, stored as JSON under env_service/data/, shared by students and the
benchmark.

stump_tracks v1: the 100 tasks of the original test set, the 10 x 10 grid
``protocol.benchmark.STUMP_TRACKS.test_grid()`` (stump_height in linspace(0, 3, 10) as the outer
loop, obstacle_spacing in linspace(0, 6, 10)). `make_stump_tracks_v1()` regenerates the list; the
JSON file is the reference copy.

parkour_walking, parkour_swimming, parkour_climbing v1: the original's three Parkour test sets, 100
tasks each with all eight columns (the CPPN inputs, water level, creeper width, height and spacing,
and the smoothing divisor), converted from its pickles (MIT licence; `data/parkour/PROVENANCE.md`).
Their CPPN columns are named `input_vector_i` in the files and `cppn_input_i` here, as everywhere in
this project. Many of their tasks lie outside the training bounds (another divisor, another creeper
width), on purpose.
"""

from __future__ import annotations

import json
from pathlib import Path

from protocol.benchmark import STUMP_TRACKS

DATA_DIR = Path(__file__).resolve().parent / "data"
KNOWN = {
    ("stump_tracks", 1): "stump_tracks_test_set_v1.json",
    ("parkour_walking", 1): "parkour/parkour_walking_test_set_v1.json",
    ("parkour_swimming", 1): "parkour/parkour_swimming_test_set_v1.json",
    ("parkour_climbing", 1): "parkour/parkour_climbing_test_set_v1.json",
}
_RENAMED = {f"input_vector_{i}": f"cppn_input_{i}" for i in range(3)}


def make_stump_tracks_v1() -> list[dict[str, float]]:
    return [{name: float(v) for name, v in zip(STUMP_TRACKS.names, task)} for task in STUMP_TRACKS.test_grid()]


def test_set_path(name: str = "stump_tracks", version: int = 1) -> Path:
    """The JSON file of a named test set."""
    try:
        return DATA_DIR / KNOWN[(name, version)]
    except (KeyError, TypeError):
        known = ", ".join(f"{n} v{v}" for n, v in sorted(KNOWN))
        raise ValueError(f"unknown test set {name!r} version {version!r}; known: {known}") from None


def load_test_set(name: str = "stump_tracks", version: int = 1) -> list[dict[str, float]]:
    """The tasks of a named test set, as a list of {parameter: value} dicts (a fresh copy)."""
    with open(test_set_path(name, version), encoding="utf-8") as f:
        data = json.load(f)
    return [{_RENAMED.get(k, k): float(v) for k, v in task.items()} for task in data["tasks"]]
