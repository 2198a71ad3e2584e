"""The node endpoint: what it logs and counts when the bus drops a frame."""

from __future__ import annotations

import itertools

import can

from hilbridge.codec import Codec
from hilbridge.faults import (
    FaultRule,
    FaultyBus,
)

_channels = itertools.count()


def test_endpoint_does_not_log_frames_dropped_on_send(
    pair: tuple[can.BusABC, can.BusABC],
) -> None:
    """A frame a FaultyBus drops on send is not the node's sent frame: not logged, counted."""
    from hilbridge.codec import DriveUnit, WheelCommandFrame
    from hilbridge.nodes.endpoint import Endpoint

    a, b = pair
    codec = Codec()
    fl = codec.command_ids[DriveUnit.FL]
    faulty = FaultyBus(a, [FaultRule("drop", ids=frozenset({fl}), direction="tx")], own_inner=False)
    logged: list[can.Message] = []
    ep = Endpoint(faulty, codec, [logged.append])
    for unit in DriveUnit:
        assert ep.send(WheelCommandFrame(unit, 1.0, 0.0)) is not None
    ep.send(WheelCommandFrame(DriveUnit.FL, 1.0, 0.0))
    received = []
    while (m := b.recv(0.0)) is not None:
        received.append(m.arbitration_id)
    assert fl not in received and len(received) == 3
    assert [m.arbitration_id for m in logged] == received
    assert ep.tx_dropped == 2 and ep.frames_tx == 3 and ep.counters()["tx_dropped"] == 2
    faulty.shutdown()
