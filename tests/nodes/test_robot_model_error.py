"""The virtual robot node with plant model error: the same plant as the simulator's."""

from __future__ import annotations

import numpy as np
import pytest

from hilbridge.core.drive import DriveParams
from hilbridge.core.metrics import summary as sim_summary
from hilbridge.core.model_error import ModelError
from hilbridge.core.params import SimParams
from hilbridge.core.simulate import simulate
from hilbridge.nodes.runner import RunConfig, run_in_process


def _run(channel: str, me: ModelError, duration: float = 12.0) -> object:
    return run_in_process(
        RunConfig(
            model_error=me,
            duration=duration,
            lockstep=True,
            bus={"interface": "virtual", "channel": channel},
        )
    )


def test_latency_publishes_where_the_robot_was(channel: str) -> None:
    res = _run(channel, ModelError(latency=0.05), duration=3.0)
    s = res.robot.samples  # type: ignore[attr-defined]
    x = np.array([p.x for p in s])
    xm = np.array([p.x_meas for p in s])  # no noise: the sensed position itself
    assert xm[0] == x[0]
    np.testing.assert_allclose(xm[5:], x[:-5], atol=1e-9)  # 50 ms = 5 frames late
    assert not np.allclose(xm[5:], x[5:], atol=1e-3)


def test_sensor_rate_error_sets_the_true_period_and_the_frame_count(channel: str) -> None:
    res = _run(channel, ModelError(sensor_rate_error=0.25), duration=2.0)
    robot = res.robot  # type: ignore[attr-defined]
    assert robot.period == pytest.approx(0.008) and robot.nominal_period == 0.01
    assert robot.k == 201  # the frames the controller counts in 2 s
    assert robot.samples[-1].t == pytest.approx(200 * 0.008)
    assert res.controller.core.ticks == 201  # type: ignore[attr-defined]


def test_robot_node_and_simulator_agree_under_model_error(channel: str) -> None:
    me = ModelError(
        wheel_radius_error=(0.01, -0.01, 0.005, 0.0),
        steer_offset=(0.01, 0.0, 0.0, -0.01),
        drive_tau_error=(0.5, 0.0, -0.5, 0.0),
        slip_accel=0.02,
        latency=0.02,
    )
    hil = _run(channel, me).summary  # type: ignore[attr-defined]
    sim = sim_summary(simulate(SimParams(duration=12.0, drive=DriveParams(), model_error=me)))
    # the error is dominated by the model error (~50 mm), not by the DBC's quantisation
    assert sim["rms_ss"] > 0.02
    assert hil["rms_ss"] == pytest.approx(sim["rms_ss"], rel=0.05)
    assert hil["safe_stops"] == 0 and hil["lockstep_timeouts"] == 0


def test_runner_passes_the_lockstep_timeout_to_both_nodes(channel: str) -> None:
    res = run_in_process(
        RunConfig(
            duration=0.05,
            lockstep=True,
            lockstep_timeout=7.5,
            bus={"interface": "virtual", "channel": channel},
        )
    )
    assert res.robot.lockstep_timeout == 7.5  # type: ignore[attr-defined]
    assert res.controller.lockstep_timeout == 7.5  # type: ignore[attr-defined]
    # None: the nodes' own defaults
    nodes_own = run_in_process(
        RunConfig(
            duration=0.05,
            lockstep=True,
            lockstep_timeout=None,
            bus={"interface": "virtual", "channel": channel},
        )
    )
    assert nodes_own.robot.lockstep_timeout == 1.0  # type: ignore[attr-defined]
    assert nodes_own.controller.lockstep_timeout == 0.5  # type: ignore[attr-defined]
    # the default: long (in-process, a stalled machine must not change a lockstep run)
    default = run_in_process(
        RunConfig(duration=0.05, lockstep=True, bus={"interface": "virtual", "channel": channel})
    )
    assert default.robot.lockstep_timeout == 60.0  # type: ignore[attr-defined]
    assert default.controller.lockstep_timeout == 60.0  # type: ignore[attr-defined]
