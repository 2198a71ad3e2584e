"""The observer's three forms, one sample at a time, against the module docstring's equations.

tests/core/test_observer.py checks decay rates and closed-loop figures; here each update is
computed by hand from the equations (15), the corrected (14) with erratum 2, the exact
rotation and the paper-literal form, so a wrong sign, gain time or pairing fails at once.
"""

from __future__ import annotations

import math

import pytest

from hilbridge.core.observer import P_CLAMP, RobustObserver, arc_displacement
from hilbridge.core.params import ObserverParams

L_O, L_A, L_N = 1.1, 0.2, 0.7


def gain(t: float) -> float:
    """(15)."""
    return (L_O - L_A) * math.exp(-L_N * t) + L_A


def l_dot(t: float) -> float:
    """Erratum 2."""
    return -L_N * (L_O - L_A) * math.exp(-L_N * t)


def test_gain_before_zero_is_the_gain_at_zero() -> None:
    obs = RobustObserver(ObserverParams())
    assert obs.gain(-3.0) == obs.gain(0.0) == pytest.approx(L_O)
    assert obs.gain_dot(-3.0) == obs.gain_dot(0.0) == pytest.approx(-L_N * (L_O - L_A))
    assert obs.gain(2.0) == pytest.approx(gain(2.0), rel=1e-15)
    assert obs.gain_dot(2.0) == pytest.approx(l_dot(2.0), rel=1e-15)


@pytest.mark.parametrize("omega", [0.5e-4 / 0.05, 0.99e-4 / 0.05, 1.01e-4 / 0.05, 1.3, -2.0])
def test_arc_displacement_is_the_exact_integral(omega: float) -> None:
    """Both branches (series for |omega dt| < 1e-4, closed form above) to 1e-11."""
    p3, p4, zeta, dt = 0.6, 0.8, 1.7, 0.05
    th = omega * dt
    # exact, without cancellation: (1 - cos th) = 2 sin^2(th / 2)
    s_w = math.sin(th) / omega
    c_w = 2.0 * math.sin(0.5 * th) ** 2 / omega
    want = (
        zeta * (p4 * s_w - p3 * c_w),
        zeta * (p3 * s_w + p4 * c_w),
        p3 * math.cos(th) + p4 * math.sin(th),
        p4 * math.cos(th) - p3 * math.sin(th),
    )
    assert arc_displacement(p3, p4, zeta, omega, dt) == pytest.approx(want, rel=1e-11, abs=1e-17)


def test_arc_displacement_straight_and_negative() -> None:
    assert arc_displacement(0.6, 0.8, 2.0, 0.0, 0.1) == pytest.approx((0.16, 0.12, 0.6, 0.8))
    dx, dy, p3, p4 = arc_displacement(0.0, 1.0, 1.0, -math.pi / 2, 1.0)  # quarter turn right
    assert (dx, dy) == pytest.approx((2 / math.pi, -2 / math.pi))
    assert (p3, p4) == pytest.approx((-1.0, 0.0), abs=1e-15)


def test_reset_and_coast_exact() -> None:
    obs = RobustObserver(ObserverParams(p3_0=0.3, p4_0=-0.4))
    obs.p3 = obs.p4 = 9.0
    obs.reset(1.5, 2.0, -1.0)
    assert (obs.p3, obs.p4) == (0.3, -0.4)
    assert obs.predicted_position == (2.0, -1.0)
    obs.predict(2.0, 0.0, 0.1)
    assert obs.predicted_position == pytest.approx((2.0 - 0.08, -1.0 + 0.06))
    assert obs.coast() == (0.3, -0.4)  # no measurement: the prediction stands
    obs.predict(2.0, 0.0, 0.1)  # from the predicted position, not the last measured
    assert obs.predicted_position == pytest.approx((2.0 - 0.16, -1.0 + 0.12))


