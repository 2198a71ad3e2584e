"""hilbridge.plots.run: the demo's figure follows the figure rules (tests/figure_checks.py)."""

from __future__ import annotations

import numpy as np
import pytest
from figure_checks import check_figure

from hilbridge.core.params import ControllerParams, TrajectorySpec
from hilbridge.core.safety import ControllerState
from hilbridge.core.trajectory import make_trajectory
from hilbridge.nodes.runner import RunConfig, RunResult, run_in_process
from hilbridge.plots.run import run_figure


@pytest.fixture(scope="module")
def result() -> RunResult:
    cfg = RunConfig(
        controller=ControllerParams(trajectory=TrajectorySpec(kind="figure_eight")),
        duration=2.0,
        bus={"interface": "virtual", "channel": "test-plots-run"},
    )
    return run_in_process(cfg)


def test_run_figure_rules_and_trajectory_in_the_title(result: RunResult) -> None:
    fig = run_figure(result)
    check_figure(fig, "demo")
    assert "figure eight" in fig._suptitle.get_text()


def test_controller_state_has_its_own_axis(result: RunResult) -> None:
    fig = run_figure(result)
    names = [s.name for s in sorted(ControllerState)]
    state_axes = [ax for ax in fig.axes if [t.get_text() for t in ax.get_yticklabels()] == names]
    assert len(state_axes) == 1
    (state,) = state_axes
    assert len(state.get_lines()) == 1  # the state alone, not on the error axis
    error = next(ax for ax in fig.axes if ax.get_yscale() == "log")
    assert error is not state and error.get_position().y0 > state.get_position().y1 - 1e-9
    assert all(len(ln.get_xdata()) > 2 for ln in error.get_lines()[:1])


def test_reference_on_top_of_the_robot_path(result: RunResult) -> None:
    fig = run_figure(result)
    path = next(ax for ax in fig.axes if ax.get_title() == "path")
    by_label = {ln.get_label(): ln for ln in path.get_lines()}
    assert by_label["reference"].get_zorder() > by_label["robot (true)"].get_zorder()
    assert by_label["reference"].get_linestyle() != "-"  # dashed: the robot shows between


def test_zero_error_is_not_drawn_at_a_floor(result: RunResult) -> None:
    # the robot's first sample put exactly on the reference: that exact-zero error must be
    # left out of the log axis, not drawn at a made-up floor
    history = result.robot.history
    assert history is not None
    row = history.row(0)  # a view: the plot reads the history's columns
    first = row.copy()
    jx, jy = history.columns.index("x"), history.columns.index("y")
    xr, yr = make_trajectory(result.controller.params.trajectory).ref(row[0])[:2]
    row[jx], row[jy] = xr, yr
    try:
        fig = run_figure(result)
    finally:
        row[:] = first
    error = next(ax for ax in fig.axes if ax.get_yscale() == "log")
    line = error.get_lines()[0]
    y = np.asarray(line.get_ydata(), dtype=float)
    assert np.isnan(y[0]) and np.isfinite(y[1:]).all()
    assert "1 exact zeros not drawn" in line.get_label()
    check_figure(fig, "demo with a zero error")
