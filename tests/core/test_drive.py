"""The drive-unit model: speed lag, acceleration limit, servo rate/angle limits, watchdog ramp."""

from __future__ import annotations

import math

import pytest

from hilbridge.core.drive import DriveParams, DriveUnitModel, RobotParams
from hilbridge.core.params import ParameterError

DT = 0.001
PERIOD = 0.01


def run(unit: DriveUnitModel, t0: float, duration: float, command: tuple | None = None) -> float:
    """Step the unit for ``duration`` s from ``t0``, re-sending ``command`` every period."""
    t = t0
    n = round(duration / DT)
    for i in range(n):
        if command is not None and i % round(PERIOD / DT) == 0:
            unit.command(t, *command)
        unit.step(t, DT)
        t += DT
    return t


def test_first_order_lag_time_constant() -> None:
    p = DriveParams(tau_speed=0.05, accel_max=1e6)
    unit = DriveUnitModel(p, PERIOD)
    run(unit, 0.0, 0.05, (1.0, 0.0))
    # one time constant: 1 - exp(-1) of the step (commands re-sent each period)
    assert unit.speed == pytest.approx(1 - math.exp(-1), abs=1e-3)
    run(unit, 0.05, 0.5, (1.0, 0.0))
    assert unit.speed == pytest.approx(1.0, abs=1e-3)


def test_acceleration_limit() -> None:
    p = DriveParams(tau_speed=0.0, accel_max=2.0)
    unit = DriveUnitModel(p, PERIOD)
    run(unit, 0.0, 0.5, (3.0, 0.0))
    assert unit.speed == pytest.approx(1.0, abs=1e-9)  # 2 m/s^2 * 0.5 s


def test_steering_rate_and_angle_limits() -> None:
    p = DriveParams(steer_rate_max=2.0, steer_angle_max=1.0)
    unit = DriveUnitModel(p, PERIOD)
    run(unit, 0.0, 0.25, (0.0, 3.0))
    assert unit.angle == pytest.approx(0.5, abs=1e-9)  # 2 rad/s * 0.25 s
    assert unit.state.limit  # 3 rad clamped to 1 rad
    run(unit, 0.25, 1.0, (0.0, 3.0))
    assert unit.angle == pytest.approx(1.0)
    run(unit, 1.25, 0.1, (0.0, -0.2))
    assert unit.angle == pytest.approx(0.8, abs=1e-9)
    assert not unit.state.limit


def test_watchdog_ramp_to_zero_and_resume() -> None:
    p = DriveParams(tau_speed=0.0, accel_max=100.0, brake_decel=4.0, watchdog_periods=3)
    unit = DriveUnitModel(p, PERIOD)
    t = run(unit, 0.0, 0.2, (2.0, 0.3))
    assert unit.speed == pytest.approx(2.0)
    assert not unit.state.watchdog
    last_cmd = unit.last_command
    assert last_cmd is not None
    # commands stop: watchdog trips once the timeout (3 periods) has passed ...
    t_trip = None
    t_zero = None
    while t < 2.0:
        state = unit.step(t, DT)  # the watchdog is checked at t, the ramp runs to t + DT
        if state.watchdog and t_trip is None:
            t_trip = t
        t += DT
        if state.speed == 0.0 and t_zero is None:
            t_zero = t
    assert t_trip is not None and t_zero is not None
    assert t_trip - last_cmd == pytest.approx(3 * PERIOD, abs=2 * DT)
    # ... and the ramp takes speed / brake_decel
    assert t_zero - t_trip == pytest.approx(2.0 / 4.0, abs=2 * DT)
    assert unit.state.fault and not unit.state.enabled
    assert unit.angle == pytest.approx(0.3)  # steering held
    assert unit.trips == 1
    # a valid command resumes the wheel and clears the flag
    run(unit, t, 0.1, (1.0, 0.3))
    assert not unit.state.watchdog
    assert unit.speed == pytest.approx(1.0)


def test_no_command_yet_is_standstill_without_trip() -> None:
    unit = DriveUnitModel(DriveParams(), PERIOD)
    run(unit, 0.0, 0.5)
    assert unit.speed == 0.0 and unit.trips == 0 and not unit.state.enabled


def test_brake_and_disable_ramp_down() -> None:
    p = DriveParams(tau_speed=0.0, accel_max=100.0, brake_decel=10.0)
    for cmd in ((2.0, 0.0, True, True), (2.0, 0.0, False, False)):
        unit = DriveUnitModel(p, PERIOD)
        t = run(unit, 0.0, 0.1, (2.0, 0.0))
        run(unit, t, 0.1, cmd)
        assert unit.speed == pytest.approx(1.0, abs=0.02)
        assert not unit.watchdog


def test_non_finite_command_ignored() -> None:
    unit = DriveUnitModel(DriveParams(ideal=True), PERIOD)
    assert unit.command(0.0, 1.0, 0.1)
    assert not unit.command(0.001, math.nan, 0.0)
    assert not unit.command(0.001, 1.0, math.inf)
    unit.step(0.001, DT)
    assert unit.speed == 1.0 and unit.angle == 0.1
    assert unit.invalid_commands == 2


def test_ideal_follows_command_at_once() -> None:
    unit = DriveUnitModel(DriveParams(ideal=True), PERIOD)
    unit.command(0.0, -1.5, 0.7)
    state = unit.step(0.0, DT)
    assert (state.speed, state.angle) == (-1.5, 0.7)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"tau_speed": -1.0}, "drive.tau_speed"),
        ({"accel_max": 0.0}, "drive.accel_max"),
        ({"steer_rate_max": math.nan}, "drive.steer_rate_max"),
        ({"steer_angle_max": 4.0}, "drive.steer_angle_max"),
        ({"ideal": 1}, "drive.ideal"),
    ],
)
def test_bad_drive_params_name_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ParameterError) as exc:
        DriveParams(**kwargs)
    assert str(exc.value).startswith(field)


def test_bad_robot_params_name_the_field() -> None:
    with pytest.raises(ParameterError, match=r"^robot\.substeps"):
        RobotParams(substeps=0)
