"""Control laws: DFL inversion, SMC = DFL + sliding term, PID clamping."""

from __future__ import annotations

import math

import pytest

from hilbridge.core.controllers import PidLaw, SmcLaw, dfl_inverse
from hilbridge.core.params import Limits, PidParams, SmcParams
from hilbridge.core.trajectory import RefPoint


def test_dfl_inverse_inverts_theta_hat() -> None:
    lim = Limits()
    b, zeta = 0.4, 1.5
    f, omega, limited = dfl_inverse(0.3, -0.2, math.sin(b), math.cos(b), zeta, lim)
    # Theta (7) times U gives xi back
    assert math.cos(b) * f - zeta * math.sin(b) * omega == pytest.approx(0.3)
    assert math.sin(b) * f + zeta * math.cos(b) * omega == pytest.approx(-0.2)
    assert not limited


def test_dfl_inverse_near_singular_and_limits() -> None:
    lim = Limits(f_max=2.0, omega_max=1.0, theta_min=0.3)
    for p3, p4 in ((0.0, 0.0), (1e-9, -1e-9), (math.nan, 0.5), (0.01, 0.02)):
        f, omega, limited = dfl_inverse(100.0, -50.0, p3, p4, 0.1, lim)
        assert limited and abs(f) <= 2.0 and abs(omega) <= 1.0
        assert math.isfinite(f) and math.isfinite(omega)


def test_smc_is_dfl_plus_sliding_term() -> None:
    ref = RefPoint(0.0, 2.0, 2.0, 0.0, 0.0, -2.0)
    args = (0.01, 0.5, 1.5, 0.1, 0.9, 2.0, ref)
    sx = SmcLaw(SmcParams(), sliding=True).xi(*args)
    dx = SmcLaw(SmcParams(), sliding=False).xi(*args)
    p = SmcParams()
    s_x = (2.0 * 0.9 - 2.0) + p.k1 * 0.5
    s_y = (2.0 * 0.1 - 0.0) + p.k2 * (1.5 - 2.0)
    assert sx[0] - dx[0] == pytest.approx(-(1 + p.d1) * math.tanh(s_x))
    assert sx[1] - dx[1] == pytest.approx(-(1 + p.d2) * math.tanh(s_y))
    # erratum 3: xi_2 uses e_y', s_y
    assert dx[1] == pytest.approx(-2.0 - p.k2 * (2.0 * 0.1) - p.k4 * s_y)


def test_pid_integral_is_clamped() -> None:
    law = PidLaw(PidParams(i_max=0.5))
    ref = RefPoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(1000):
        xi1, _ = law.xi(0.01, 10.0, 0.0, 0.0, 1.0, 1.0, ref)
    assert xi1 == pytest.approx(-9.0 * 10.0 - 2.0 * 0.5)
