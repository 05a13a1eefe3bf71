"""The paper's published numbers (Tables 3-7 of the appendix) as data, and their loader.

    from benchmark.paper import load_paper_results, PaperCell
    cells = load_paper_results()                      # list[PaperCell]
    [c for c in cells if c.table == "3" and c.teacher == "alp_gmm"]

A :class:`PaperCell` is one "mean (± std)" cell: percent of test tasks mastered after 20M steps,
over the seeds of a teacher at an expert-knowledge level in an experiment (catalogue names), for
one student variant or, with ``variant=None``, all seeds of the experiment aggregated.  Cells the
paper leaves empty ("-") are not cells.  ``results.toml`` keeps the tables in the paper's layout.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

try:  # Python 3.11+
    import tomllib as _toml
except ModuleNotFoundError:  # pragma: no cover - Python 3.10 with the tomli backport
    import tomli as _toml  # type: ignore[no-redef]

DATA_FILE = Path(__file__).resolve().parent / "results.toml"
TABLES = ("3", "4", "5", "6", "7")
_CELL = re.compile(r"^\s*(?P<mean>\d+(?:\.\d+)?)\s*(?:\(\s*±\s*(?P<std>\d+(?:\.\d+)?)\s*\))?\s*$")
_EMPTY = "-"


class PaperDataError(ValueError):
    """The paper data file is malformed."""


@dataclass(frozen=True)
class PaperCell:
    table: str             # "3" .. "7"
    experiment: str        # catalogue experiment name
    ek: str                # "none" | "low" | "high"
    variant: str | None    # catalogue variant label, or None: all variants aggregated
    teacher: str           # teacher registry name
    mean: float            # percent mastered, mean over seeds
    std: float | None      # its standard deviation over seeds; None when the paper gives none
    note: str | None = None  # a remark on the published value (an inconsistency in the paper)


def parse_cell(text: str) -> tuple[float, float | None] | None:
    """``"24.1 (± 20.8)"`` -> (24.1, 20.8); ``"17"`` -> (17.0, None); ``"-"`` -> None."""
    if text.strip() == _EMPTY:
        return None
    m = _CELL.match(text)
    if m is None:
        raise PaperDataError(f"cannot read the cell {text!r} (expected 'mean (± std)', 'mean' or '-')")
    std = m.group("std")
    return float(m.group("mean")), None if std is None else float(std)


def cells_from_dict(data: Mapping[str, Any]) -> list[PaperCell]:
    if data.get("schema") != 1:
        raise PaperDataError(f"unsupported paper data schema {data.get('schema')!r} (expected 1)")
    out: list[PaperCell] = []
    for table, t in data.get("tables", {}).items():
        columns = t["columns"]
        notes = dict(t.get("notes", {}))
        used_notes = set()
        for teacher, row in t["rows"].items():
            if len(row) != len(columns):
                raise PaperDataError(f"table {table}, row {teacher}: {len(row)} cells for {len(columns)} columns")
            for col, text in zip(columns, row):
                value = parse_cell(text)
                if value is None:
                    continue
                variant = col.get("variant")
                keys = [f"{teacher}/{col['ek']}", f"{teacher}/{col['experiment']}"]
                if variant:
                    keys.append(f"{teacher}/{variant}")
                note = next((notes[k] for k in keys if k in notes), None)
                used_notes.update(k for k in keys if k in notes)
                out.append(PaperCell(table=str(table), experiment=col["experiment"], ek=col["ek"], variant=variant,
                                     teacher=teacher, mean=value[0], std=value[1], note=note))
        unused = set(notes) - used_notes
        if unused:
            raise PaperDataError(f"table {table}: notes for no cell: {', '.join(sorted(unused))}")
    return out


@lru_cache(maxsize=None)
def _load(path: str) -> tuple[PaperCell, ...]:
    with open(path, "rb") as f:
        return tuple(cells_from_dict(_toml.load(f)))


def load_paper_results(path: str | Path | None = None) -> list[PaperCell]:
    """Every published cell of Tables 3-7, in table, row, column order."""
    return list(_load(str(path or DATA_FILE)))


def paper_table_meta(path: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """Each table's caption and seed count (per experiment / per variant), by table number."""
    with open(path or DATA_FILE, "rb") as f:
        data = _toml.load(f)
    return {str(k): {"caption": t.get("caption", ""), "seeds": t.get("seeds")} for k, t in data["tables"].items()}


__all__ = ["DATA_FILE", "TABLES", "PaperCell", "PaperDataError", "cells_from_dict", "load_paper_results",
           "paper_table_meta", "parse_cell"]
