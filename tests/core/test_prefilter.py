"""Kalman prefilter: constant position, motion model without lag."""

from __future__ import annotations

import math

import pytest

from hilbridge.core.params import PrefilterParams
from hilbridge.core.prefilter import Prefilter


@pytest.mark.parametrize("model", ["motion", "cv", "none"])
def test_prefilter_constant_position_and_motion(model: str) -> None:
    pf = Prefilter(PrefilterParams(model=model))
    pf.reset(1.0, 2.0)
    for _ in range(20):
        pf.predict(0.01, 0.0, 0.0)
        x, y = pf.update(1.0, 2.0)
    assert (x, y) == pytest.approx((1.0, 2.0))


def test_motion_prefilter_follows_model_displacement_without_lag() -> None:
    pf = Prefilter(PrefilterParams(model="motion"))
    cv = Prefilter(PrefilterParams(model="cv"))
    pf.reset(2.0, 0.0)
    cv.reset(2.0, 0.0)
    worst_pf = worst_cv = 0.0
    for k in range(1, 400):  # circle of radius 2 at 2 rad/s... model displacement exact
        t0, t1 = (k - 1) * 0.01, k * 0.01
        dx, dy = 2 * (math.cos(t1) - math.cos(t0)), 2 * (math.sin(t1) - math.sin(t0))
        zx, zy = 2 * math.cos(t1), 2 * math.sin(t1)
        pf.predict(0.01, dx, dy)
        cv.predict(0.01, dx, dy)
        x, y = pf.update(zx, zy)
        xc, yc = cv.update(zx, zy)
        worst_pf = max(worst_pf, math.hypot(x - zx, y - zy))
        if k > 200:
            worst_cv = max(worst_cv, math.hypot(xc - zx, yc - zy))
    assert worst_pf < 1e-12
    assert worst_cv > 1e-3  # constant velocity lags on the curve


@pytest.mark.parametrize("model", ["motion", "cv", "none"])
def test_shift_moves_the_estimate_and_keeps_the_covariance(model: str) -> None:
    a, b = Prefilter(PrefilterParams(model=model)), Prefilter(PrefilterParams(model=model))
    for pf in (a, b):
        pf.reset(1.0, 2.0)
        pf.predict(0.01, 0.02, 0.0)
    a.shift(0.5, -0.25)
    assert (a.x, a.y) == pytest.approx((b.x + 0.5, b.y - 0.25), rel=1e-15)
    # the same gain: the update moves both by the same fraction of their innovations
    xa, ya = a.update(1.5 + 0.5, 2.0 - 0.25)
    xb, yb = b.update(1.5, 2.0)
    assert (xa - 0.5, ya + 0.25) == pytest.approx((xb, yb), rel=1e-12)
