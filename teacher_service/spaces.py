"""Task spaces: named, bounded dimensions, and the catalogue of built-in spaces.

A task is a float vector inside per-dimension bounds.  A :class:`TaskSpace` names each position,
knows its bounds, an *easy point* (where the high expert-knowledge initial distribution sits) and
the reward range of the environment it belongs to (used for reward scaling).  Built-in spaces are
looked up by name and built from the environments' facts in :mod:`protocol.benchmark`; users may
also describe a space as a dict (see :meth:`TaskSpace.from_spec`).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from protocol.benchmark import STUMP_TRACKS, parkour

NAME_PATTERN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,63}$")
MAX_DIMS = 32


class TaskSpaceError(ValueError):
    """A task space description is invalid."""


@dataclass(frozen=True)
class TaskSpace:
    """Named, bounded dimensions of a task vector."""

    names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    easy: tuple[float, ...] | None = None
    reward_range: tuple[float, float] | None = None
    name: str = "custom"
    _low_arr: np.ndarray = field(init=False, repr=False, compare=False)
    _high_arr: np.ndarray = field(init=False, repr=False, compare=False)
    _range_arr: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        d = len(self.names)
        if d == 0 or d > MAX_DIMS:
            raise TaskSpaceError(f"a task space needs 1 to {MAX_DIMS} dimensions, got {d}")
        if len(self.low) != d or len(self.high) != d:
            raise TaskSpaceError("names, low and high must have the same length")
        if len(set(self.names)) != d:
            raise TaskSpaceError(f"dimension names must be unique: {list(self.names)}")
        for n in self.names:
            if not isinstance(n, str) or not NAME_PATTERN.match(n):
                raise TaskSpaceError(f"invalid dimension name {n!r} (letters, digits, '_'; at most 64)")
        for n, lo, hi in zip(self.names, self.low, self.high):
            if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
                raise TaskSpaceError(f"dimension {n!r}: need finite low < high, got [{lo}, {hi}]")
        if self.easy is not None:
            if len(self.easy) != d:
                raise TaskSpaceError("easy point must have one value per dimension")
            for n, lo, hi, e in zip(self.names, self.low, self.high, self.easy):
                if not (math.isfinite(e) and lo <= e <= hi):
                    raise TaskSpaceError(f"easy point for {n!r} must lie in [{lo}, {hi}], got {e}")
        if self.reward_range is not None:
            lo, hi = self.reward_range
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise TaskSpaceError(f"reward_range must be finite with low < high, got {self.reward_range}")
        object.__setattr__(self, "_low_arr", np.asarray(self.low, dtype=np.float64))
        object.__setattr__(self, "_high_arr", np.asarray(self.high, dtype=np.float64))
        object.__setattr__(self, "_range_arr", self._high_arr - self._low_arr)

    @property
    def ndim(self) -> int:
        return len(self.names)

    @property
    def low_array(self) -> np.ndarray:
        return self._low_arr.copy()

    @property
    def high_array(self) -> np.ndarray:
        return self._high_arr.copy()

    @property
    def range_array(self) -> np.ndarray:
        return self._high_arr - self._low_arr

    @property
    def centre(self) -> np.ndarray:
        return (self._low_arr + self._high_arr) / 2.0

    def clip(self, task: np.ndarray) -> np.ndarray:
        return np.clip(task, self._low_arr, self._high_arr)

    def contains(self, task: Sequence[float]) -> bool:
        arr = np.asarray(task, dtype=np.float64)
        return arr.shape == (self.ndim,) and bool(np.all((arr >= self._low_arr) & (arr <= self._high_arr)))

    def uniform(self, rng: np.random.Generator) -> np.ndarray:
        # Bit-identical to rng.uniform(low, high), without its per-call argument checks (8x faster).
        return self._low_arr + self._range_arr * rng.random(len(self.names))

    def named(self, task: Sequence[float]) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, task)}

    def to_spec(self) -> dict[str, Any]:
        """A plain dict that :meth:`from_spec` turns back into this space (the wire form)."""
        spec: dict[str, Any] = {
            "name": self.name,
            "dims": [{"name": n, "low": lo, "high": hi} for n, lo, hi in zip(self.names, self.low, self.high)],
        }
        if self.easy is not None:
            spec["easy"] = list(self.easy)
        if self.reward_range is not None:
            spec["reward_range"] = list(self.reward_range)
        return spec

    @classmethod
    def from_spec(cls, spec: Mapping[str, Any]) -> "TaskSpace":
        """Build a space from ``{"dims": [{"name", "low", "high"}...], "easy"?, "reward_range"?, "name"?}``."""
        if not isinstance(spec, Mapping):
            raise TaskSpaceError("a task space spec must be a map")
        unknown = set(spec) - {"name", "dims", "easy", "reward_range"}
        if unknown:
            raise TaskSpaceError(f"unknown task space fields: {sorted(unknown)}")
        dims = spec.get("dims")
        if not isinstance(dims, (list, tuple)) or not dims:
            raise TaskSpaceError("a task space spec needs a non-empty list 'dims'")
        names, low, high = [], [], []
        for i, dim in enumerate(dims):
            if not isinstance(dim, Mapping) or set(dim) != {"name", "low", "high"}:
                raise TaskSpaceError(f"dims[{i}] must be a map with exactly 'name', 'low', 'high'")
            names.append(dim["name"])
            low.append(_number(dim["low"], f"dims[{i}].low"))
            high.append(_number(dim["high"], f"dims[{i}].high"))
        easy = spec.get("easy")
        if easy is not None:
            if not isinstance(easy, (list, tuple)):
                raise TaskSpaceError("'easy' must be a list of numbers")
            easy = tuple(_number(v, "easy") for v in easy)
        rr = spec.get("reward_range")
        if rr is not None:
            if not isinstance(rr, (list, tuple)) or len(rr) != 2:
                raise TaskSpaceError("'reward_range' must be [low, high]")
            rr = (_number(rr[0], "reward_range"), _number(rr[1], "reward_range"))
        name = spec.get("name", "custom")
        if not isinstance(name, str) or not NAME_PATTERN.match(name):
            raise TaskSpaceError(f"invalid space name {name!r}")
        return cls(tuple(names), tuple(low), tuple(high), easy, rr, name)


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TaskSpaceError(f"{what} must be a number, got {type(value).__name__}")
    return float(value)


def _stump_tracks(name: str, height: tuple[float, float] | None = None) -> TaskSpace:
    """Stump Tracks (:data:`protocol.benchmark.STUMP_TRACKS`), with a challenge's stump-height range."""
    st = STUMP_TRACKS
    low, high = st.low, st.high
    if height is not None:
        low, high = (height[0],) + low[1:], (height[1],) + high[1:]
    return TaskSpace(st.names, low, high, st.easy, st.reward_range, name)


