"""The drive-unit model one step at a time, against its docstring (issue 16).

tests/core/test_drive.py checks responses over many steps with tolerances; these check single
steps exactly: the lag integrated over dt, the acceleration clamp, the servo step, the
watchdog at its timeout, the brake ramp, the flags, so an off-by-one or a wrong sign fails.
"""

from __future__ import annotations

import math

import pytest

from hilbridge.core.drive import DriveParams, DriveState, DriveUnitModel, RobotParams
from hilbridge.core.params import ControllerParams

PERIOD = 0.01


def unit(**kw: object) -> DriveUnitModel:
    return DriveUnitModel(DriveParams(**kw), PERIOD)  # type: ignore[arg-type]


def test_defaults_are_the_documented_ones() -> None:
    p = DriveParams()
    assert (p.tau_speed, p.accel_max, p.speed_max, p.steer_rate_max) == (0.05, 6.0, 5.0, 8.0)
    assert (p.steer_angle_max, p.watchdog_periods, p.brake_decel, p.ideal) == (
        math.pi / 2,
        3.0,
        5.0,
        False,
    )
    r = RobotParams()
    assert (r.x0, r.y0, r.beta0, r.substeps) == (3.0, 1.0, math.pi / 4, 10)
    assert ControllerParams().rate_hz == 100.0  # the one sensor rate: 10 ms periods
    u = DriveUnitModel(p, 0.02)
    assert u.timeout == pytest.approx(0.06) and u.command_period == 0.02


def test_one_lag_step_is_exact_and_clamped_by_the_acceleration() -> None:
    u = unit(tau_speed=0.05, accel_max=100.0)
    u.command(0.0, 2.0, 0.0)
    s = u.step(0.0, 0.01)
    assert s.speed == pytest.approx(2.0 * (1 - math.exp(-0.2)), rel=1e-14)
    slow = unit(tau_speed=0.05, accel_max=3.0)
    slow.command(0.0, 2.0, 0.0)
    assert slow.step(0.0, 0.01).speed == pytest.approx(0.03, rel=1e-14)  # 3 m/s^2 * 10 ms
    back = unit(tau_speed=0.0, accel_max=3.0)
    back.command(0.0, -2.0, 0.0)
    assert back.step(0.0, 0.01).speed == pytest.approx(-0.03, rel=1e-14)
    instant = unit(tau_speed=0.0, accel_max=1e9)
    instant.command(0.0, -1.25, 0.0)
    assert instant.step(0.0, 0.01).speed == -1.25


def test_servo_moves_at_most_rate_dt_and_lands_exactly() -> None:
    u = unit(steer_rate_max=2.0)
    u.command(0.0, 0.0, 0.05)
    assert u.step(0.0, 0.01).angle == pytest.approx(0.02)
    assert u.step(0.01, 0.01).angle == pytest.approx(0.04)
    assert u.step(0.02, 0.01).angle == 0.05  # the last step lands on the target
    u.command(0.03, 0.0, -0.05)
    assert u.step(0.03, 0.01).angle == pytest.approx(0.03)


def test_commands_are_clamped_and_flagged() -> None:
    u = unit(speed_max=5.0, steer_angle_max=1.0, ideal=True)
    assert u.command(0.0, 7.0, -2.0)
    s = u.step(0.0, 0.01)
    assert (s.speed, s.angle, s.limit) == (5.0, -1.0, True)
    u.command(0.01, -7.0, 2.0)
    assert (u.cmd_speed, u.cmd_angle, u.limit) == (-5.0, 1.0, True)
    u.command(0.02, 5.0, 1.0)  # exactly at the limits: not flagged
    assert not u.limit and u.state.limit is False
    u.command(0.03, 5.0 + 1e-9, 0.0)
    assert u.limit


def test_state_reports_every_flag() -> None:
    u = unit(ideal=True)
    assert u.state == DriveState(0.0, 0.0, False, False, False, False)
    u.command(0.0, 1.0, 0.2)
    assert u.step(0.0, 0.01) == DriveState(1.0, 0.2, True, False, False, False)
    assert u.running
    u.command(0.01, 1.0, 0.2, brake=True)
    assert not u.running and u.brake
    u.command(0.02, 1.0, 0.2, enable=False)
    assert not u.running and not u.enable
    u.command(0.03, 1.0, 0.2, enable=1, brake=0)  # type: ignore[arg-type]
    assert u.enable is True and u.brake is False and u.running


