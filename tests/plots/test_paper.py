"""hilbridge.plots.paper: the sim figures follow the figure rules (tests/figure_checks.py)."""

from __future__ import annotations

from typing import Any

import pytest
from figure_checks import check_figure

from hilbridge.core.params import ControllerParams, NoiseParams, SimParams, TrajectorySpec
from hilbridge.core.simulate import simulate
from hilbridge.plots.paper import paper_figure_set, run_figure


@pytest.fixture(scope="module")
def results() -> dict[tuple[str, str], Any]:
    out = {}
    for ctrl in ("smc", "pid"):
        for noise in ("none", "slow", "fast"):
            sp = SimParams(
                duration=2.0,
                controller=ControllerParams(controller=ctrl),
                noise=NoiseParams(kind=noise),
            )
            out[(ctrl, noise)] = simulate(sp)
    return out


def test_run_figure_rules(results: dict[tuple[str, str], Any]) -> None:
    for res in results.values():
        check_figure(run_figure(res), "sim --plot")


def test_run_figure_names_the_trajectory() -> None:
    sp = SimParams(
        duration=1.0, controller=ControllerParams(trajectory=TrajectorySpec(kind="figure_eight"))
    )
    fig = run_figure(simulate(sp))
    assert "figure eight" in fig._suptitle.get_text()


def test_paper_figures_rules(results: dict[tuple[str, str], Any]) -> None:
    figs = paper_figure_set(results)
    assert sorted(figs) == [
        "fig02_path_none.png",
        "fig03_estimation_none.png",
        "fig04_estimation_slow.png",
        "fig05_convergence_slow.png",
        "fig06_path_slow.png",
        "fig07_estimation_fast.png",
        "fig08_convergence_fast.png",
        "fig09_path_fast.png",
        "fig10_error_x_comparison.png",
        "fig11_error_y_comparison.png",
    ]
    for name, fig in figs.items():
        check_figure(fig, name)
    # the equations of the estimation figures are in their caption, not their title
    for name in ("fig03_estimation_none.png", "fig07_estimation_fast.png"):
        assert "(14)-(15)" in figs[name]._supxlabel.get_text()
