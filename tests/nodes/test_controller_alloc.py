"""No stalls from the loops: a tick leaves no Python object behind (counted over 1000 ticks).

A loop that keeps per-tick Python objects (records in a list, floats in a deque) grows the
heap and, with it, the time the garbage collector spends on every full collection. The
controller's tick (position frame in, four commands and the status out, history recorded)
and the robot's period (commands in, physics, position and statuses out, history recorded)
must leave the number of live objects and the traced memory as they found them.
"""

from __future__ import annotations

import gc
import itertools
import math
import os
import tracemalloc
from collections.abc import Callable, Iterator

import can
import pytest

from hilbridge.codec import Codec, DriveUnit, PositionFrame, WheelCommandFrame
from hilbridge.core.params import ControllerParams
from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.robot import RobotNode
from hilbridge.sdnotify import SystemdNotifier
from hilbridge.timing import ManualClock, QuietGc
from hilbridge.transport import open_bus

PERIOD = 0.01
WARMUP = 300
TICKS = 1000
_ids = itertools.count()


@pytest.fixture
def bus() -> Iterator[Callable[[str], can.BusABC]]:
    opened: list[can.BusABC] = []

    def make(channel: str) -> can.BusABC:
        b = open_bus(interface="virtual", channel=channel)
        opened.append(b)
        return b

    yield make
    for b in opened:
        b.shutdown()


def _measure(step: Callable[[int], None]) -> tuple[int, int, int, list[str]]:
    """Run ``step(i)`` for the warm-up, then count what ``TICKS`` more steps leave behind.

    With automatic collection off: live objects (``gc.get_objects()`` after a collection)
    over one run of ``TICKS`` steps, and the cyclic garbage that collection found; traced
    memory (``tracemalloc``, collected before each snapshot) over the next run (its
    snapshots are objects themselves). Returns (live objects added, unreachable objects
    collected, traced bytes added, the largest growth sites).
    """
    for i in range(WARMUP):
        step(i)
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        gc.collect()
        n0 = len(gc.get_objects())
        for i in range(WARMUP, WARMUP + TICKS):
            step(i)
        cyclic = gc.collect()
        n1 = len(gc.get_objects())
        tracemalloc.start()
        try:
            snap0 = tracemalloc.take_snapshot()
            for i in range(WARMUP + TICKS, WARMUP + 2 * TICKS):
                step(i)
            gc.collect()
            snap1 = tracemalloc.take_snapshot()
        finally:
            tracemalloc.stop()
    finally:
        if was_enabled:
            gc.enable()
    ignore = [tracemalloc.Filter(False, tracemalloc.__file__)]
    diff = snap1.filter_traces(ignore).compare_to(snap0.filter_traces(ignore), "lineno")
    grown = sum(d.size_diff for d in diff)
    top = [str(d) for d in diff[:5] if d.size_diff > 0]
    return n1 - n0, cyclic, grown, top


@pytest.mark.slow
def test_controller_tick_leaves_no_object(bus: Callable[[str], can.BusABC]) -> None:
    channel = f"test-alloc-c-{os.getpid()}-{next(_ids)}"
    b = bus(channel)  # nobody else on the channel: the commands go nowhere, as in a re-run
    clock = ManualClock(100.0)
    node = ControllerNode(
        b,
        ControllerParams(),
        clock=clock,
        record=2 * (WARMUP + 2 * TICKS),
        notifier=SystemdNotifier(None),
        budget=math.inf,  # no overrun log lines
        brake_on_exit=False,
    )
    sensor = Codec()
    # the robot on the reference path (plausible steps, the controller tracks throughout)
    msgs = []
    for k in range(WARMUP + 2 * TICKS):
        t = k * PERIOD
        msgs.append(sensor.encode(PositionFrame(2 * math.sin(t), 2 * math.cos(t))).message)

    def tick(i: int) -> None:
        clock.t = 100.0 + i * PERIOD
        node.handle(msgs[i])

    objects, cyclic, grown, top = _measure(tick)
    assert node.state.name == "TRACKING" and node.core.ticks == WARMUP + 2 * TICKS
    assert node.history is not None and len(node.history) == WARMUP + 2 * TICKS
    # (a few objects or bytes of noise are allowed; one per tick would be 1000 objects or
    # 24 kB: a float per tick)
    assert objects <= 5, objects
    assert cyclic == 0, cyclic  # nothing for the garbage collector to find
    assert grown <= 4096, (grown, top)


@pytest.mark.slow
def test_robot_period_leaves_no_object(bus: Callable[[str], can.BusABC]) -> None:
    channel = f"test-alloc-r-{os.getpid()}-{next(_ids)}"
    r_bus, c_bus = bus(channel), bus(channel)
    clock = ManualClock(100.0)
    robot = RobotNode(r_bus, clock=clock, record=WARMUP + 2 * TICKS + 1)
    controller = Codec()
    cmds = [
        [
            controller.encode(WheelCommandFrame(u, 1.0 + 0.001 * (k % 7), 0.1)).message
            for u in DriveUnit
        ]
        for k in range(WARMUP + 2 * TICKS)
    ]

    def period(i: int) -> None:
        robot.publish()
        for m in cmds[i]:
            c_bus.send(m)
        robot.collect(0.0)
        robot.advance()
        while c_bus.recv(0.0) is not None:  # what the robot sent: read and dropped
            pass

    objects, cyclic, grown, top = _measure(period)
    assert robot.commands_rx == 4 * (WARMUP + 2 * TICKS) and robot.watchdog_trips == 0
    assert robot.history is not None and len(robot.history) == WARMUP + 2 * TICKS
    assert objects <= 5, objects
    assert cyclic == 0, cyclic
    assert grown <= 4096, (grown, top)


def test_quiet_gc_keeps_collections_out_of_the_loop() -> None:
    """Between quiet points no collection runs, however much the loop allocates."""
    was_enabled = gc.isenabled()
    quiet = QuietGc(interval=1e9)  # no quiet collection during the test
    quiet.start()
    try:
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        n0 = quiet.pauses.count
        junk = [[i] for i in range(50_000)]  # would trigger many young collections
        del junk
        assert quiet.pauses.count == n0
        quiet._next = -math.inf  # a quiet point that is due
        quiet.quiet_point()
        assert quiet.pauses.count == n0 + 1 and quiet.pauses.max_s > 0
    finally:
        quiet.stop()
    assert gc.isenabled() == was_enabled and gc.get_freeze_count() == 0
