"""The one family of checks every parameter dataclass of hilbridge validates itself with.

Each takes the dotted field name and raises :class:`ParameterError` ``("FIELD: what, got
VALUE")``. A bool is not a number, and an int beyond the float range is not finite.
"""

from __future__ import annotations

import math

from hilbridge.errors import HilbridgeError

__all__ = ["ParameterError", "check_choice", "check_finite", "check_int", "check_positive"]


class ParameterError(HilbridgeError, ValueError):
    """A parameter value is invalid.

    Parameters
    ----------
    field : str
        Dotted field name, e.g. ``"observer.l_o"``; ``str(err)`` starts with it.
    message : str
        What is wrong, including the offending value.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")


def check_finite(field: str, value: object) -> float:
    """Return ``value`` as a float if it is a finite real number.

    Raises
    ------
    ParameterError
        ``"FIELD: must be a number, got VALUE"`` or ``"FIELD: must be finite, got VALUE"``.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(field, f"must be a number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:  # an int beyond the float range
        v = math.inf
    if not math.isfinite(v):
        raise ParameterError(field, f"must be finite, got {value!r}")
    return v


def check_int(field: str, value: object, lo: int, hi: int) -> int:
    """Return ``value`` if it is an integer (not a bool) in ``[lo, hi]``.

    Raises
    ------
    ParameterError
        ``"FIELD: must be an integer >= LO, got VALUE"`` or ``"FIELD: must be <= HI, got VALUE"``.
    """
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ParameterError(field, f"must be an integer >= {lo}, got {value!r}")
    if value > hi:
        raise ParameterError(field, f"must be <= {hi}, got {value!r}")
    return value


def check_choice(field: str, value: object, choices: tuple[str, ...]) -> None:
    """Refuse ``value`` unless it is one of ``choices`` (``"FIELD: must be one of ..."``)."""
    if value not in choices:
        raise ParameterError(field, f"must be one of {choices}, got {value!r}")


def check_positive(field: str, value: object, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float if it is a finite number > 0 (>= 0 with ``allow_zero``).

    Raises
    ------
    ParameterError
        ``"FIELD: must be finite and > 0, got VALUE"`` (``>= 0`` with ``allow_zero``).
    """
    v = math.nan
    if isinstance(value, int | float) and not isinstance(value, bool):
        try:
            v = float(value)
        except OverflowError:
            v = math.inf
    if not (math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)):
        bound = ">= 0" if allow_zero else "> 0"
        raise ParameterError(field, f"must be finite and {bound}, got {value!r}")
    return v
