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


@pytest.mark.parametrize("zeta", [1.0, 1.6])
def test_literal_form_as_printed(zeta: float) -> None:
    """(14) as printed: p3 from p_x, p4_hat = -p4_bar + l p_y, no l' term (always Euler)."""
    obs = RobustObserver(ObserverParams(form="literal", p3_0=0.2, p4_0=0.7))
    t0, px, py = 0.3, 0.5, 1.5
    obs.reset(t0, px, py)
    p3_bar, p4_bar = 0.2 - gain(t0) * px, gain(t0) * py - 0.7
    omega, dt = -0.4, 0.01  # zeta 1.6: l zeta told from l / zeta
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


@pytest.mark.parametrize("th", [0.5e-4, 0.99e-4, -0.99e-4])
def test_arc_displacement_series_to_the_last_bits(th: float) -> None:
    """The series branch (|omega dt| < 1e-4) alone: heading along x, so dx = zeta sin(th)/w
    and dy = zeta (1 - cos th)/w = zeta 2 sin^2(th/2)/w, each to 1e-13 (the series' error
    is th^4/360 relative, ~3e-19; a wrong coefficient of its th^2 term is >= 1e-11)."""
    zeta, dt = 1.7, 0.05
    omega = th / dt
    th = omega * dt  # as arc_displacement forms it
    dx, dy, p3, p4 = arc_displacement(0.0, 1.0, zeta, omega, dt)
    # abs=0: dy is ~4e-6 m, within approx's default absolute tolerance (1e-12) of anything
    assert dx == pytest.approx(zeta * math.sin(th) / omega, rel=1e-13, abs=0.0)
    assert dy == pytest.approx(zeta * 2.0 * math.sin(0.5 * th) ** 2 / omega, rel=1e-13, abs=0.0)
    assert (p3, p4) == (math.sin(th), math.cos(th))


def _euler_after_one_sample(form: str) -> tuple[RobustObserver, float, float]:
    params = (
        ObserverParams(form="literal", p3_0=0.2, p4_0=0.7)
        if form == "literal"
        else ObserverParams(discretisation="euler", p3_0=0.1, p4_0=0.9)
    )
    obs = RobustObserver(params)
    obs.reset(0.3, 0.7, -1.9)
    obs.predict(1.5, 0.4, 0.01)
    x, y = 0.72, -1.88
    obs.correct(x, y)
    return obs, x, y


@pytest.mark.parametrize("form", ["euler", "literal"])
def test_turn_and_restart_gain_keep_p_hat_in_the_euler_forms(form: str) -> None:
    """The Euler forms store p_bar = p_hat - l p: after turn() or restart_gain() (l back to
    l_o) a correction at the same sample's position must give back that very p_hat."""
    obs, x, y = _euler_after_one_sample(form)
    before = (obs.p3, obs.p4)
    obs.turn(0.1)
    c, s = math.cos(0.1), math.sin(0.1)
    turned = (before[0] * c + before[1] * s, before[1] * c - before[0] * s)
    assert (obs.p3, obs.p4) == pytest.approx(turned, rel=1e-15)
    assert obs.correct(x, y) == pytest.approx(turned, rel=1e-12)
    obs.restart_gain()
    assert obs.correct(x, y) == pytest.approx(turned, rel=1e-12)


def test_restart_gain_starts_the_schedule_again_at_the_current_sample() -> None:
    """(15) with t counted from the restart: l = l_o at once, l_o - l_a decaying after."""
    obs = RobustObserver(ObserverParams())
    obs.reset(0.3, 0.7, -1.9)
    obs.predict(1.5, 0.4, 0.01)
    obs.correct(0.72, -1.88)  # the sample at t = 0.31
    assert obs.gain(0.31) == pytest.approx(gain(0.31), rel=1e-15)
    obs.restart_gain()
    for tau in (0.0, 0.01, 0.5):
        assert obs.gain(0.31 + tau) == pytest.approx(gain(tau), rel=1e-12)
        assert obs.gain_dot(0.31 + tau) == pytest.approx(l_dot(tau), rel=1e-12)
    assert obs.gain(0.0) == pytest.approx(L_O)  # before the restart: as at the restart


