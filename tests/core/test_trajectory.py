"""Reference trajectories: analytic derivatives, the paper's circle."""

from __future__ import annotations

import math

import pytest

from hilbridge.core.params import TrajectorySpec
from hilbridge.core.trajectory import make_trajectory


@pytest.mark.parametrize(
    "spec",
    [
        TrajectorySpec(),
        TrajectorySpec(kind="circle", radius=1.5, speed=0.7, cx=1.0, cy=-1.0),
        TrajectorySpec(kind="figure_eight", radius=2.0, speed=1.0),
        TrajectorySpec(kind="straight_turn", radius=1.0, speed=1.0, straight_length=2.0),
    ],
)
def test_trajectory_derivatives_are_analytic(spec: TrajectorySpec) -> None:
    tr = make_trajectory(spec)
    h = 1e-5
    for t in (0.3, 1.7, 4.2, 9.9):
        r, rp, rm = tr.ref(t), tr.ref(t + h), tr.ref(t - h)
        assert r.dx == pytest.approx((rp.x - rm.x) / (2 * h), abs=1e-6)
        assert r.dy == pytest.approx((rp.y - rm.y) / (2 * h), abs=1e-6)
        assert r.ddx == pytest.approx((rp.dx - rm.dx) / (2 * h), abs=1e-5)
        assert r.ddy == pytest.approx((rp.dy - rm.dy) / (2 * h), abs=1e-5)


def test_paper_circle_is_section5() -> None:
    r = make_trajectory(TrajectorySpec()).ref(1.0)
    assert (r.x, r.y) == (2 * math.sin(1.0), 2 * math.cos(1.0))
    speed = math.hypot(r.dx, r.dy)
    assert speed == pytest.approx(2.0)


@pytest.mark.parametrize("kind", ["paper_circle", "circle", "figure_eight", "straight_turn"])
def test_positions_sample_the_reference(kind: str) -> None:
    traj = make_trajectory(TrajectorySpec(kind=kind))
    t = [0.0, 0.37, 5.0, 12.5]
    xy = traj.positions(t)
    assert xy.shape == (4, 2)
    assert [tuple(row) for row in xy] == [tuple(traj.ref(tk)[:2]) for tk in t]
    assert traj.positions([]).shape == (0, 2)
