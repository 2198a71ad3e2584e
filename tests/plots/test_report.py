"""hilbridge.plots.report: report figures follow the figure rules (tests/figure_checks.py)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from figure_checks import check_figure

from hilbridge.logs import read_log
from hilbridge.plots.report import report_figures
from hilbridge.report import decode_log


def test_report_figures_rules(demo_logs: Callable[[str], Path]) -> None:
    data = decode_log(read_log(demo_logs(".blf")), None)
    figs = report_figures(data)
    assert sorted(figs) == [
        "errors.png",
        "observer.png",
        "path.png",
        "rejections.png",
        "wheels.png",
    ]
    for name, fig in figs.items():
        check_figure(fig, name)
    assert "paper's circle" in figs["path.png"]._suptitle.get_text()
    assert "(14)-(15)" in figs["observer.png"]._supxlabel.get_text()


def test_zero_errors_are_left_out_and_counted(demo_logs: Callable[[str], Path]) -> None:
    data = decode_log(read_log(demo_logs(".blf")), None)
    data.status["error"][:5] = [0.0] * 5  # as sent when below ControllerStatus.Error's step
    fig = report_figures(data)["errors.png"]
    check_figure(fig, "errors.png")
    norm_axes = fig.axes[1]
    ctl = next(ln for ln in norm_axes.get_lines() if "ControllerStatus" in ln.get_label())
    y = np.asarray(ctl.get_ydata(), dtype=float)
    zeros = int(np.sum(np.asarray(data.status["error"]) == 0))
    assert zeros >= 5 and int(np.isnan(y).sum()) == zeros
    assert f"{zeros} zero values not drawn" in ctl.get_label()


@pytest.mark.slow
def test_without_a_sidecar_no_reference_is_made_up(
    demo_logs: Callable[[str], Path], tmp_path: Path
) -> None:
    src = demo_logs(".asc")
    log = tmp_path / "foreign.asc"
    log.write_bytes(src.read_bytes())  # no sidecar: a log from another tool
    data = decode_log(read_log(log), None)
    assert data.trajectory is None
    figs = report_figures(data)
    assert "errors.png" not in figs
    path = figs["path.png"]
    assert "reference unknown" in path._suptitle.get_text()
    assert not [ln for ln in path.axes[0].get_lines() if "reference" in ln.get_label()]
    check_figure(path, "path.png")
