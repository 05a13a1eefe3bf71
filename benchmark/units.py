"""Short step and run counts for people to read: 2000 -> "2k", 1_290_000 -> "1.29M", 12.2e9 -> "12.2G"."""

from __future__ import annotations


def short_count(n: int | float) -> str:
    """``n`` with a k / M / G suffix and three significant digits (``str(n)`` below 1,000)."""
    for scale, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if n >= scale:
            return f"{n / scale:.3g}{suffix}"
    return str(n)
