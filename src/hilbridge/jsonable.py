"""Plain JSON values from what hilbridge reports: the one converter for summaries and sidecars."""

from __future__ import annotations

import dataclasses
import enum
import math
import os
from collections.abc import Callable
from typing import Any

__all__ = ["jsonable"]


def _null(value: float) -> None:
    return None


def jsonable(value: Any, *, non_finite: Callable[[float], Any] = _null) -> Any:
    """Convert ``value`` recursively to values ``json.dumps`` writes as strict JSON.

    Dataclasses become tables of their init fields (the shape of
    :func:`hilbridge.config.to_mapping`, so a configuration loads back), enums their lower-case
    name, tuples and sets lists, paths strings, numpy scalars and arrays Python values.

    Parameters
    ----------
    value : object
    non_finite : callable, optional
        What a NaN or infinite float becomes (strict JSON has neither): ``None`` (null) by
        default; the log sidecar passes :func:`repr`, which keeps them readable.
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {
            f.name: jsonable(getattr(value, f.name), non_finite=non_finite)
            for f in dataclasses.fields(value)
            if f.init
        }
    if isinstance(value, enum.Enum):
        return value.name.lower()
    if isinstance(value, dict):
        return {str(k): jsonable(v, non_finite=non_finite) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [jsonable(v, non_finite=non_finite) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if isinstance(value, bool) or value is None or isinstance(value, int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else non_finite(value)
    if hasattr(value, "item"):  # numpy scalar
        return jsonable(value.item(), non_finite=non_finite)
    if hasattr(value, "tolist"):  # numpy array
        return jsonable(value.tolist(), non_finite=non_finite)
    return repr(value)