def _parkour(name: str, box: str) -> TaskSpace:
    """Parkour's six teacher-facing dimensions with one of the paper's CPPN input boxes
    (:func:`protocol.benchmark.parkour`); like the original, without an easy point."""
    p = parkour(box)
    return TaskSpace(p.names, p.low, p.high, p.easy, p.reward_range, name)


BUILTIN_SPACES: dict[str, TaskSpace] = {
    "stump_tracks": _stump_tracks("stump_tracks"),
    "stump_tracks_mostly_unfeasible": _stump_tracks("stump_tracks_mostly_unfeasible", (0.0, 9.0)),
    "stump_tracks_mostly_trivial": _stump_tracks("stump_tracks_mostly_trivial", (-3.0, 3.0)),
    "parkour": _parkour("parkour", "medium"),
    "parkour_easy": _parkour("parkour_easy", "easy"),
    "parkour_hard": _parkour("parkour_hard", "hard"),
}
"""Stump Tracks and the bounds of its challenge variants (REFERENCE.md, 'Environments'); Parkour
with the benchmark's (medium) CPPN input box, and with the easy and hard boxes (PARKOUR.md §2)."""


def resolve_space(space: str | Mapping[str, Any] | TaskSpace) -> TaskSpace:
    """A built-in space by name, a spec dict, or a TaskSpace as it is."""
    if isinstance(space, TaskSpace):
        return space
    if isinstance(space, str):
        try:
            return BUILTIN_SPACES[space]
        except KeyError:
            raise TaskSpaceError(
                f"unknown task space {space!r}; built-in spaces: {', '.join(sorted(BUILTIN_SPACES))}"
            ) from None
    return TaskSpace.from_spec(space)
