"""Controller node: systemd watchdog policy, handle()/exit_commands(), receive filters."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import can
import pytest

from hilbridge.codec import ID_BLOCK_MASK, Codec, PositionFrame, WheelCommandFrame
from hilbridge.core.safety import ControllerState
from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.robot import RobotNode
from hilbridge.timing import ManualClock


class _Notifier:
    """Counts watchdog kicks; WATCHDOG_USEC = 2 s (kick interval 1 s)."""

    watchdog_interval = 1.0

    def __init__(self) -> None:
        self.kicks: list[float] = []
        self.clock: ManualClock | None = None

    def ready(self) -> None: ...
    def status(self, text: str) -> None: ...
    def stopping(self) -> None: ...

    def watchdog(self) -> None:
        self.kicks.append(self.clock.t if self.clock is not None else math.nan)


class _BrokenBus(can.BusABC):
    """recv and/or send fail as on a dead interface."""

    def __init__(self, fail_recv: bool, fail_send: bool) -> None:
        super().__init__(channel="broken")
        self.fail_recv = fail_recv
        self.fail_send = fail_send

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail_send:
            raise can.CanOperationError("send failed: network is down", error_code=100)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.fail_recv:
            raise can.CanOperationError("recv failed: network is down", error_code=100)
        return None, False


def _node(bus: can.BusABC, clock: ManualClock, **kw: Any) -> tuple[ControllerNode, _Notifier]:
    notifier = _Notifier()
    notifier.clock = clock
    node = ControllerNode(bus, notifier=notifier, clock=clock, **kw)
    return node, notifier


def _spin(node: ControllerNode, clock: ManualClock, seconds: float, step: float = 0.01) -> None:
    for _ in range(round(seconds / step)):
        clock.t += step
        node.poll(0.0)


def test_watchdog_kicked_in_init_without_sensor(make_bus: Callable[[], can.BusABC]) -> None:
    """No position frame ever (INIT): the loop is alive, systemd must not restart it."""
    clock = ManualClock(100.0)
    node, notifier = _node(make_bus(), clock)
    _spin(node, clock, 3.0)
    assert node.state is ControllerState.INIT
    # one kick per half interval (0.5 s) over 3 s
    assert 5 <= len(notifier.kicks) <= 7
    assert max(b - a for a, b in zip(notifier.kicks, notifier.kicks[1:], strict=False)) < 0.6


def test_watchdog_kicked_in_safe_stop(make_bus: Callable[[], can.BusABC]) -> None:
    """The sensor falls silent: SAFE_STOP, zero speed commanded, watchdog still fed."""
    clock = ManualClock(100.0)
    bus_c, bus_r = make_bus(), make_bus()
    node, notifier = _node(bus_c, clock)
    robot = Codec()
    for k in range(20):
        bus_r.send(robot.encode(PositionFrame(3.0 + 0.01 * k, 1.0)).message)
        clock.t += node.period
        while node.poll(0.0):
            pass
    assert node.state is ControllerState.TRACKING
    _spin(node, clock, 0.2)  # silence: degrade, then stop
    assert node.state is ControllerState.SAFE_STOP
    n0 = len(notifier.kicks)
    _spin(node, clock, 3.0)
    assert node.state is ControllerState.SAFE_STOP
    assert len(notifier.kicks) - n0 >= 5
    # and it kept commanding zero speed with brake meanwhile
    last = None
    while (msg := bus_r.recv(0.0)) is not None:
        item = robot.decode(msg)
        if isinstance(item, WheelCommandFrame):
            last = item
    assert last is not None and last.brake and last.speed == 0.0


@pytest.mark.parametrize("fail_recv, fail_send", [(True, False), (False, True)])
def test_watchdog_not_kicked_on_dead_bus(fail_recv: bool, fail_send: bool) -> None:
    """A bus whose receive or send fails is not healthy: systemd may restart us."""
    clock = ManualClock(100.0)
    bus = _BrokenBus(fail_recv, fail_send)
    try:
        node, notifier = _node(bus, clock)
        _spin(node, clock, 3.0)
        assert notifier.kicks == []
        assert node.state is ControllerState.SAFE_STOP
        assert node.endpoint.down or node.endpoint.send_failed
    finally:
        bus.shutdown()


def test_handle_and_exit_commands_match_poll_and_run(make_bus: Callable[[], can.BusABC]) -> None:
    """handle(msg) is what poll() does with a received frame; exit_commands() the exit brake."""
    bus_r = make_bus()
    robot = Codec()
    msgs = [robot.encode(PositionFrame(3.0 + 0.02 * k, 1.0 + 0.01 * k)).message for k in range(30)]

    def sent_by(drive: Callable[[ControllerNode, list[can.Message]], None]) -> list[bytes]:
        out: list[can.Message] = []
        node = ControllerNode(
            make_bus(), lockstep=True, listeners=[out.append], notifier=_Notifier()
        )
        drive(node, out)
        return [bytes(m.data) for m in out if m.arbitration_id in node.codec.command_ids.values()]

    def by_poll(node: ControllerNode, out: list[can.Message]) -> None:
        for m in msgs:
            bus_r.send(m)
            assert node.poll(1.0)
        node.brake_on_exit = True
        node.run(max_ticks=1)  # returns at once (k + 1 >= 1) and sends the exit brake

    def by_handle(node: ControllerNode, out: list[can.Message]) -> None:
        for m in msgs:
            node.handle(m)
        node.exit_commands()

    a = sent_by(by_poll)
    b = sent_by(by_handle)
    assert len(a) == 4 * 31 and a == b
    while bus_r.recv(0.0) is not None:
        pass


def test_receive_filters(make_bus: Callable[[], can.BusABC]) -> None:
    """rx_filters=True: the bus passes only the ID blocks the node consumes from (SocketCAN)."""
    bus_c, bus_x = make_bus(), make_bus()
    node = ControllerNode(bus_c, lockstep=True, notifier=_Notifier(), rx_filters=True)
    codec = Codec()
    foreign = can.Message(arbitration_id=0x000, data=b"\x00" * 8, is_extended_id=False)
    command = codec.encode(WheelCommandFrame(0, 1.0, 0.0)).message  # the controller's own
    position = codec.encode(PositionFrame(3.0, 1.0)).message
    for m in (foreign, command, position):
        bus_x.send(m)
    got = []
    while (m := node.endpoint.recv_message(0.05)) is not None:
        got.append(m.arbitration_id)
    # the babbler's 0x000 is dropped by the filter; the command block (0x100) passes
    assert got == [command.arbitration_id, codec.position_id]
    # the default on a non-SocketCAN bus: no filters (everything is seen and counted)
    plain = ControllerNode(make_bus(), lockstep=True, notifier=_Notifier())
    assert plain.endpoint.bus.filters is None
    robot = RobotNode(make_bus(), rx_filters=True)
    blocks = {f["can_id"] for f in robot.endpoint.bus.filters or []}
    assert blocks == {fid & ID_BLOCK_MASK for fid in codec.receive_ids("robot")}
    assert not math.isnan(node.period)
