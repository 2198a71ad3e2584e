"""A co-simulation of real time: the controller and the virtual robot on one simulated clock.

Both nodes run in one thread: the robot runs its own real-time loop (:meth:`RobotNode.run`,
deadlines on the fake clock); whenever it waits, the fake clock advances and the controller
is polled at each of its timer deadlines. The robot's frames are stamped with simulated time
(and keep it: ``preserve_timestamps``); so are the controller's when ``stamp_controller``.
Import as ``from cosim import ...`` (tests/ is on pythonpath).
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import can

from hilbridge.core.drive import RobotParams
from hilbridge.core.params import ControllerParams
from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.robot import RobotNode
from hilbridge.timing import ManualClock
from hilbridge.transport import open_bus

_ids = itertools.count()


class CoSim:
    """Advances simulated time, polling the controller at each of its deadlines."""

    def __init__(self, clock: ManualClock) -> None:
        self.clock = clock
        self.controller: ControllerNode | None = None

    def run_controller(self) -> None:
        assert self.controller is not None
        while self.controller.poll(0.0):
            pass

    def advance(self, dt: float) -> None:
        """Let ``dt`` s pass; the controller runs whenever its timer is due meanwhile."""
        assert self.controller is not None
        t_end = self.clock.t + max(dt, 0.0)
        while True:
            due = self.controller.next_timer
            if due > t_end:
                break
            self.clock.t = max(self.clock.t, due)
            self.run_controller()
            if self.controller.next_timer <= due:  # no progress: nothing more is due
                break
        self.clock.t = t_end
        self.run_controller()


class ClockedBus(can.BusABC):
    """A bus on a simulated clock: a receive that waits lets simulated time pass.

    ``advance(dt)`` moves the simulation on by ``dt`` seconds when nothing is waiting.
    """

    def __init__(self, inner: can.BusABC, advance: Callable[[float], object], channel: str) -> None:
        super().__init__(channel=channel)
        self.inner = inner
        self.advance = advance

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        # (BusABC.recv would count the timeout in wall time)
        msg = self.inner.recv(0.0)
        if msg is None and timeout:
            self.advance(timeout)
            msg = self.inner.recv(0.0)
        return msg

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


class RobotSideBus(ClockedBus):
    """The robot's bus: stamps sent frames with simulated time; a receive lets time pass."""

    def __init__(self, inner: can.BusABC, sim: CoSim) -> None:
        super().__init__(inner, sim.advance, channel="cosim")
        self.sim = sim

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        msg.timestamp = self.sim.clock.t
        self.inner.send(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        self.sim.run_controller()
        return super().recv(timeout)


class StampingBus(can.BusABC):
    """The controller's bus: stamps what it sends with simulated time."""

    def __init__(self, inner: can.BusABC, clock: ManualClock) -> None:
        super().__init__(channel="cosim-controller")
        self.inner = inner
        self.clock = clock
        #: called before each send (e.g. to let time pass: a node preempted while sending)
        self.before_send: Callable[[can.Message], None] | None = None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.before_send is not None:
            self.before_send(msg)
        msg.timestamp = self.clock.t
        self.inner.send(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


@contextmanager
def cosim_pair(
    params: ControllerParams | None = None,
    *,
    robot: RobotParams | None = None,
    stamp_controller: bool = False,
    **controller_kw: object,
) -> Iterator[tuple[RobotNode, ControllerNode, ManualClock, CoSim]]:
    """A robot and a controller on a private virtual channel and one simulated clock."""
    channel = f"test-cosim-{os.getpid()}-{next(_ids)}"
    clock = ManualClock(1000.0)  # the simulated clock both nodes read (0: "not stamped")
    sim = CoSim(clock)
    buses: list[can.BusABC] = []
    try:
        # the robot's frames keep their (simulated) timestamps on the way to the controller
        r_inner = open_bus(interface="virtual", channel=channel, preserve_timestamps=True)
        buses.append(r_inner)
        r_bus = RobotSideBus(r_inner, sim)
        buses.append(r_bus)
        c_bus: can.BusABC = open_bus(
            interface="virtual", channel=channel, preserve_timestamps=stamp_controller
        )
        buses.append(c_bus)
        if stamp_controller:
            c_bus = StampingBus(c_bus, clock)
            buses.append(c_bus)
        params = params if params is not None else ControllerParams()
        controller = ControllerNode(
            c_bus,
            params,
            clock=clock,
            record=True,
            brake_on_exit=False,
            **controller_kw,  # type: ignore[arg-type]
        )
        sim.controller = controller
        node = RobotNode(
            r_bus,
            robot,
            clock=clock,
            # the controller's frames carry simulated time only when it stamps them
            rx_clock=clock if stamp_controller else None,
            sleep=sim.advance,
            record=True,
            rate_hz=params.rate_hz,
        )
        yield node, controller, clock, sim
    finally:
        for bus in reversed(buses):
            bus.shutdown()
