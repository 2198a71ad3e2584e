"""Unicycle plant (RK4) and compensator."""

from __future__ import annotations

import math

import pytest

from hilbridge.core.plant import Unicycle, UnicycleState, compensator_step


def test_unicycle_rk4_matches_exact_arc() -> None:
    s = Unicycle().step(UnicycleState(0.0, 0.0, 0.0), 1.0, 0.5, 2.0, 20)
    assert s.x == pytest.approx(math.sin(1.0) / 0.5, abs=1e-7)
    assert s.y == pytest.approx((1 - math.cos(1.0)) / 0.5, abs=1e-7)
    assert s.beta == pytest.approx(1.0)


def test_compensator_floor_and_ceiling() -> None:
    assert compensator_step(1.0, 2.0, 0.1, 0.1, 5.0) == pytest.approx(1.2)
    assert compensator_step(0.2, -10.0, 0.1, 0.1, 5.0) == 0.1  # Assumption 2
    assert compensator_step(4.9, 10.0, 0.1, 0.1, 5.0) == 5.0