def test_exact_predict_and_correct_one_sample() -> None:
    """Rotate by omega dt, then p3 += l(t) (y - y_pred), p4 += l(t) (x - x_pred), t after."""
    obs = RobustObserver(ObserverParams())
    obs.reset(0.5, 1.0, 2.0)
    zeta, omega, dt = 1.5, 0.8, 0.01
    dx, dy = obs.predict(zeta, omega, dt)
    wdx, wdy, p3, p4 = arc_displacement(0.0, 1.0, zeta, omega, dt)
    assert (dx, dy) == (wdx, wdy) and (obs.p3, obs.p4) == (p3, p4)
    assert obs.predicted_position == (1.0 + dx, 2.0 + dy)
    x, y = 1.0 + dx + 0.003, 2.0 + dy - 0.002
    got = obs.correct(x, y)
    k = gain(0.5 + dt)
    assert got == pytest.approx((p3 + k * -0.002, p4 + k * 0.003), rel=1e-12)
    assert (obs.p3, obs.p4) == got
    # the next prediction starts from the measurement
    obs.predict(zeta, 0.0, dt)
    assert obs.predicted_position == pytest.approx(
        (x + zeta * got[1] * dt, y + zeta * got[0] * dt), rel=1e-12
    )


def test_euler_predict_and_correct_one_sample() -> None:
    """p_bar += dt (+-omega p_hat - l zeta p_hat - l' p), l at the start; p_hat = p_bar + l p."""
    obs = RobustObserver(ObserverParams(discretisation="euler", p3_0=0.1, p4_0=0.9))
    t0, px, py = 0.4, 1.0, -2.0
    obs.reset(t0, px, py)
    p3_bar, p4_bar = 0.1 - gain(t0) * py, 0.9 - gain(t0) * px  # reset: p_hat = p_bar + l p
    zeta, omega, dt = 2.0, 0.5, 0.02
    dx, dy = obs.predict(zeta, omega, dt)
    assert (dx, dy) == pytest.approx((zeta * 0.9 * dt, zeta * 0.1 * dt), rel=1e-15)
    p3_bar += dt * (omega * 0.9 - gain(t0) * zeta * 0.1 - l_dot(t0) * py)
    p4_bar += dt * (-omega * 0.1 - gain(t0) * zeta * 0.9 - l_dot(t0) * px)
    x, y = 1.05, -1.97
    got = obs.correct(x, y)
    k = gain(t0 + dt)
    assert got == pytest.approx((p3_bar + k * y, p4_bar + k * x), rel=1e-12)
    # Euler's coast corrects with the predicted position
    pred = obs.predicted_position
    twin = RobustObserver(ObserverParams(discretisation="euler", p3_0=0.1, p4_0=0.9))
    twin.reset(t0, px, py)
    twin.predict(zeta, omega, dt)
    twin.correct(x, y)
    obs.predict(zeta, omega, dt)
    twin.predict(zeta, omega, dt)
    assert obs.coast() == twin.correct(*twin.predicted_position)
    assert pred == pytest.approx((px + dx, py + dy))


def test_literal_form_as_printed() -> None:
    """(14) as printed: p3 from p_x, p4_hat = -p4_bar + l p_y, no l' term (always Euler)."""
    obs = RobustObserver(ObserverParams(form="literal", p3_0=0.2, p4_0=0.7))
    t0, px, py = 0.3, 0.5, 1.5
    obs.reset(t0, px, py)
    p3_bar, p4_bar = 0.2 - gain(t0) * px, gain(t0) * py - 0.7
    zeta, omega, dt = 1.0, -0.4, 0.01
    obs.predict(zeta, omega, dt)
    p3_bar += dt * (omega * 0.7 - gain(t0) * zeta * 0.2)
    p4_bar += dt * (-omega * 0.2 - gain(t0) * zeta * 0.7)
    got = obs.correct(0.52, 1.49)
    k = gain(t0 + dt)
    assert got == pytest.approx((p3_bar + k * 0.52, -p4_bar + k * 1.49), rel=1e-12)


