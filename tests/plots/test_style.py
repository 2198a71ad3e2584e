"""hilbridge.plots.style: log-axis data without made-up floors, captions, names."""

from __future__ import annotations

import numpy as np
import pytest

from hilbridge.plots.style import caption, positive_only, trajectory_name


def test_positive_only_drops_zeros_and_counts_them() -> None:
    v, dropped = positive_only([0.0, 1e-3, 0.0, -2.0, float("nan"), 5.0])
    assert dropped == 3  # two zeros and a negative; NaN was not a value to begin with
    assert np.isnan(v[[0, 2, 3, 4]]).all()
    assert v[1] == 1e-3 and v[5] == 5.0


def test_positive_only_keeps_every_positive_value() -> None:
    values = np.geomspace(1e-9, 1.0, 50)
    v, dropped = positive_only(values)
    assert dropped == 0 and np.array_equal(v, values)


def test_caption_wraps_to_the_figure_width() -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 4.0))
    fig.subplots()
    text = "word " * 80
    caption(fig, text)
    lines = fig._supxlabel.get_text().splitlines()
    assert len(lines) > 1 and all(len(line) <= 6 * 17 for line in lines)
    assert " ".join(lines).split() == text.split()


@pytest.mark.parametrize(
    ("kind", "name"),
    [
        ("paper_circle", "the paper's circle"),
        ("figure_eight", "figure eight"),
        ("new_kind", "new kind"),
    ],
)
def test_trajectory_names_are_plain_words(kind: str, name: str) -> None:
    assert trajectory_name(kind) == name
