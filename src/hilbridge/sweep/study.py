"""A sweep's rows grouped for reading: per swept key and level, per controller (KeyStudy).

:func:`study_tables` builds them from the spec and the results; :mod:`hilbridge.sweep.report`
writes them as tables and :mod:`hilbridge.plots.sweep` draws them.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hilbridge.sweep.spec import MODE_KEY, Dist, SweepSpec

__all__ = [
    "CONTROLLER_KEY",
    "CONTROLLER_ORDER",
    "Cell",
    "KeyStudy",
    "as_number",
    "column_of",
    "label_of",
    "level_of",
    "plain_value",
    "study_tables",
]

CONTROLLER_KEY = "controller.controller"
CONTROLLER_ORDER = {"smc": 0, "dfl": 1, "pid": 2}


def level_of(value: Any) -> float:
    """A swept value as one number: a distribution's spread, an array's largest |entry|."""
    if isinstance(value, Dist):
        return value.level
    if isinstance(value, list | tuple):
        nums = [abs(float(v)) for v in value if isinstance(v, int | float)]
        return max(nums) if nums else math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        return math.nan
    return float(value)


def label_of(value: Any) -> str:
    """A swept value as text (``uniform(-0.01, 0.01) x4``, ``0.05``, ``fast``)."""
    if isinstance(value, Dist):
        return value.label
    if isinstance(value, list | tuple):
        return "[" + ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


@dataclass
class Cell:
    """The rows of one (level, controller)."""

    rows: list[dict[str, Any]]

    def values(self, name: str) -> np.ndarray:
        return np.array([as_number(r.get(name)) for r in self.rows], dtype=float)


@dataclass
class KeyStudy:
    """One swept key of one block: its levels, and per level the rows by controller."""

    block: int
    key: str
    levels: list[Any]
    cells: dict[int, dict[str, Cell]]  # level index -> controller -> cell
    others: list[str]  # the block's other swept keys (marginalised over)
    random: bool = False  # a [random] key: one level, drawn per seed, over every block

    @property
    def controllers(self) -> list[str]:
        names = {c for by_c in self.cells.values() for c in by_c}
        return sorted(names, key=lambda c: (CONTROLLER_ORDER.get(c, 9), c))

    @property
    def numeric(self) -> bool:
        return all(math.isfinite(level_of(v)) for v in self.levels)


def column_of(row: dict[str, Any], key: str) -> Any:
    """A swept key's value in a result row (``sweep.mode`` is the ``mode`` column; zipped
    keys ``"a, b"`` are the tuple of their columns)."""
    if key == MODE_KEY:
        return row.get("mode")
    if "," in key:
        return tuple(row.get(k.strip()) for k in key.split(","))
    return row.get(key)


def as_number(v: Any) -> float:
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, int | float):
        return float(v)
    return math.nan


def study_tables(spec: SweepSpec, rows: Sequence[dict[str, Any]]) -> list[KeyStudy]:
    """Group the results by block, swept key, level and controller."""
    by_id = {str(r["row_id"]): r for r in rows}
    out: list[KeyStudy] = []
    for b, (block, brows) in enumerate(zip(spec.blocks, spec.block_rows(), strict=True)):
        keys = [k for k in block if k != CONTROLLER_KEY]
        if not keys and not spec.random:
            keys = list(block)  # only controllers (or nothing) swept: compare them
        for key in keys:
            levels = list(block[key])
            canon = [json.dumps(plain_value(v), sort_keys=True) for v in levels]
            cells: dict[int, dict[str, Cell]] = defaultdict(dict)
            for row in brows:
                result = by_id.get(row.row_id)
                if result is None:
                    continue
                v = row.values.get(key, spec.random.get(key))
                i = canon.index(json.dumps(plain_value(v), sort_keys=True))
                ctrl = str(result.get(CONTROLLER_KEY, "?"))
                cells[i].setdefault(ctrl, Cell([])).rows.append(result)
            others = [k for k in block if k not in (key, CONTROLLER_KEY)]
            out.append(KeyStudy(b, key, levels, dict(cells), others))
    for key, dist in spec.random.items():
        cells = {0: {}}
        seen: set[str] = set()
        for brows in spec.block_rows():
            for row in brows:
                result = by_id.get(row.row_id)
                if result is None or row.row_id in seen:
                    continue
                seen.add(row.row_id)
                ctrl = str(result.get(CONTROLLER_KEY, "?"))
                cells[0].setdefault(ctrl, Cell([])).rows.append(result)
        others = [k for b in spec.blocks for k in b if k != CONTROLLER_KEY]
        out.append(KeyStudy(-1, key, [dist], cells, list(dict.fromkeys(others)), random=True))
    return out


def plain_value(v: Any) -> Any:
    return v.plain() if isinstance(v, Dist) else v
