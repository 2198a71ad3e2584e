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
import random
from collections.abc import Callable, Iterator
from contextlib import ExitStack

import pytest
from cosim import CoSim, cosim_pair  # tests/ is on pythonpath (pyproject)

from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.robot import RobotNode
from hilbridge.timing import ManualClock, SensorSchedule, sensor_periods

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
    assert controller.schedule.slips == 0  # a stall is not a silence


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_heavy_stalls_are_not_taken_for_a_silence(cosim: Callable[..., tuple], seed: int) -> None:
    """60 % of the periods stall 0.5-3.5 periods (the robot alone, or the whole process):
    frames up to a period late, one after the other, never move the index."""
    rng = random.Random(seed)
    robot, controller, clock, sim = cosim(timestamps=True)

    def script(r: RobotNode) -> None:
        if rng.random() < 0.6:
            stall = rng.uniform(0.5, 3.5) * PERIOD
            if rng.random() < 0.5:
                sim.advance(stall)
            else:
                clock.t += stall

    robot.run(duration=4.0, on_period=script)
    sim.advance(5 * PERIOD)  # the controller reads the last frames
    assert robot.sensor_missed > 100
    check_frame_by_frame(robot, controller)
    assert controller.schedule.slips == 0
    assert controller.k == robot.k - 1


#: silence (periods) -> periods the counter unwrapped with the time misplaced the frames by
#: (its step 1 after the silence, + 16 * round(periods / 16)): none for whole wraps
SLIPS = {2: 2, 3: 3, 13: -3, 16: 0, 33: 1, 50: 2}


@pytest.mark.parametrize("periods", sorted(SLIPS))
def test_a_silent_sensor_keeps_one_time_base(cosim: Callable[..., tuple], periods: int) -> None:
    """The sensor falls silent for ``periods`` periods: its counter does not count them.

    Before, the controller placed the frames after the silence by the counter unwrapped with
    the time (within 8 periods): a 0.5 s silence (50 periods) read as 48, and every later
    tick ran 2 periods behind the robot (the real-time outage's 40 mm "error" at 2 m/s).
    Now the sensor's schedule moves the index on once frames confirm the slip (2; 5 for a
    slip of one period): only those first frames after the silence may still be misplaced,
    and then their ticks are stops (SAFE_STOP or too late: the measurement unused) or they
    are counted late.
    """
    robot, controller, clock, _ = cosim(timestamps=True)
    k0 = 200

    def script(r: RobotNode) -> None:
        # (after publishing frame k: the next frames, k0 .. k0 + periods - 1, are not sent)
        r.sensor_fault = "silent" if k0 <= r.k + 1 < k0 + periods else None

    robot.run(duration=4.0, on_period=script)
    samples = {round(s.t / PERIOD): s for s in robot.samples}
    checked, misplaced = 0, []
    for tick in controller.ticks:
        if not math.isfinite(tick.x_meas):
            continue
        k = round(tick.t / PERIOD)
        s = samples[k]
        if abs(tick.x_meas - s.x_meas) <= 6e-4 and abs(tick.y_meas - s.y_meas) <= 6e-4:
            checked += 1
        else:
            misplaced.append((k, tick.action))
    sent = len(robot.samples) - periods
    # (a slip of one period is confirmed by 5 frames: a stalling sensor's frames come up
    # to a period late; of two or more by 2)
    allowed = 4 if SLIPS[periods] == 1 else 1
    assert len(misplaced) <= allowed and all(a == "stop" for _, a in misplaced), misplaced
    assert checked + len(misplaced) + controller.late_frames == sent
    assert checked >= sent - allowed
    assert controller.k == robot.k - 1 and controller.k_core == robot.k - 1
    # periods the counter's unwrapping got wrong (a silence of whole counter wraps: none)
    assert controller.schedule.slipped == SLIPS[periods]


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


def test_sensor_schedule() -> None:
    """A slip confirmed by two frames; one late frame keeps its index; never early."""
    p = PERIOD
    sch = SensorSchedule(p)
    jitter = (0.0, 0.3, 0.1, 0.6, 0.2)  # periods, under one: no slip however it falls
    for k in range(10):
        assert sch.index(k, 5.0 + k * p + jitter[k % 5] * p, k - 1 if k else None) == k
    # one frame 2.7 periods late (preempted on its way): it keeps its index, so does the next
    assert sch.index(10, 5.0 + 12.7 * p, 9) == 10
    assert sch.index(11, 5.0 + 11.0 * p, 10) == 11
    assert sch.slips == 0
    # a silence of 50 periods that the counter read as 48: the first frame back is placed
    # by the counter, the second confirms the slip (2 periods) and every later one keeps it
    assert sch.index(11 + 48, 5.0 + (11 + 50) * p, 11) == 59
    assert sch.index(60, 5.0 + 62 * p, 59) == 62
    assert sch.index(63, 5.0 + 63.1 * p, 62) == 63
    assert (sch.slips, sch.slipped) == (1, 2)
    # a frame the counter put 3 periods ahead of its time (a silence of 13 read as 16): moved
    # back 16 at once, then the slip of 13 is confirmed
    assert sch.index(63 + 17, 5.0 + (63 + 14) * p, 63) == 64
    assert sch.index(65, 5.0 + 78 * p, 64) == 78
    assert sch.slipped == 2 - 3
    # a slip of one period: 5 frames; frames 0.9 periods late in between reset the count
    assert sch.index(79, 5.0 + 79.9 * p, 78) == 79
    assert sch.index(80, 5.0 + 80.95 * p, 79) == 80
    assert sch.index(81, 5.0 + 81.0 * p, 80) == 81  # on time: no slip
    for i in range(4):
        assert sch.index(82 + i, 5.0 + (83 + i) * p, 81 + i) == 82 + i
    assert sch.index(86, 5.0 + 87 * p, 85) == 87
    assert sch.slipped == 2 - 3 + 1
    # not behind the frame before, and no time: the counter's index
    assert sch.index(88, 5.0 + 87.2 * p, 87) == 88
    assert sch.index(89, math.nan, 88) == 89
    sch.reset()
    assert sch.index(3, 100.0, None) == 3 and sch.index(4, 100.0 + p, 3) == 4  # a new phase
