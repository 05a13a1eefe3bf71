"""Retry with backoff under a deadline: the one loop behind every re-sent request.

    for left in attempts(within=30.0, delay=0.02, max_delay=0.5):
        ...                      # one try; return (or raise) when it settles the matter
    raise Unavailable(...)       # reached when no try succeeded in time

:func:`attempts` yields once per try, the seconds left before the deadline (at least 0, e.g. for a
query's own timeout). The first try comes at once. After a try the caller did not end, it pauses
``delay`` seconds, doubling the pause after each try up to ``max_delay`` (a constant pause when
``max_delay`` is None), and yields again; it ends instead when the pause would reach the deadline,
so no try starts after it, or when ``stop`` is set (checked before every try; a set ``stop`` also
cuts a pause short).
"""

from __future__ import annotations

import threading
import time
from typing import Iterator


def attempts(within: float, delay: float, max_delay: float | None = None,
             stop: threading.Event | None = None) -> Iterator[float]:
    """Yield before each try the seconds left of ``within``; see the module doc for the schedule."""
    deadline = time.monotonic() + within
    cap = delay if max_delay is None else max_delay
    pause = delay
    while stop is None or not stop.is_set():
        yield max(0.0, deadline - time.monotonic())
        if time.monotonic() + pause >= deadline:
            return
        if stop is None:
            time.sleep(pause)
        elif stop.wait(pause):
            return
        pause = min(pause * 2, cap)


__all__ = ["attempts"]
