"""What every hilbridge figure must do (issue 13), checked on matplotlib ``Figure`` objects.

``check_figure(fig)`` fails when a figure breaks one of these rules:

* every axes with data labels both axes, each label with a unit in parentheses
  (``t (s)``, ``speed (m/s)``, ``error (dimensionless)``), unless its ticks are names
  (a state axis);
* titles (the figure's and each axes') are plain words: no equation numbers such as
  ``(14)-(15)`` and no code identifiers such as ``p3_hat`` (those go in a caption);
* log axes draw only positive data and no made-up floor (``max(v, 1e-5)``);
* a line labelled as a reference is drawn above every other data line of its axes.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

_UNIT = re.compile(r"\([^()]+\)\s*$")
_EQUATION = re.compile(r"\(\d+\)")
_IDENTIFIER = re.compile(r"\b[a-z]+\d*_[a-z0-9_]+\b")
_FLOORS = (1e-4, 1e-5, 1e-6)


def _data_lines(ax: Any) -> list[Any]:
    """Lines that carry data: not axhline/axvline (2 points on an axes transform)."""
    lines = []
    for line in ax.get_lines():
        x = np.asarray(line.get_xdata(), dtype=float)
        if len(x) <= 2 and line.get_transform() != ax.transData:
            continue  # axvline / axhline
        if len(x) == 1:
            continue  # a marker (start point)
        lines.append(line)
    return lines


def _has_named_ticks(ax: Any) -> bool:
    labels = [t.get_text() for t in ax.get_yticklabels()]
    return bool(labels) and all(re.fullmatch(r"[A-Z_]+", s) for s in labels if s)


def check_title(text: str, where: str) -> None:
    assert not _EQUATION.search(text), f"{where}: equation number in the title {text!r}"
    assert not _IDENTIFIER.search(text), f"{where}: code identifier in the title {text!r}"


def check_figure(fig: Any, name: str = "figure") -> None:
    """Assert the rules of this module for ``fig`` (``name`` only labels failures)."""
    suptitle = fig._suptitle.get_text() if fig._suptitle is not None else ""
    check_title(suptitle, f"{name} suptitle")
    for i, ax in enumerate(fig.axes):
        where = f"{name} axes {i} ({ax.get_title()!r})"
        check_title(ax.get_title(), where)
        lines = _data_lines(ax)
        if not lines and not ax.collections:
            continue
        xlabel = ax.get_xlabel()
        shares_x = any(
            other is not ax and ax.get_shared_x_axes().joined(ax, other) and other.get_xlabel()
            for other in fig.axes
        )
        if not xlabel:
            assert shares_x, f"{where}: no x label"
        else:
            assert _UNIT.search(xlabel), f"{where}: x label {xlabel!r} has no unit"
        ylabel = ax.get_ylabel()
        assert ylabel, f"{where}: no y label"
        if not _has_named_ticks(ax):
            assert _UNIT.search(ylabel), f"{where}: y label {ylabel!r} has no unit"
        if ax.get_yscale() == "log":
            for line in lines:
                y = np.asarray(line.get_ydata(), dtype=float)
                finite = y[np.isfinite(y)]
                assert (finite > 0).all(), f"{where}: {line.get_label()!r} <= 0 on a log axis"
                for floor in _FLOORS:
                    assert not (finite == floor).any(), (
                        f"{where}: {line.get_label()!r} drawn at a made-up floor {floor}"
                    )
        refs = [ln for ln in lines if "reference" in str(ln.get_label())]
        others = [ln for ln in lines if ln not in refs]
        for ref in refs:
            for other in others:
                assert ref.get_zorder() > other.get_zorder(), (
                    f"{where}: reference drawn under {other.get_label()!r}"
                )
