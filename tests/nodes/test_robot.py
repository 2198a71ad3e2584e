"""The virtual robot node."""

from __future__ import annotations

import math
import threading
from collections.abc import Callable

import can

from hilbridge.codec import Codec
from hilbridge.nodes.robot import RobotNode


def test_robot_infinite_duration_runs_until_stop(make_bus: Callable[[], can.BusABC]) -> None:
    robot = RobotNode(make_bus(), codec=Codec(), lockstep=True, lockstep_timeout=0.001)
    stop = threading.Event()

    def on_period(node: RobotNode) -> None:
        if node.k >= 3:
            stop.set()

    assert robot.run(stop, duration=math.inf, on_period=on_period)["periods"] == 3
