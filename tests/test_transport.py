"""Bus options and opening: python-can conventions, defaults, errors that name the bus."""

from __future__ import annotations

import argparse
import errno
import itertools
import logging
import os

import can
import pytest

from hilbridge import transport
from hilbridge.faults import (
    FaultRule,
    FaultyBus,
    classify_can_error,
)
from hilbridge.timing import ManualClock


@pytest.fixture
def no_can_config(monkeypatch: pytest.MonkeyPatch, tmp_path: object) -> None:
    """No CAN_* variables and no python-can config file in HOME."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(transport.can.util, "CONFIG_FILES", [])
    monkeypatch.setattr(transport.can, "rc", {})


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    transport.add_bus_arguments(p)
    return p.parse_args(list(argv))


def test_default_is_vcan_or_virtual(no_can_config: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(transport, "socketcan_available", lambda channel="vcan0": False)
    assert transport.bus_kwargs_from_args(_args()) == {
        "interface": "virtual",
        "channel": transport.VIRTUAL_CHANNEL,
    }
    monkeypatch.setattr(transport, "socketcan_available", lambda channel="vcan0": True)
    assert transport.bus_kwargs_from_args(_args()) == {"interface": "socketcan", "channel": "vcan0"}


def test_explicit_options_win(no_can_config: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    kw = transport.bus_kwargs_from_args(_args("-i", "virtual", "-c", "x", "-b", "250000"))
    assert kw == {"interface": "virtual", "channel": "x", "bitrate": 250000}


def test_python_can_env_is_honoured(no_can_config: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    kw = transport.bus_kwargs_from_args(_args())
    assert "interface" not in kw  # left to python-can, which reads the same variables
    bus = transport.open_bus(**kw)
    try:
        assert bus.channel_info.endswith("from-env")
    finally:
        bus.shutdown()
    assert transport.is_in_process(kw)


def test_channel_alone_keeps_default_interface(
    no_can_config: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(transport, "socketcan_available", lambda channel="vcan0": False)
    assert transport.bus_kwargs_from_args(_args("-c", "mine")) == {
        "interface": "virtual",
        "channel": "mine",
    }


def test_open_bus_error_names_the_bus() -> None:
    with pytest.raises(transport.can.CanError):
        transport.open_bus(interface="socketcan", channel="no-such-can-if")


def test_unknown_interface_error_names_the_bus() -> None:
    with pytest.raises(transport.can.CanInitializationError, match="cannot open CAN bus no-such"):
        transport.open_bus(interface="no-such-interface", channel="x")


def test_unknown_configured_interface_is_an_error(
    no_can_config: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 13 (behaviour change): a typo in CAN_INTERFACE was a warning followed by a run
    on the in-process virtual bus; it is an error naming where it came from."""
    monkeypatch.setattr(transport, "socketcan_available", lambda channel="vcan0": False)
    monkeypatch.setenv("CAN_INTERFACE", "socketcn")  # a typo
    with pytest.raises(transport.BusError, match=r"CAN_INTERFACE=socketcn.*-i/--interface"):
        transport.resolve_bus_kwargs({})
    # an explicit interface does not read python-can's configuration at all
    assert transport.resolve_bus_kwargs({"interface": "virtual"})["interface"] == "virtual"


@pytest.mark.parametrize(
    ("code", "hint"),
    [
        (errno.EAFNOSUPPORT, "this kernel has no SocketCAN .*hil/with-vcan"),
        (errno.ENODEV, "no network interface 'can7'.*hil/can-up can7"),
    ],
)
def test_socketcan_errors_say_what_to_do(
    monkeypatch: pytest.MonkeyPatch, code: int, hint: str
) -> None:
    """Issue 13: "-i socketcan" on a kernel without CAN said only "[Errno 97] Address
    family not supported by protocol"."""

    def refuse(**kwargs: object) -> None:
        raise OSError(code, os.strerror(code))

    monkeypatch.setattr(transport.can, "Bus", refuse)
    with pytest.raises(transport.BusError, match=f"cannot open CAN bus socketcan:can7: .*{hint}"):
        transport.open_bus(interface="socketcan", channel="can7")


