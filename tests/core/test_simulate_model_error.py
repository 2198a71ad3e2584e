"""The simulator with drives and model error: zero error changes nothing, each error acts."""

from __future__ import annotations

import numpy as np
import pytest

from hilbridge.core.drive import DriveParams
from hilbridge.core.model_error import ModelError
from hilbridge.core.params import ParameterError, SimParams
from hilbridge.core.simulate import simulate

# ----------------------------------------------------------------------------- simulator


def test_zero_error_leaves_the_paper_simulation_unchanged() -> None:
    a = simulate(SimParams(duration=3.0))
    b = simulate(SimParams(duration=3.0, model_error=ModelError()))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.wheel_speed, b.wheel_speed)


def test_sim_with_drives_tracks_and_differs_from_the_ideal_plant() -> None:
    ideal = simulate(SimParams(duration=12.0))
    driven = simulate(SimParams(duration=12.0, drive=DriveParams()))
    assert not np.array_equal(ideal.x, driven.x)
    e = np.hypot(driven.e_x, driven.e_y)[driven.t >= 10.0]
    assert float(np.sqrt(np.mean(e**2))) < 0.02


def test_sim_latency_error_is_the_distance_travelled_in_the_latency() -> None:
    # the controller tracks the late position: the true robot runs ~ v * latency ahead
    res = simulate(SimParams(duration=14.0, model_error=ModelError(latency=0.05)))
    e = np.hypot(res.e_x, res.e_y)[res.t >= 10.0]
    assert float(np.median(e)) == pytest.approx(2.0 * 0.05, rel=0.15)


def test_sim_sensor_rate_error_makes_the_robot_circle_faster_in_true_time() -> None:
    # frames come 10 % faster than the controller counts: in true time its reference
    # circles at 1.1 rad/s instead of 1, and the robot locks to that phase
    me = ModelError(sensor_rate_error=0.1)
    res = simulate(SimParams(duration=16.0, drive=DriveParams(), model_error=me))
    assert res.t[-1] == pytest.approx(16.0)  # the controller's time
    late = res.t >= 12.0
    phase = np.unwrap(np.arctan2(res.y[late], res.x[late]))
    true_s = (res.t[late][-1] - res.t[late][0]) / 1.1
    assert abs(phase[-1] - phase[0]) / true_s == pytest.approx(1.1, rel=0.01)
    ideal = simulate(SimParams(duration=16.0, drive=DriveParams()))
    phase0 = np.unwrap(np.arctan2(ideal.y[late], ideal.x[late]))
    assert abs(phase0[-1] - phase0[0]) / (true_s * 1.1) == pytest.approx(1.0, rel=0.01)


def test_sim_params_reject_wrong_types() -> None:
    with pytest.raises(ParameterError, match=r"^sim\.drive:"):
        SimParams(drive="fast")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=r"^sim\.model_error:"):
        SimParams(model_error={"latency": 0.1})  # type: ignore[arg-type]
