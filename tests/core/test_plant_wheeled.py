"""The robot on its wheels (core.plant.WheeledPlant): each model error's physical effect."""

from __future__ import annotations

import pytest

from hilbridge.core.drive import DriveParams
from hilbridge.core.model_error import ModelError
from hilbridge.core.params import Geometry
from hilbridge.core.plant import UnicycleState, WheeledPlant


def _plant(error: ModelError, drive: DriveParams | None = None) -> WheeledPlant:
    return WheeledPlant(
        drive or DriveParams(ideal=True), error, Geometry(), UnicycleState(0.0, 0.0, 0.0), 0.01
    )


def _drive_straight(plant: WheeledPlant, speed: float, seconds: float, h: float = 0.001) -> None:
    n = round(seconds / h)
    for k in range(n):
        t = k * h
        if k % 10 == 0:  # a command every 10 ms keeps the watchdog fed
            for i in range(4):
                plant.command(i, t, speed, 0.0)
        plant.advance(t, h)


# ----------------------------------------------------------------------------- physics


def test_no_error_plant_moves_as_commanded() -> None:
    plant = _plant(ModelError())
    _drive_straight(plant, 1.0, 1.0)
    assert plant.pose.x == pytest.approx(1.0, abs=1e-9)
    assert plant.pose.y == pytest.approx(0.0, abs=1e-12) and plant.pose.beta == 0.0


def test_radius_error_scales_ground_speed() -> None:
    plant = _plant(ModelError(wheel_radius_error=(0.1, 0.1, 0.1, 0.1)))
    _drive_straight(plant, 1.0, 1.0)
    assert plant.pose.x == pytest.approx(1.1, abs=1e-9)
    assert plant.pose.beta == pytest.approx(0.0, abs=1e-12)


def test_left_right_radius_mismatch_turns_the_robot() -> None:
    # left wheels (FL, RL) larger: the left side runs faster, the robot turns right (cw)
    plant = _plant(ModelError(wheel_radius_error=(0.02, -0.02, 0.02, -0.02)))
    _drive_straight(plant, 1.0, 1.0)
    assert plant.pose.beta < -0.01
    assert plant.pose.y < 0


def test_steering_offset_front_rear_yaws() -> None:
    # front wheels pointing left, rear right: a counter-clockwise yaw
    plant = _plant(ModelError(steer_offset=(0.05, 0.05, -0.05, -0.05)))
    _drive_straight(plant, 1.0, 0.5)
    assert plant.pose.beta > 0.01


def test_constant_slip_ratio() -> None:
    plant = _plant(ModelError(slip_ratio=0.2))
    _drive_straight(plant, 1.0, 1.0)
    assert plant.pose.x == pytest.approx(0.8, abs=1e-9)


def test_acceleration_slip_loses_ground_only_while_speeding_up() -> None:
    drive = DriveParams(tau_speed=0.0, accel_max=2.0)  # a 0.5 s ramp to 1 m/s
    ref = _plant(ModelError(), drive)
    slip = _plant(ModelError(slip_accel=0.1), drive)
    for p in (ref, slip):
        _drive_straight(p, 1.0, 0.5)
    # during the ramp s = 0.1 * 2 = 0.2: 20 % less distance
    assert slip.pose.x == pytest.approx(0.8 * ref.pose.x, rel=0.02)
    gap = ref.pose.x - slip.pose.x
    for p in (ref, slip):
        _drive_straight(p, 1.0, 0.5)
    assert ref.pose.x - slip.pose.x == pytest.approx(gap, abs=1e-3)  # no slip at constant speed


def test_latency_reports_the_past_position() -> None:
    plant = _plant(ModelError(latency=0.05))
    assert plant.sensed(0.0) == (0.0, 0.0)
    _drive_straight(plant, 1.0, 1.0)
    x, y = plant.sensed(1.0)
    assert x == pytest.approx(0.95, abs=1e-9) and y == 0.0
    assert plant.pose.x == pytest.approx(1.0, abs=1e-9)
    assert plant.sensed(1.0 - 0.0005)[0] == pytest.approx(0.9495, abs=1e-9)  # interpolated
    assert len(plant._t) < 200  # the history is trimmed to what the latency reaches


def test_sensor_rate_error_period() -> None:
    assert ModelError(sensor_rate_error=0.25).sensor_period(0.01) == pytest.approx(0.008)