@pytest.mark.parametrize("form", ["corrected", "literal"])
@pytest.mark.parametrize("disc", ["exact", "euler"])
def test_estimates_are_clamped_and_nan_is_zero(form: str, disc: str) -> None:
    obs = RobustObserver(ObserverParams(form=form, discretisation=disc))
    obs.reset(0.0, 0.0, 0.0)
    obs.predict(1.0, 0.0, 0.01)
    p3, p4 = obs.correct(1e9, -1e9)
    assert abs(p3) == P_CLAMP or abs(p4) == P_CLAMP
    assert abs(p3) <= P_CLAMP and abs(p4) <= P_CLAMP
    obs.predict(1.0, 0.0, 0.01)
    assert obs.correct(math.nan, math.nan) == (0.0, 0.0)


def test_exact_clamp_on_predict() -> None:
    obs = RobustObserver(ObserverParams())
    obs.reset(0.0, 0.0, 0.0)
    obs.p3, obs.p4 = 150.0, -150.0
    obs.predict(1.0, 0.0, 0.01)
    assert (obs.p3, obs.p4) == (P_CLAMP, -P_CLAMP)
    obs.p3, obs.p4 = 99.0, -99.0
    obs.predict(1.0, 0.0, 0.01)
    assert (obs.p3, obs.p4) == (99.0, -99.0)


def test_sub_steps_of_one_interval_add_up() -> None:
    """Two predicts before a correction are one interval in two steps (the braking model's
    sub-steps after a stop): the predicted position has both displacements. (It kept only
    the last one, and the first correction after a stop read the braking distance as a
    heading error.)"""
    whole, halves = RobustObserver(ObserverParams()), RobustObserver(ObserverParams())
    for obs in (whole, halves):
        obs.reset(0.0, 1.0, 2.0)
    dx, dy = whole.predict(1.5, 0.0, 0.02)
    a = halves.predict(1.5, 0.0, 0.01)
    b = halves.predict(1.5, 0.0, 0.01)
    assert (a[0] + b[0], a[1] + b[1]) == pytest.approx((dx, dy), rel=1e-12)
    assert halves.predicted_position == pytest.approx(whole.predicted_position, rel=1e-12)
    assert halves.predicted_position == pytest.approx((1.0 + dx, 2.0 + dy), rel=1e-12)
    # a correction closes the interval: the next one starts from the corrected position
    halves.correct(1.0 + dx, 2.0 + dy)
    c = halves.predict(1.5, 0.0, 0.01)
    assert halves.predicted_position == pytest.approx((1.0 + dx + c[0], 2.0 + dy + c[1]))


@pytest.mark.parametrize("form", ["exact", "euler", "literal"])
def test_a_shift_is_not_heading_information(form: str) -> None:
    """shift(d) then correct(prediction + d): the estimates are those of correct(prediction)."""
    params = (
        ObserverParams(form="literal")
        if form == "literal"
        else ObserverParams(discretisation=form, p3_0=0.1, p4_0=0.9)
    )
    shifted, plain = RobustObserver(params), RobustObserver(params)
    for obs in (shifted, plain):
        obs.reset(0.3, 1.0, 2.0)
        obs.predict(1.5, 0.4, 0.01)
    x, y = plain.predicted_position
    want = plain.correct(x + 0.001, y - 0.002)
    shifted.shift(0.03, -0.02)
    assert shifted.predicted_position == pytest.approx((x + 0.03, y - 0.02), rel=1e-12)
    assert shifted.correct(x + 0.031, y - 0.022) == pytest.approx(want, rel=1e-9, abs=1e-12)


def test_turn_rotates_the_estimate() -> None:
    obs = RobustObserver(ObserverParams(p3_0=0.6, p4_0=0.8))
    obs.reset(0.0, 0.0, 0.0)
    obs.turn(0.1)  # heading + 0.1 rad: (sin, cos) of beta + 0.1
    beta = math.atan2(0.6, 0.8) + 0.1
    assert (obs.p3, obs.p4) == pytest.approx((math.sin(beta), math.cos(beta)), rel=1e-12)
