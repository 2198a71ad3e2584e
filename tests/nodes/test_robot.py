"""The virtual robot node."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import can
import pytest
from cosim import ClockedBus

from hilbridge.codec import Codec, DriveUnit, WheelCommandFrame
from hilbridge.nodes.robot import RobotNode
from hilbridge.timing import ManualClock
from hilbridge.transport import open_bus


def test_robot_infinite_duration_runs_until_stop(make_bus: Callable[[], can.BusABC]) -> None:
    robot = RobotNode(make_bus(), codec=Codec(), lockstep=True, lockstep_timeout=0.001)
    stop = threading.Event()

    def on_period(node: RobotNode) -> None:
        if node.k >= 3:
            stop.set()

    assert robot.run(stop, duration=math.inf, on_period=on_period)["periods"] == 3


def _stalled_robot_bus(inner: can.BusABC, clock: ManualClock) -> ClockedBus:
    """The robot's bus on a simulated clock: a receive that waits lets simulated time pass."""
    return ClockedBus(inner, clock.advance, channel="stall")


def test_commands_queued_over_a_robot_stall_do_not_restart_the_drives(channel: str) -> None:
    """A dead controller's last commands, drained after a stall, are not taken as fresh.

    The robot (real time, simulated clock) stalls 0.5 s right after the controller sent its
    last commands (they wait in the robot's queue; the drive watchdog is 30 ms). The drives
    must stop and stay stopped until a controller sends fresh commands again, which they
    then follow. (The board's SIGKILL run showed 0.93 m/s a second after the kill.)
    """
    clock = ManualClock(100.0)
    inner = open_bus(interface="virtual", channel=channel)
    c_bus = open_bus(interface="virtual", channel=channel, preserve_timestamps=True)
    r_bus = _stalled_robot_bus(inner, clock)
    try:
        robot = RobotNode(r_bus, clock=clock, rx_clock=clock, sleep=clock.advance, record=True)
        sender = Codec()
        k_stall, stall, t_back = 50, 0.5, 1.2
        t_stalled: list[float] = []

        def send_commands() -> None:
            for unit in DriveUnit:
                msg = sender.encode(WheelCommandFrame(unit, 1.0, 0.0)).message
                msg.timestamp = clock.t  # received now
                c_bus.send(msg)

        def on_period(node: RobotNode) -> None:
            if node.k < k_stall or node.t >= t_back:
                send_commands()
            elif node.k == k_stall:
                send_commands()  # the controller's last commands before it dies ...
                clock.advance(stall)  # ... wait in the queue while the robot is stalled
                t_stalled.append(node.t + stall)

        robot.run(duration=2.0, on_period=on_period)
    finally:
        r_bus.shutdown()
        c_bus.shutdown()
    samples = list(robot.samples)
    before = [s for s in samples if s.t < k_stall * robot.period - 1e-9]
    between = [s for s in samples if t_stalled[0] < s.t < t_back - 1e-9]
    after = [s for s in samples if s.t > t_back + 0.3]
    assert before and between and after
    assert min(before[-1].speeds) > 0.9  # the drives were running
    assert all(s.speeds == (0.0, 0.0, 0.0, 0.0) for s in between), [
        (s.t, s.speeds) for s in between if any(s.speeds)
    ]
    assert all(all(s.watchdog) for s in between)
    assert robot.commands_stale == 4 and robot.summary()["commands_stale"] == 4
    assert min(after[-1].speeds) > 0.9  # fresh commands are followed again


def test_stale_commands_on_the_wall_clock_of_the_bus(make_bus: Callable[[], can.BusABC]) -> None:
    """The same stall on the wall clock: the virtual bus stamps ``time.time()``, as SocketCAN.

    The robot's schedule runs on ``time.monotonic`` (its default clock), the commands' age
    on the bus's clock (the default ``rx_clock``): the two bases must not be mixed up.
    """
    robot = RobotNode(make_bus(), record=True)
    c_bus = make_bus()
    sender = Codec()
    k_stall, stall, t_back = 30, 0.4, 0.8
    t_stalled: list[float] = []

    def send_commands() -> None:
        for unit in DriveUnit:
            c_bus.send(sender.encode(WheelCommandFrame(unit, 1.0, 0.0)).message)

    def on_period(node: RobotNode) -> None:
        # (">=": on a loaded machine the robot may miss the deadline of any one frame)
        if not t_stalled and node.k >= k_stall:
            send_commands()
            time.sleep(stall)  # the robot process stalls with the commands in its queue
            t_stalled.append(node.t + stall)
        elif not t_stalled or node.t >= t_back:
            send_commands()

    robot.run(duration=1.3, on_period=on_period)
    samples = list(robot.samples)
    between = [s for s in samples if t_stalled[0] + 0.05 < s.t < t_back - 1e-9]
    after = [s for s in samples if s.t > t_back + 0.3]
    assert between and after
    assert all(s.speeds == (0.0, 0.0, 0.0, 0.0) for s in between), [
        (s.t, s.speeds) for s in between if any(s.speeds)
    ]
    assert robot.commands_stale >= 4
    assert min(after[-1].speeds) > 0.9


