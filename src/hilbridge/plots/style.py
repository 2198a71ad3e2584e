"""What every hilbridge figure does the same way: captions, log axes, the reference path.

No matplotlib import here: the helpers take the ``Figure`` / ``Axes`` they work on.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["CAPTION_SIZE", "caption", "draw_reference", "positive_only", "trajectory_name"]

#: Font size of figure captions (the equations and data sources under the plots).
CAPTION_SIZE = 8

#: How plots name the trajectory kinds of :class:`hilbridge.core.params.TrajectorySpec`.
_TRAJECTORY_NAMES = {
    "paper_circle": "the paper's circle",
    "circle": "circle",
    "figure_eight": "figure eight",
    "straight_turn": "straight line and turn",
}


def trajectory_name(spec: Any) -> str:
    """Plain-word name of a trajectory spec (or kind string), e.g. ``"figure eight"``."""
    kind = getattr(spec, "kind", spec)
    return _TRAJECTORY_NAMES.get(str(kind), str(kind).replace("_", " "))


def caption(fig: Any, text: str) -> None:
    """Put ``text`` under the whole figure, small: equations and where the data came from.

    ``supxlabel`` takes part in the constrained layout, so the caption never overlaps the
    axes' own labels.
    """
    import textwrap

    width = int(fig.get_figwidth() * 17)  # characters per line at CAPTION_SIZE points
    fig.supxlabel(
        textwrap.fill(text, width), fontsize=CAPTION_SIZE, ha="left", x=0.01, color="0.25"
    )


def draw_reference(ax: Any, x: Any, y: Any, label: str = "reference") -> None:
    """The reference path: thin, dashed black, on top of everything.

    Drawn under the robot's path it vanishes once the robot converges onto it; thin and
    dashed on top, both stay visible (draw the robot's path wider, e.g. ``lw=2``).
    """
    ax.plot(x, y, ls=(0, (3, 3)), color="black", lw=0.9, zorder=5, label=label)


def positive_only(values: Any) -> tuple[np.ndarray, int]:
    """``values`` for a log axis: zeros (and negatives) become NaN, i.e. are not drawn.

    Returns the array and how many values were dropped, so that a legend can say so
    instead of a made-up floor (``max(v, 1e-5)``) drawing a line that is not data.
    """
    v = np.asarray(values, dtype=float)
    bad = ~(v > 0)
    bad &= ~np.isnan(v)
    return np.where(bad, np.nan, v), int(bad.sum())
