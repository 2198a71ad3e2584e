"""The codec's hot-path methods give exactly what the generic encode/decode give."""

from __future__ import annotations

import dataclasses
import math

import pytest

from hilbridge.codec import (
    Codec,
    ControllerState,
    ControllerStatusFrame,
    DriveUnit,
    PositionFrame,
    WheelCommandFrame,
)

VALUES = [0.0, -0.0, 1.2345, -4.9999, 5.0004, 7.5, -7.0, 1.6004, -1.7, math.nan, math.inf, 3, True]


def test_encode_wheel_equals_encode() -> None:
    fast, slow = Codec(), Codec()
    for i, speed in enumerate(VALUES):
        for angle in VALUES:
            unit = DriveUnit(i % 4)
            brake = i % 3 == 0
            msg, sat = fast.encode_wheel(unit, speed, angle, bool(i % 2), brake)
            enc = slow.encode(WheelCommandFrame(unit, speed, angle, bool(i % 2), brake))
            assert bytes(msg.data) == bytes(enc.message.data)
            assert (msg.arbitration_id, msg.dlc, msg.is_extended_id) == (
                enc.message.arbitration_id,
                enc.message.dlc,
                False,
            )
            assert sat == enc.saturated


def test_encode_wheel_rejects_unknown_unit() -> None:
    with pytest.raises(ValueError, match="unit"):
        Codec().encode_wheel(4, 0.0, 0.0)


def test_encode_with_counter() -> None:
    """counter=: the frame carries that counter, the codec's own sequence does not move."""
    tx, rx = Codec(), Codec()
    first = tx.encode(PositionFrame(1.0, 2.0))
    forced = tx.encode(PositionFrame(1.5, 2.5), counter=9)
    second = tx.encode(PositionFrame(1.0, 2.0))
    assert rx.decode(first.message).counter == 0  # type: ignore[union-attr]
    rx.reset_counters()
    decoded = rx.decode(forced.message)
    assert isinstance(decoded, PositionFrame) and decoded.counter == 9 and decoded.x == 1.5
    rx.reset_counters()
    assert rx.decode(second.message).counter == 1  # type: ignore[union-attr]
    msg, _ = tx.encode_wheel(DriveUnit.RL, 1.0, 0.1, counter=15)
    assert msg.data[1] & 0x0F == 15
    with pytest.raises(ValueError, match="counter"):
        tx.encode(PositionFrame(0.0, 0.0), counter=16)
    with pytest.raises(TypeError, match="counter"):
        tx.encode(PositionFrame(0.0, 0.0), counter=1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="counter"):
        tx.encode(ControllerStatusFrame(ControllerState.INIT, 0, 0, 1, 0, 0), counter=1)


def test_decoded_position_is_an_ordinary_frame() -> None:
    """The decode fast path builds a frame equal to (and hashed like) a constructed one."""
    tx, rx = Codec(), Codec()
    tx.encode(PositionFrame(0.0, 0.0))  # counter 0 not sent: the next one follows a loss
    got = rx.decode(tx.encode(PositionFrame(-3.25, 7.5, quality=2)).message)
    want = PositionFrame(-3.25, 7.5, 2, 1, 0)
    assert got == want and hash(got) == hash(want) and repr(got) == repr(want)
    assert dataclasses.asdict(got) == dataclasses.asdict(want)  # type: ignore[arg-type]
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.x = 1.0  # type: ignore[misc, union-attr]


def test_receive_ids_and_filters() -> None:
    c = Codec()
    ctl = set(c.receive_ids("controller"))
    assert c.position_id in ctl and not ctl & set(c.command_ids.values())
    rob = set(c.receive_ids("robot"))
    assert set(c.command_ids.values()) <= rob and c.position_id not in rob
    filters = c.can_filters("robot")
    assert {f["can_id"] for f in filters} == {0x100, 0x600}
    assert all(f["can_mask"] == 0x700 and not f["extended"] for f in filters)

    def passes(fid: int) -> bool:
        return any(fid & f["can_mask"] == f["can_id"] for f in filters)

    assert all(passes(fid) for fid in rob)  # every consumed ID passes
    assert passes(0x1A5) and passes(0x6A5)  # unknown IDs in our space: seen, counted
    # a high-priority babbler and a CANopen heartbeat: dropped
    assert not passes(0x000) and not passes(0x0FF) and not passes(0x701)
    with pytest.raises(ValueError, match="node"):
        c.receive_ids("babbler")