def test_a_command_delayed_less_than_the_watchdog_counts_from_its_arrival(channel: str) -> None:
    """Queued over a short stall (15 ms, watchdog 30 ms): applied, its age from arrival."""
    clock = ManualClock(100.0)
    r_bus = _stalled_robot_bus(open_bus(interface="virtual", channel=channel), clock)
    c_bus = open_bus(interface="virtual", channel=channel, preserve_timestamps=True)
    try:
        robot = RobotNode(r_bus, clock=clock, rx_clock=clock, sleep=clock.advance, record=True)
        sender = Codec()
        k_last = 40

        def on_period(node: RobotNode) -> None:
            if node.k <= k_last:
                for unit in DriveUnit:
                    msg = sender.encode(WheelCommandFrame(unit, 1.0, 0.0)).message
                    msg.timestamp = clock.t
                    c_bus.send(msg)
            if node.k == k_last:
                clock.advance(0.015)  # the robot stalls; then no command comes any more

        robot.run(duration=0.6, on_period=on_period)
    finally:
        r_bus.shutdown()
        c_bus.shutdown()
    assert robot.commands_stale == 0
    t_rx = k_last * robot.period  # the last commands' arrival (simulated)
    for drive in robot.drives:
        assert drive.last_command == pytest.approx(t_rx, abs=1e-9)
        assert drive.trips == 1 and drive.watchdog
    tripped = [s.t for s in robot.samples if all(s.watchdog)]
    # the watchdog (3 periods) counts from the arrival, not from the late handling
    assert tripped[0] == pytest.approx(t_rx + 4 * robot.period, abs=1e-9)


@pytest.mark.parametrize("stall", [0.0, 0.3])
def test_a_stall_while_waiting_for_the_controller_does_not_trip_the_twin(
    channel: str, monkeypatch: pytest.MonkeyPatch, stall: float
) -> None:
    """The controller's frames that waited in the queue over a robot stall feed the drives'
    watchdog before the twin judges it (i12d's finding in the VM: ODrive axis watchdogs
    expired, CiA 402 consumers tripped, in INIT). An ODrive axis in closed loop, fed every
    20 ms; the robot, waiting for the controller's heartbeat, stalls 0.3 s (the watchdog is
    150 ms) while the feed goes on into its queue (stall 0: the same without the stall).
    The old order (tick, then drain) judged the watchdog on the feed before the stall and
    tripped at the first tick after it."""
    import types

    import hilbridge.nodes.robot as robot_module
    from hilbridge.codec import NODE_CONTROLLER, HeartbeatFrame
    from hilbridge.codec.odrive import AXIS_STATE_CLOSED_LOOP_CONTROL, OdriveCodec
    from hilbridge.drives.config import DrivesConfig

    clock = ManualClock(100.0)  # the wait's clock (time.monotonic) and the bus's stamps
    monkeypatch.setattr(
        robot_module,
        "time",
        types.SimpleNamespace(monotonic=clock, sleep=clock.advance, time=clock),
    )
    config = DrivesConfig(protocol="odrive")
    node = config.axes()[0][2].node_id  # FL traction
    odrive = OdriveCodec()
    ours = Codec()
    c_bus = open_bus(interface="virtual", channel=channel, preserve_timestamps=True)
    t0, stall_at, end = clock.t, clock.t + 0.3, clock.t + 1.0
    script = {"next": t0, "stalled": False}

    def send(msg: can.Message) -> None:
        msg.timestamp = clock.t
        c_bus.send(msg)

    def controller_until(t_end: float) -> None:
        """The controller's frames due up to ``t_end``: closed loop first, then the feed."""
        while script["next"] <= t_end:
            clock.t = max(clock.t, script["next"])
            if script["next"] == t0:
                send(odrive.encode(node, "Set_Axis_State", Axis_Requested_State=8))
            send(odrive.encode(node, "Set_Input_Vel", Input_Vel=0.0, Input_Torque_FF=0.0))
            script["next"] += 0.02
        if t_end >= end:
            send(ours.encode(HeartbeatFrame(NODE_CONTROLLER, 0, 1)).message)

    def advance(dt: float) -> None:
        t_end = clock.t + dt
        if not script["stalled"] and t_end >= stall_at:
            script["stalled"] = True  # the robot process stops for 0.3 s; frames queue up
            t_end += stall
        controller_until(t_end)
        clock.t = t_end

    r_bus = ClockedBus(open_bus(interface="virtual", channel=channel), advance, "stall-wait")
    try:
        controller_until(t0)
        robot = RobotNode(r_bus, drives=config, wait_for_controller=5.0, rx_clock=clock)
        robot._wait_controller(threading.Event())
    finally:
        r_bus.shutdown()
        c_bus.shutdown()
    twin = robot.twin
    assert robot.controller_seen and script["stalled"]
    assert twin.axes[0].state == AXIS_STATE_CLOSED_LOOP_CONTROL  # type: ignore[attr-defined]
    assert twin.watchdog_trips == 0 and twin.axes[0].error == 0  # type: ignore[attr-defined]
