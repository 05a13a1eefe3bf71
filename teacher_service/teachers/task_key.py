"""The dictionary key of a task vector, for teachers that look up what they know about a task.

:func:`task_key` is the task's bytes as a flat float64 vector, with -0.0 folded into 0.0, so two
tasks get the same key exactly when they are equal as numbers.
"""

from __future__ import annotations

import numpy as np


def task_key(task: np.ndarray) -> bytes:
    return (np.asarray(task, dtype=np.float64).reshape(-1) + 0.0).tobytes()