def test_watchdog_trips_just_after_the_timeout_and_counts_once() -> None:
    u = unit(ideal=True, watchdog_periods=3.0)
    u.command(1.0, 2.0, 0.1)
    assert not u.check_watchdog(1.0 + 0.03)  # exactly the timeout: not yet
    assert u.check_watchdog(1.0 + 0.03 + 2e-9)
    assert u.check_watchdog(1.5) and u.trips == 1  # latched, counted once
    s = u.state
    assert s.watchdog and s.fault and not s.enabled
    assert u.command(1.6, 2.0, 0.1) and not u.watchdog and u.trips == 1
    assert u.check_watchdog(1.7) and u.trips == 2  # a second trip counts again
    fresh = unit()
    assert not fresh.check_watchdog(100.0) and fresh.trips == 0  # no command yet: not armed


def test_brake_ramp_is_brake_decel_dt_per_step_and_holds_the_angle() -> None:
    for kind in ("watchdog", "brake", "disable"):
        u = unit(ideal=True, brake_decel=5.0, watchdog_periods=3.0)
        u.command(0.0, 1.0, 0.3)
        u.step(0.0, 0.01)
        t = 0.01
        if kind == "brake":
            u.command(t, 1.0, 0.3, brake=True)
        elif kind == "disable":
            u.command(t, 1.0, 0.3, enable=False)
        else:
            t = 0.05  # past the 30 ms timeout
        s = u.step(t, 0.01)
        assert s.speed == pytest.approx(0.95, rel=1e-14), kind
        assert s.angle == 0.3
        neg = unit(ideal=True, brake_decel=5.0)
        neg.command(0.0, -1.0, 0.0)
        neg.step(0.0, 0.01)
        neg.command(0.01, -1.0, 0.0, brake=True)
        assert neg.step(0.01, 0.01).speed == pytest.approx(-0.95, rel=1e-14)
    stop = unit(ideal=True, brake_decel=5.0)
    stop.command(0.0, 0.02, 0.0)
    stop.step(0.0, 0.01)
    stop.command(0.01, 0.02, 0.0, brake=True)
    assert stop.step(0.01, 0.01).speed == 0.0  # reaches zero, not past it


def test_invalid_commands_are_counted_and_change_nothing() -> None:
    u = unit()
    assert u.command(0.0, 1.0, 0.1)
    for args in ((0.01, math.nan, 0.0), (0.01, 0.0, -math.inf), (math.nan, 0.0, 0.0)):
        assert not u.command(*args)
    assert u.invalid_commands == 3
    assert (u.cmd_speed, u.cmd_angle, u.last_command) == (1.0, 0.1, 0.0)
    u.reset()
    assert (u.speed, u.angle, u.cmd_speed, u.invalid_commands, u.trips) == (0.0, 0.0, 0.0, 0, 0)
    assert u.last_command is None and not u.enable and not u.watchdog


def test_advance_is_step_without_the_state() -> None:
    a, b = unit(), unit()
    for u in (a, b):
        u.command(0.0, 1.5, 0.4)
    for k in range(20):
        a.advance(k * 0.001, 0.001)
        s = b.step(k * 0.001, 0.001)
    assert (a.speed, a.angle) == (s.speed, s.angle) == (b.speed, b.angle)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"steer_angle_max": math.pi + 1e-9}, "drive.steer_angle_max: must be <= pi, got"),
        ({"ideal": "yes"}, "drive.ideal: must be a bool, got 'yes'"),
        ({"tau_speed": -0.1}, "drive.tau_speed: must be finite and >= 0, got -0.1"),
        ({"brake_decel": 0.0}, "drive.brake_decel: must be finite and > 0, got 0.0"),
        ({"watchdog_periods": -1.0}, "drive.watchdog_periods: must be finite and > 0"),
        ({"speed_max": math.inf}, "drive.speed_max: must be finite and > 0, got inf"),
    ],
)
def test_parameter_messages(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError) as err:
        DriveParams(**kwargs)  # type: ignore[arg-type]
    assert str(err.value).startswith(message)


def test_parameter_boundaries_accepted() -> None:
    DriveParams(tau_speed=0.0, steer_angle_max=math.pi)
    RobotParams(substeps=1)
    RobotParams(substeps=10_000)
    with pytest.raises(ValueError, match=r"^robot\.x0"):
        RobotParams(x0=math.nan)
    with pytest.raises(ValueError, match=r"^drive\.command_period"):
        DriveUnitModel(DriveParams(), 0.0)


def test_boundaries_found_by_mutation_testing() -> None:
    DriveParams(steer_angle_max=math.pi + 1e-12)  # the tolerance itself is accepted
    with pytest.raises(ValueError, match=r"^robot\.substeps"):
        RobotParams(substeps=10_001)
    u = DriveUnitModel(DriveParams(ideal=True, watchdog_periods=3.0), PERIOD)
    u.command(0.0, 1.0, 0.0)
    assert not u.check_watchdog(u.timeout + 1e-9)  # exactly timeout + tolerance: not yet
