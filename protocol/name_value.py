"""``NAME=VALUE`` command-line items (hyperparameters, task parameters) parsed into a dict.

Not a wire concern: it lives in ``protocol`` because that is the one package every service's CLI
and the tools on top may import.

:func:`parse_name_values` turns ``["n=10", "mode=fast"]`` into ``{"n": 10, "mode": "fast"}``: each
value goes through ``convert`` (by default :func:`json_or_text`: a JSON value, else the text as
it is). An item without ``=``, with an empty name, or whose value ``convert`` rejects raises
ValueError with a one-line message that names the option and the item; each CLI prints it and
exits non-zero. A later item overrides an earlier one with the same name.
"""

from __future__ import annotations

import json
from typing import Any, Callable, Iterable


def json_or_text(text: str) -> Any:
    """``text`` read as JSON (numbers, booleans, lists...), else the text itself."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_name_values(items: Iterable[str], what: str, convert: Callable[[str], Any] = json_or_text) -> dict[str, Any]:
    """``{name: convert(value)}`` for ``NAME=VALUE`` items; ``what`` names the option in errors."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"{what} expects NAME=VALUE, got {item!r}")
        try:
            out[name] = convert(value)
        except ValueError as exc:
            raise ValueError(f"{what}: bad value for {name!r} in {item!r} ({exc})") from None
    return out


__all__ = ["json_or_text", "parse_name_values"]
