"""A 0.5 s sensor outage at t = 12 s on the real-time code path (issue 15), load-free.

The controller and the virtual robot run their real-time loops on one simulated clock
(:mod:`cosim`): the controller's time base from the frames' bus timestamps, its timer, the
robot's deadlines, as on the wall clock but without a machine's stalls. With
``trajectory.on_stop = "hold"`` the true error (the robot's position against the reference
at the controller's reference time of each sample) is back under 2x the fault-free rms_ss
within 2 s of the sensor's return. (The wall-clock figure: ``python
benchmarks/bench_realtime.py --outage 12:0.5``.)
"""

from __future__ import annotations

import numpy as np
import pytest
from cosim import cosim_pair  # tests/ is on pythonpath (pyproject)

from hilbridge.core.params import ControllerParams
from hilbridge.core.trajectory import make_trajectory
from hilbridge.nodes.robot import RobotNode
from hilbridge.nodes.runner import reference_times, tracking_metrics

START, LENGTH, DURATION = 12.0, 0.5, 16.0


def run(outage: bool) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Sample times (s), true errors (m), rms_ss (m) and safe stops of one run."""
    params = ControllerParams()
    period = 1.0 / params.rate_hz
    with cosim_pair(params, timestamps=True) as (robot, controller, _, _):

        def script(r: RobotNode) -> None:
            # (after publishing frame k: frames from START to START + LENGTH are not sent)
            t_next = (r.k + 1) * period
            silent = outage and START - 1e-9 <= t_next < START + LENGTH - 1e-9
            r.sensor_fault = "silent" if silent else None

        robot.run(duration=DURATION, on_period=script)
        t_ref = reference_times(robot, controller)
        hist = robot.history
        t = np.round(hist.column("t") / period) * period
        ref = make_trajectory(params.trajectory).positions(t_ref)
        err = np.hypot(hist.column("x") - ref[:, 0], hist.column("y") - ref[:, 1])
        rms = tracking_metrics(robot, params, 10.0, t_ref)["rms_ss"]
        stops = sum(1 for tr in controller.safety.transitions if tr.to_state.name == "SAFE_STOP")
        return t, err, rms, stops


@pytest.mark.slow
def test_error_is_back_within_two_seconds_of_the_return() -> None:
    _, _, rms_free, stops_free = run(outage=False)
    t, err, _, stops = run(outage=True)
    assert stops_free == 0 and stops == 1  # the outage's stop, and no other
    limit = 2.0 * rms_free
    back = START + LENGTH
    after = t >= back - 1e-9
    above = t[after & (err > limit)]
    recovery = float(above[-1] - back) if len(above) else 0.0
    print(
        f"fault-free rms_ss {rms_free * 1e3:.3f} mm; after the return: error max "
        f"{err[after].max() * 1e3:.1f} mm, back under {limit * 1e3:.3f} mm {recovery:.2f} s on"
    )
    assert err[-1] < limit  # (the run ends below the limit)
    assert recovery <= 2.0
