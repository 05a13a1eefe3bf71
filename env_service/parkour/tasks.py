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
from protocol.benchmark import parkour

PARAM_NAMES = parkour().names
OPTION_NAMES = ("creepers_width", "terrain_cppn_scale")
ALL_NAMES = PARAM_NAMES + OPTION_NAMES

# The centre of the benchmark's medium input box, no water, short creepers far apart.
DEFAULT_TASK = {"cppn_input_0": -0.15, "cppn_input_1": 0.8, "cppn_input_2": 0.1, "creepers_height": 0.0,
                "creepers_spacing": 5.0, "water_level": 0.0,
                "creepers_width": DEFAULT_CREEPERS_WIDTH, "terrain_cppn_scale": DEFAULT_CPPN_SCALE}


def bounds(box: str = "medium") -> dict[str, tuple[float, float]]:
    """The benchmark bounds of the six teacher-facing dimensions, with the given CPPN input box."""
    return parkour(box).bounds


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
