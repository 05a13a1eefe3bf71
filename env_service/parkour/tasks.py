"""Parkour task parameters: the six names teachers see, the two env options, defaults and checks.

A teacher's task vector has six values, in ``PARAM_NAMES`` order: the CPPN's three inputs, the
creepers' mean height and spacing, and the water level. Creeper width and the terrain's smoothing
divisor (``terrain_cppn_scale``) are fixed during training (0.25 and 10, the original defaults) and
are env options; a task mapping may still set them, which is how the original test sets' tasks,
with all eight columns, are run.

Values are stored as given; the floors of the original (water level and creeper spacing at least
0.01, creepers at least 0.2 m wide) are applied where the terrain is generated, so ``env.task``
reports what was asked.
"""

from __future__ import annotations

from collections.abc import Mapping

from env_service.parkour.constants import DEFAULT_CPPN_SCALE, DEFAULT_CREEPERS_WIDTH
from env_service.tasks import merge_task

PARAM_NAMES = ("cppn_input_0", "cppn_input_1", "cppn_input_2", "creepers_height", "creepers_spacing",
               "water_level")
OPTION_NAMES = ("creepers_width", "terrain_cppn_scale")
ALL_NAMES = PARAM_NAMES + OPTION_NAMES

# The centre of the benchmark's medium input box, no water, short creepers far apart.
DEFAULT_TASK = {"cppn_input_0": -0.15, "cppn_input_1": 0.8, "cppn_input_2": 0.1, "creepers_height": 0.0,
                "creepers_spacing": 5.0, "water_level": 0.0,
                "creepers_width": DEFAULT_CREEPERS_WIDTH, "terrain_cppn_scale": DEFAULT_CPPN_SCALE}

# The CPPN input boxes of the paper (APP C.4); "medium" is the benchmark's.
CPPN_BOXES = {
    "easy": ((-0.25, -0.05), (0.8, 1.0), (0.0, 0.2)),
    "medium": ((-0.35, 0.05), (0.6, 1.0), (-0.1, 0.3)),
    "hard": ((-1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0)),
}
CREEPERS_HEIGHT_BOUNDS = (0.0, 4.0)
CREEPERS_SPACING_BOUNDS = (0.0, 5.0)
WATER_LEVEL_BOUNDS = (0.0, 1.0)
# Episodic-return range that teachers scale returns with (the original's [-150, 360]).
RETURN_RANGE = (-150.0, 360.0)


def bounds(box: str = "medium") -> dict[str, tuple[float, float]]:
    """The benchmark bounds of the six teacher-facing dimensions, with the given CPPN input box."""
    try:
        cppn = CPPN_BOXES[box]
    except KeyError:
        raise ValueError(f"unknown CPPN input box {box!r}; known: {', '.join(CPPN_BOXES)}") from None
    out = {f"cppn_input_{i}": cppn[i] for i in range(3)}
    out.update(creepers_height=CREEPERS_HEIGHT_BOUNDS, creepers_spacing=CREEPERS_SPACING_BOUNDS,
               water_level=WATER_LEVEL_BOUNDS)
    return out


def validate_task(task, base: Mapping[str, float] | None = None) -> dict[str, float]:
    """Merge ``task`` over ``base`` (the default task when None); return all eight values as floats.

    ``task`` is a mapping of names from ``ALL_NAMES`` (any subset) or a sequence of six values in
    ``PARAM_NAMES`` order. Raises ValueError on unknown names, non-numbers, NaN or inf, and on a
    smoothing divisor not above 1 (the original asserts the same).
    """
    out = merge_task(task, DEFAULT_TASK if base is None else base, PARAM_NAMES, ALL_NAMES, env="Parkour")
    if not out["terrain_cppn_scale"] > 1.0:
        raise ValueError(f"terrain_cppn_scale must be above 1, got {out['terrain_cppn_scale']}")
    return out
