"""The fault wrapper and the proxy on real SocketCAN (vcan0): same code as on `virtual`.

Run through ``hil/with-vcan pytest -m vcan tests/test_faults_vcan.py`` where the host
kernel has no CAN.
"""

from __future__ import annotations

import threading
import time

import can
import pytest

from hilbridge.codec import Codec, PositionFrame
from hilbridge.faults import FaultRule, FaultScript, FaultyBus, run_proxy

pytestmark = pytest.mark.vcan


def test_faulty_socketcan_receiver() -> None:
    tx = can.Bus(interface="socketcan", channel="vcan0")
    rx = can.Bus(interface="socketcan", channel="vcan0")
    faulty = FaultyBus(
        rx,
        # rules apply in order: drop first, so every flipped frame is delivered
        FaultScript((FaultRule("drop", p=0.2), FaultRule("bitflip", p=0.3)), seed=4),
    )
    enc, dec = Codec(), Codec()
    out = []
    try:
        for k in range(60):
            tx.send(enc.encode(PositionFrame(x=k * 0.001, y=1.0)).message)
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline:
            msg = faulty.recv(0.2)
            if msg is None:
                break
            out.append(dec.decode(msg))
    finally:
        tx.shutdown()
        faulty.shutdown()
    accepted = [f for f in out if isinstance(f, PositionFrame)]
    assert len(out) == 60 - faulty.injected["drop"]
    assert dec.rejections["crc"] == faulty.injected["bitflip"] > 0
    assert len(accepted) == len(out) - faulty.injected["bitflip"]


def test_proxy_socketcan_to_virtual() -> None:
    node_a = can.Bus(interface="socketcan", channel="vcan0")
    proxy_a = can.Bus(interface="socketcan", channel="vcan0")
    proxy_b = can.Bus(interface="virtual", channel="vcan-proxy-test")
    node_b = can.Bus(interface="virtual", channel="vcan-proxy-test")
    stop = threading.Event()
    result = {}
    drop = FaultScript((FaultRule("drop", p=1.0, ids=frozenset({0x200})),))
    thread = threading.Thread(
        target=lambda: result.setdefault("p", run_proxy(proxy_a, proxy_b, drop, drop, stop))
    )
    thread.start()
    try:
        for i in range(5):
            node_a.send(can.Message(arbitration_id=0x100, data=bytes([i]), is_extended_id=False))
            node_a.send(can.Message(arbitration_id=0x200, data=bytes([i]), is_extended_id=False))
            node_b.send(can.Message(arbitration_id=0x300, data=bytes([i]), is_extended_id=False))
        got_b = [node_b.recv(2.0) for _ in range(5)]
        got_a = [node_a.recv(2.0) for _ in range(5)]
    finally:
        stop.set()
        thread.join(5)
        for bus in (node_a, proxy_a, proxy_b, node_b):
            bus.shutdown()
    assert [m.arbitration_id for m in got_b if m] == [0x100] * 5
    assert [m.arbitration_id for m in got_a if m] == [0x300] * 5
    assert result["p"].stats.forwarded == {"a->b": 5, "b->a": 5}
