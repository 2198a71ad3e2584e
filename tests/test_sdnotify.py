"""sd_notify against a fake notify socket: a real AF_UNIX datagram socket (path and abstract)."""

from __future__ import annotations

import os
import socket
import uuid
import warnings
from collections.abc import Iterator
from pathlib import Path

import pytest

from hilbridge.sdnotify import SystemdNotifier


def _recv_all(sock: socket.socket) -> list[str]:
    out = []
    sock.setblocking(False)
    while True:
        try:
            out.append(sock.recv(4096).decode())
        except BlockingIOError:
            return out


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[tuple[str, socket.socket]]:
    path = tmp_path / "notify"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(path))
    yield str(path), sock
    sock.close()


@pytest.fixture
def abstract_socket() -> Iterator[tuple[str, socket.socket]]:
    name = f"hilbridge-test-{uuid.uuid4().hex}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(b"\0" + name.encode())
    yield "@" + name, sock
    sock.close()


@pytest.mark.parametrize("which", ["path_socket", "abstract_socket"])
def test_ready_watchdog_status_stopping(which: str, request: pytest.FixtureRequest) -> None:
    name, server = request.getfixturevalue(which)
    env = {"NOTIFY_SOCKET": name, "WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())}
    with SystemdNotifier.from_env(env) as n:
        assert n.enabled
        assert n.watchdog_timeout == pytest.approx(2.0)
        assert n.watchdog_interval == pytest.approx(1.0)
        n.ready()
        n.watchdog()
        n.status("tracking\nrate 100 Hz")
        n.stopping()
    assert _recv_all(server) == [
        "READY=1",
        "WATCHDOG=1",
        "STATUS=tracking rate 100 Hz",
        "STOPPING=1",
    ]


def test_unset_socket_is_noop() -> None:
    n = SystemdNotifier.from_env({})
    assert not n.enabled
    assert n.watchdog_interval is None
    assert n.notify("READY=1") is False
    n.ready()
    n.watchdog()
    n.close()


def test_no_watchdog_kicks_without_watchdog_usec(path_socket: tuple[str, socket.socket]) -> None:
    name, server = path_socket
    with SystemdNotifier.from_env({"NOTIFY_SOCKET": name}) as n:
        assert n.watchdog_interval is None
        n.watchdog()
        n.ready()
    assert _recv_all(server) == ["READY=1"]


def test_watchdog_for_other_pid_ignored(path_socket: tuple[str, socket.socket]) -> None:
    name, _ = path_socket
    env = {"NOTIFY_SOCKET": name, "WATCHDOG_USEC": "1000", "WATCHDOG_PID": str(os.getpid() + 1)}
    assert SystemdNotifier.from_env(env).watchdog_interval is None


def test_malformed_watchdog_usec_warns() -> None:
    with pytest.warns(RuntimeWarning, match="WATCHDOG_USEC"):
        n = SystemdNotifier.from_env({"NOTIFY_SOCKET": "@x", "WATCHDOG_USEC": "soon"})
    assert n.watchdog_interval is None


def test_missing_socket_warns_once_never_raises(tmp_path: Path) -> None:
    n = SystemdNotifier(str(tmp_path / "gone"), 1_000_000)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert n.notify("READY=1") is False
        n.watchdog()
        n.ready()
    n.close()
    assert len([w for w in caught if issubclass(w.category, RuntimeWarning)]) == 1


def test_controller_node_notifies_ready_and_watchdog(
    path_socket: tuple[str, socket.socket],
) -> None:
    """The controller node's loop sends READY=1, then WATCHDOG=1 while it tracks."""
    import math

    import can

    from hilbridge.codec import Codec, PositionFrame
    from hilbridge.nodes.controller import ControllerNode

    name, server = path_socket
    notifier = SystemdNotifier(name, watchdog_usec=2_000_000)  # the first kick is at once
    bus_c = can.Bus(interface="virtual", channel="sdnotify-node")
    bus_r = can.Bus(interface="virtual", channel="sdnotify-node")
    try:
        node = ControllerNode(bus_c, lockstep=True, notifier=notifier)
        robot = Codec()
        n = 60
        for k in range(n):
            t = k * node.period
            bus_r.send(robot.encode(PositionFrame(2 * math.sin(t), 2 * math.cos(t))).message)
        node.run(max_ticks=n, duration=10.0)
    finally:
        bus_c.shutdown()
        bus_r.shutdown()
        notifier.close()
    got = _recv_all(server)
    assert got[0] == "READY=1"
    assert "WATCHDOG=1" in got
    assert got[-1] == "STOPPING=1"
    assert all(g.split("=")[0] in {"READY", "WATCHDOG", "STATUS", "STOPPING"} for g in got)
