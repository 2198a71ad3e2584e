"""4WIS wheel kinematics: exact rigid-body form, least-squares inverse, continuity."""

from __future__ import annotations

import math

from hypothesis import example, given
from hypothesis import strategies as st

from hilbridge.core.kinematics import (
    SPEED_EPS,
    body_twist_from_wheels,
    eq3_reverse_differential,
    nearest_equivalent,
    wheel_setpoints,
)
from hilbridge.core.params import Geometry

G = Geometry()
speeds = st.floats(-5.0, 5.0, allow_nan=False)
rates = st.floats(-6.0, 6.0, allow_nan=False)
geoms = st.builds(Geometry, l1=st.floats(0.1, 3.0), l2=st.floats(0.1, 3.0))


@example(v=1e-06, omega=1e-06, geometry=Geometry(l1=0.125, l2=0.25))  # found by hypothesis
@given(v=speeds, omega=rates, geometry=geoms)
def test_round_trip_twist_wheels_twist(v: float, omega: float, geometry: Geometry) -> None:
    w = wheel_setpoints(v, omega, geometry)
    v2, omega2 = body_twist_from_wheels([s for s, _ in w], [a for _, a in w], geometry)
    # a wheel whose ground speed is below SPEED_EPS is commanded to 0 (its direction is
    # undefined): its ground velocity is off by less than SPEED_EPS. The wheels sit
    # symmetrically at radius r = hypot(l1, l2) / 2, so the least-squares inverse is off by
    # at most SPEED_EPS in v (the mean of the x errors) and SPEED_EPS / r in omega.
    stood = [
        i
        for i, (a, b) in enumerate(geometry.wheel_positions)
        if math.hypot(v - omega * b, omega * a) < SPEED_EPS
    ]
    assert all(w[i][0] == 0.0 for i in stood)
    r = 0.5 * math.hypot(geometry.l1, geometry.l2)
    tol_v, tol_omega = (SPEED_EPS, SPEED_EPS / r) if stood else (0.0, 0.0)
    assert math.isclose(v2, v, abs_tol=tol_v + 1e-9)
    assert math.isclose(omega2, omega, abs_tol=tol_omega + 1e-9)


@given(v=speeds, omega=rates, prev=st.lists(st.floats(-1.5, 1.5), min_size=4, max_size=4))
def test_wheel_ground_velocity_is_rigid_body(v: float, omega: float, prev: list[float]) -> None:
    w = wheel_setpoints(v, omega, G, prev)
    for (a, b), (s, ang) in zip(G.wheel_positions, w, strict=True):
        assert abs(ang) <= math.pi / 2 + 1e-12
        assert math.isclose(s * math.cos(ang), v - omega * b, abs_tol=2e-6)
        assert math.isclose(s * math.sin(ang), omega * a, abs_tol=2e-6)


def test_straight_ahead_and_reverse_flip_speed_not_steering() -> None:
    fwd = wheel_setpoints(1.0, 0.0, G)
    rev = wheel_setpoints(-1.0, 0.0, G)
    assert all(s == 1.0 and a == 0.0 for s, a in fwd)
    assert all(s == -1.0 and abs(a) < 1e-12 for s, a in rev)


def test_turning_in_place_steers_tangentially() -> None:
    w = wheel_setpoints(0.0, 1.0, G)
    r = math.hypot(0.35, 0.2)
    for s, _a in w:
        assert math.isclose(abs(s), r)
    # front-left wheel moves in -x,+y: its velocity (-0.2, 0.35) folds to a forward angle
    assert math.isclose(math.tan(w[0][1]), 0.35 / -0.2)


def test_reversing_flips_speed_and_keeps_steering_continuous() -> None:
    # ground velocity direction sweeping behind the wheel (100..260 deg): no steering past
    # +-90 deg, the speed turns negative and the angle moves in small steps
    prev = None
    for deg in range(100, 261, 2):
        th = math.radians(deg)
        s, a = nearest_equivalent(1.0, th, prev)
        assert s == -1.0 and abs(a) < math.pi / 2
        assert math.isclose(s * math.cos(a), math.cos(th), abs_tol=1e-12)
        assert math.isclose(s * math.sin(a), math.sin(th), abs_tol=1e-12)
        if prev is not None:
            assert abs(a - prev) < math.radians(2.01)
        prev = a


def test_at_ninety_degrees_the_side_of_the_previous_angle_wins() -> None:
    s, a = nearest_equivalent(1.0, math.pi / 2, -1.4)
    assert (s, a) == (-1.0, -math.pi / 2)
    s, a = nearest_equivalent(1.0, math.pi / 2, 1.4)
    assert (s, a) == (1.0, math.pi / 2)


def test_standstill_holds_previous_angle() -> None:
    w = wheel_setpoints(0.0, 0.0, G, (0.1, -0.2, 0.3, -0.4))
    assert [a for _, a in w] == [0.1, -0.2, 0.3, -0.4]
    assert all(s == 0.0 for s, _ in w)


def test_least_squares_averages_inconsistent_wheels() -> None:
    # one wheel disagrees: the fit is between, not equal to any single wheel
    v, omega = body_twist_from_wheels([1.0, 1.0, 1.0, 1.4], [0.0] * 4, G)
    assert math.isclose(v, 1.1)
    assert omega != 0.0


def test_eq3_documented_alternative() -> None:
    v_in, v_out, w_in, w_out = eq3_reverse_differential(1.0, 0.5, 0.0, G)
    assert (v_in, v_out, w_in, w_out) == (1.0, 1.0, 0.5, 0.5)
    v_in, v_out, _, _ = eq3_reverse_differential(1.0, 0.5, 0.3, G)
    assert v_in < 1.0 < v_out