def test_exact_correct_after_restart_uses_the_restarted_gain() -> None:
    obs = RobustObserver(ObserverParams())
    obs.reset(0.3, 0.7, -1.9)
    obs.predict(1.5, 0.4, 0.01)
    obs.correct(0.72, -1.88)
    obs.restart_gain()
    obs.predict(1.5, 0.4, 0.01)
    p3, p4 = obs.p3, obs.p4
    x, y = obs.predicted_position
    k = gain(0.01)  # one sample after the restart at t = 0.31
    got = obs.correct(x + 0.003, y - 0.002)
    assert got == pytest.approx((p3 + k * -0.002, p4 + k * 0.003), rel=1e-12)


def test_euler_predict_after_restart_uses_the_restarted_l_dot() -> None:
    """Euler's -l' p term: l'(t) counts from the restart (erratum 2)."""
    obs, x, y = _euler_after_one_sample("euler")
    obs.restart_gain()
    p3, p4 = obs.p3, obs.p4
    p3_bar, p4_bar = p3 - L_O * y, p4 - L_O * x  # l = l_o at the restart
    zeta, omega, dt = 1.5, 0.4, 0.01
    obs.predict(zeta, omega, dt)
    p3_bar += dt * (omega * p4 - L_O * zeta * p3 - l_dot(0.0) * y)
    p4_bar += dt * (-omega * p3 - L_O * zeta * p4 - l_dot(0.0) * x)
    got = obs.correct(x + 0.01, y - 0.02)
    k = gain(dt)
    assert got == pytest.approx((p3_bar + k * (y - 0.02), p4_bar + k * (x + 0.01)), rel=1e-12)


def test_sub_steps_add_up_in_both_axes() -> None:
    """As test_sub_steps_of_one_interval_add_up, heading off both axes and turning: the y
    displacements add up as the x ones do."""
    params = ObserverParams(p3_0=0.6, p4_0=0.8)
    whole, halves = RobustObserver(params), RobustObserver(params)
    for obs in (whole, halves):
        obs.reset(0.0, 1.0, 2.0)
    dx, dy = whole.predict(1.5, 0.5, 0.02)
    a = halves.predict(1.5, 0.5, 0.01)
    b = halves.predict(1.5, 0.5, 0.01)
    assert dy > 0.01 and (a[1] + b[1]) == pytest.approx(dy, rel=1e-12)
    assert halves.predicted_position == pytest.approx((1.0 + dx, 2.0 + dy), rel=1e-12)


@pytest.mark.parametrize("form", ["exact", "euler", "literal"])
def test_a_new_observer_is_one_reset_at_the_origin_at_zero(form: str) -> None:
    """Before any reset: t = 0, position (0, 0), the initial estimates, and (Euler forms)
    p_bar consistent with them, so the same samples give the same estimates. (The Euler
    forms started with p_bar = 0, i.e. p_hat = 0 at the first correction whatever p3_0.)"""
    params = (
        ObserverParams(form="literal", p3_0=0.2, p4_0=0.7)
        if form == "literal"
        else ObserverParams(discretisation=form, p3_0=0.6, p4_0=0.8)
    )
    new, reset = RobustObserver(params), RobustObserver(params)
    reset.p3 = reset.p4 = 5.0
    reset.reset(0.0, 0.0, 0.0)
    assert (new.p3, new.p4) == (params.p3_0, params.p4_0)
    assert new.predicted_position == (0.0, 0.0)
    assert new.gain(0.0) == pytest.approx(L_O)
    for obs in (new, reset):
        obs.predict(1.5, 0.4, 0.01)
    assert new.predicted_position == reset.predicted_position
    assert new.correct(0.016, 0.009) == reset.correct(0.016, 0.009)
    assert new.coast() == reset.coast()
    assert new.predict(1.0, 0.0, 0.01) == reset.predict(1.0, 0.0, 0.01)
