"""Advancing a pymunk space by several substeps with as little Python as possible.

pymunk's ``Space.step`` checks newly added bodies, then runs Chipmunk's cpSpaceStep, then applies
additions and removals that collision callbacks deferred and runs post-step callbacks. ``step_space``
takes that path for the first substep only and calls cpSpaceStep directly for the others, which
saves about 2.5 us per substep. That is only valid for spaces whose collision callbacks neither add
nor remove anything and that register no post-step callbacks, which holds for our envs (their
callbacks only count contacts). Any pymunk other than 7.4 takes the plain path.
"""

from __future__ import annotations

import pymunk

try:
    if not pymunk.version.startswith("7.4."):
        raise ImportError(pymunk.version)
    from pymunk._chipmunk import lib as _lib

    _CP_STEP = _lib.cpSpaceStep
except (ImportError, AttributeError):  # pragma: no cover - other pymunk versions
    _CP_STEP = None


def step_space(space: pymunk.Space, dt: float, substeps: int) -> None:
    space.step(dt)
    if _CP_STEP is None or space.threaded:
        for _ in range(substeps - 1):
            space.step(dt)
        return
    cspace = space._space
    for _ in range(substeps - 1):
        _CP_STEP(cspace, dt)