def test_no_configured_interface_is_not_a_warning(
    no_can_config: None, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Nothing configured anywhere is the normal case: the default, silently."""
    monkeypatch.setattr(transport, "socketcan_available", lambda channel="vcan0": False)
    with caplog.at_level(logging.WARNING, logger="hilbridge.transport"):
        assert transport.resolve_bus_kwargs({})["interface"] == "virtual"
    assert not caplog.records


_channels = itertools.count()


def test_reopening_bus_survives_interface_down() -> None:
    """ENETDOWN closes the bus, the node is told once, then reopens follow the backoff."""
    from hilbridge.core.safety import Backoff
    from hilbridge.transport import ReopeningBus

    channel = f"faults-reopen-{next(_channels)}"
    peer = can.Bus(interface="virtual", channel=channel)
    clock = ManualClock()
    opened: list[FaultyBus] = []
    fail_opens = [2]  # the interface is still down for the first two reopen attempts

    def factory() -> can.BusABC:
        if opened and fail_opens[0] > 0:
            fail_opens[0] -= 1
            raise can.CanInitializationError("no such device")
        inner = can.Bus(interface="virtual", channel=channel)
        # the first bus goes down at t = 1 s
        rules = [FaultRule("interface_down", start=1.0)] if not opened else []
        bus = FaultyBus(inner, rules, clock=clock)
        opened.append(bus)
        return bus

    bus = ReopeningBus(factory, Backoff(initial=0.1, factor=2.0, maximum=1.0), clock=clock)
    msg = can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False)
    try:
        bus.send(msg)
        assert peer.recv(0.1) is not None
        clock.t = 1.0
        with pytest.raises(can.CanOperationError) as err:
            bus.send(msg)
        assert classify_can_error(err.value) == "interface_down"
        assert not bus.is_up and bus.state is can.BusState.ERROR
        assert opened[0]._is_shutdown  # the failed bus was closed
        # before the first backoff delay: no attempt, a clean refusal, recv returns None
        clock.t = 1.05
        with pytest.raises(can.CanOperationError):
            bus.send(msg)
        assert bus.recv(0) is None and bus.reopen_attempts == 0
        clock.t = 1.1  # attempt 1 fails -> next after 0.2 s
        assert bus.recv(0) is None and bus.reopen_attempts == 1
        clock.t = 1.25
        assert bus.recv(0) is None and bus.reopen_attempts == 1
        clock.t = 1.3  # attempt 2 fails -> next after 0.4 s
        assert bus.recv(0) is None and bus.reopen_attempts == 2
        clock.t = 1.71  # attempt 3 (due at 1.3 + 0.4 s) succeeds
        bus.send(msg)
        assert bus.reopens == 1 and bus.is_up and bus.down_reason is None
        assert peer.recv(0.1) is not None
        peer.send(msg)
        assert bus.recv(0.1) is not None
    finally:
        bus.shutdown()
        peer.shutdown()
    assert all(b._is_shutdown for b in opened)


def test_reopening_bus_keeps_its_filters_and_the_inner_channel_info() -> None:
    """Receive filters set on the wrapper reach every inner bus, the reopened ones too."""
    from hilbridge.core.safety import Backoff
    from hilbridge.transport import ReopeningBus

    channel = f"transport-filters-{next(_channels)}"
    clock = ManualClock()
    opened: list[can.BusABC] = []

    def factory() -> can.BusABC:
        opened.append(can.Bus(interface="virtual", channel=channel))
        return opened[-1]

    bus = ReopeningBus(factory, Backoff(initial=0.1), clock=clock)
    peer = can.Bus(interface="virtual", channel=channel)
    try:
        assert bus.channel_info == opened[0].channel_info
        filters = [{"can_id": 0x100, "can_mask": 0x700, "extended": False}]
        bus.set_filters(filters)
        assert opened[0].filters == filters
        bus._went_down("interface_down")  # what a failing send or receive does
        clock.t = 0.2
        assert bus.recv(0) is None and bus.reopens == 1
        assert opened[1].filters == filters
        peer.send(can.Message(arbitration_id=0x200, data=b"", is_extended_id=False))
        peer.send(can.Message(arbitration_id=0x110, data=b"", is_extended_id=False))
        got = bus.recv(0.1)
        assert got is not None and got.arbitration_id == 0x110
    finally:
        bus.shutdown()
        peer.shutdown()


def test_open_reopening_bus_fails_at_once_when_the_bus_cannot_open() -> None:
    with pytest.raises(transport.BusError, match="no-such-interface"):
        transport.open_reopening_bus(interface="no-such-interface", channel="x")
