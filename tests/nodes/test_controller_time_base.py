"""One time base: however many deadlines the robot misses, both nodes agree on every sample.

Both nodes run in one thread on a simulated clock (a co-simulation of real time): the robot
runs its own real-time loop (:meth:`RobotNode.run`, deadlines on the fake clock); whenever it
waits, the fake clock advances and the controller is polled at each of its timer deadlines.
The robot misses deadlines on purpose: it stalls (the controller keeps running, as a
separate process would) or the whole process stalls (nothing runs; the controller then reads
the queued frames late, and only their bus timestamps tell when they arrived). Frame by
frame, every position the controller acted on is the robot's sample at the same time.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import ExitStack

import pytest
from cosim import CoSim, cosim_pair  # tests/ is on pythonpath (pyproject)

from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.robot import RobotNode
from hilbridge.timing import ManualClock, sensor_periods

PERIOD = 0.01


@pytest.fixture
def cosim() -> Iterator[Callable[..., tuple[RobotNode, ControllerNode, ManualClock, CoSim]]]:
    with ExitStack() as stack:

        def make(**controller_kw: object) -> tuple[RobotNode, ControllerNode, ManualClock, CoSim]:
            return stack.enter_context(cosim_pair(**controller_kw))

        yield make


def check_frame_by_frame(robot: RobotNode, controller: ControllerNode) -> int:
    """Every position the controller acted on is the robot's sample at the same time.

    Returns the number of position ticks checked.
    """
    samples = {round(s.t / PERIOD): s for s in robot.samples}
    assert len(samples) == len(robot.samples)
    checked = 0
    for tick in controller.ticks:
        if not math.isfinite(tick.x_meas):
            continue  # a timer tick (no position)
        k = round(tick.t / PERIOD)
        assert abs(tick.t - k * PERIOD) < 1e-9, tick.t
        s = samples.get(k)
        assert s is not None, f"controller tick at t = {tick.t:.2f} s: no robot sample there"
        # the same frame: its measurement (quantised to 1 mm by the codec); neighbouring
        # samples lie ~2 cm apart at 2 m/s
        assert abs(tick.x_meas - s.x_meas) <= 6e-4 and abs(tick.y_meas - s.y_meas) <= 6e-4, (
            k,
            tick,
            s,
        )
        checked += 1
    # every frame the robot published was acted on, or counted late (its period had been
    # coasted over), or rejected by the E2E check (after 8 or more missing frames the first
    # one is "counter_stale" and, 16 after the last accepted one, "counter_repeated"; the
    # codec resynchronises on the next)
    assert checked + controller.late_frames + controller.position_rejected == len(robot.samples)
    return checked


def test_no_missed_deadline_at_start_up(cosim: Callable[..., tuple]) -> None:
    """The regression: the robot's second frame used to count as missed (counter 0 -> 2)."""
    robot, controller, clock, _ = cosim()
    robot.run(duration=2.0)
    assert robot.sensor_missed == 0
    assert len(robot.samples) == 201 and robot.k == 201
    assert controller.codec.lost_frames == 0 and controller.late_frames == 0
    assert check_frame_by_frame(robot, controller) == 201
    assert controller.k == 200 and controller.state.name == "TRACKING"


STALLS = {  # robot period k -> stall (sensor periods)
    1: 1.4,  # the first deadline after start-up
    40: 2.3,
    90: 0.7,  # late, not missed
    120: 5.5,
    200: 20.2,  # more than the 4-bit counter holds
    300: 33.3,
    420: 15.6,
}


@pytest.mark.parametrize("who", ["robot", "process"])
def test_missed_deadlines_keep_one_time_base(cosim: Callable[..., tuple], who: str) -> None:
    """Stalls of the robot alone, or of both nodes: the times still agree frame by frame."""
    # a whole-process stall: the controller reads the queued frames late and must take their
    # times from the bus timestamps
    robot, controller, clock, sim = cosim(timestamps=True)

    def script(r: RobotNode) -> None:
        stall = STALLS.get(r.k)
        if stall is None:
            return
        if who == "robot":
            sim.advance(stall * PERIOD)  # the controller keeps running meanwhile
        else:
            clock.t += stall * PERIOD  # nothing runs

    robot.run(duration=6.0, on_period=script)
    missed = robot.sensor_missed
    # a stall of s periods after frame k: frames k+1 .. k+floor(s)-1 missed, k+floor(s) late
    assert missed == sum(max(0, math.floor(s) - 1) for s in STALLS.values())
    checked = check_frame_by_frame(robot, controller)
    assert checked >= len(robot.samples) - len(STALLS)
    # the controller's time at the end is the robot's last sample's
    assert controller.k * PERIOD == pytest.approx(robot.samples[-1].t)
    assert controller.k_core == robot.k - 1


def test_sensor_periods() -> None:
    """The counter step, unwrapped by the time between the frames."""
    p = PERIOD
    assert sensor_periods(1, 1.0 * p, p) == 1
    assert sensor_periods(1, 1.7 * p, p) == 1  # late frame
    assert sensor_periods(1, 0.3 * p, p) == 1  # the one after it
    assert sensor_periods(3, 2.9 * p, p) == 3
    assert sensor_periods(5, 21.0 * p, p) == 21  # 20 frames missed: the counter wrapped
    assert sensor_periods(1, 33.4 * p, p) == 33  # twice
    assert sensor_periods(1, 2.7 * p, p) == 1  # delayed on its way: it keeps its index
    assert sensor_periods(1, 8.6 * p, p) == 1  # the counter decides within half its range
    assert sensor_periods(1, 9.4 * p, p) == 17
    # a silent sensor does not advance its counter: its silence counts within 8 periods
    assert sensor_periods(1, 6.0 * p, p) == 1
    assert sensor_periods(1, 51.0 * p, p) == 49
    assert sensor_periods(4, math.nan, p) == 4  # no time: the counter alone
    assert sensor_periods(2, -5.0, p) == 2  # timestamps going back: the counter alone
