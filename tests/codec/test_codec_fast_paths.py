"""The codec's hot-path methods give exactly what the generic encode/decode give."""

from __future__ import annotations

import dataclasses
import math
import random

import can
import numpy as np
import pytest

from hilbridge.codec import (
    Codec,
    ControllerState,
    ControllerStatusFrame,
    DriveUnit,
    Encoded,
    PositionFrame,
    WheelCommandFrame,
)
from hilbridge.codec.dbc import finite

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


# ---------------------------------------------------------------- the hot paths of a tick
#
# decode (position, E2E check included), encode_wheel and the controller status each have a
# fast path in Codec (they buy several % of hilbridge bench's tick). Below: the generic path
# they stand for, and a comparison over many frames, usual and broken.


def generic_encode_wheel(
    codec: Codec,
    unit: int,
    speed: float,
    angle: float,
    enable: bool = True,
    brake: bool = False,
    *,
    counter: int | None = None,
) -> tuple[can.Message, tuple[str, ...]]:
    """What ``Codec.encode_wheel`` computes, through ``DbcCodec.pack`` (E2E counter and CRC)."""
    try:
        spec, sig_speed, sig_angle = codec._wheels[unit]
    except (KeyError, TypeError):
        raise ValueError(f"unit: unknown drive unit {unit!r}") from None
    saturated: list[str] = []
    try:  # (NaN compares False: non-finite values are out of range here)
        in_range = sig_speed.lo <= speed <= sig_speed.hi and sig_angle.lo <= angle <= sig_angle.hi
    except TypeError:
        in_range = False
    if not in_range:
        if finite(speed) and finite(angle):
            speed = sig_speed.clamp(float(speed), saturated)
            angle = sig_angle.clamp(float(angle), saturated)
        else:  # a broken command stops the wheel, steering held
            if not finite(speed):
                saturated.append("Speed")
            if finite(angle):
                angle = sig_angle.clamp(float(angle), saturated)
            else:
                saturated.append("Angle")
                angle = codec._last_angle[spec.key]
            speed, brake = 0.0, True
    codec._last_angle[spec.key] = angle
    data = {
        "Enable": 1 if enable else 0,
        "Brake": 1 if brake else 0,
        "Speed": speed,
        "Angle": angle,
    }
    return codec.pack(spec, data, counter), tuple(saturated)


def generic_encode_status(
    codec: Codec, frame: ControllerStatusFrame, counter: int | None = None
) -> Encoded:
    """What ``Codec.encode(ControllerStatusFrame)`` computes: ``DbcCodec.encode_values``."""
    values = {
        "State": frame.state,
        "Error": frame.error,
        "P3Hat": frame.p3_hat,
        "P4Hat": frame.p4_hat,
        "Latency": frame.latency_ms,
        "Overruns": frame.overruns,
    }
    return codec.encode_values(codec._spec(ControllerStatusFrame), values, counter=counter)


def generic_codec() -> Codec:
    """A codec whose position decode always takes the generic path (decode_values)."""
    codec = Codec()
    codec._decode_position_fast = lambda msg: None  # type: ignore[method-assign]
    return codec


def _same_message(a: can.Message, b: can.Message) -> None:
    assert bytes(a.data) == bytes(b.data)
    assert (a.arbitration_id, a.dlc, a.is_extended_id, a.is_fd, a.is_remote_frame) == (
        b.arbitration_id,
        b.dlc,
        b.is_extended_id,
        b.is_fd,
        b.is_remote_frame,
    )


def _position_stream(seed: int, n: int) -> list[object]:
    """Position frames as a sensor sends them, with every kind of damage mixed in."""
    rng = random.Random(seed)
    tx = Codec()
    pos = tx.db.get_message_by_name("Position")
    out: list[object] = []
    for k in range(n):
        x = rng.uniform(-30.0, 30.0)
        y = rng.uniform(-30.0, 30.0)
        quality = rng.choice([0, 0, 0, 1, 7, 15])
        roll = rng.random()
        if roll < 0.05:  # frames lost on the way: the counter jumps
            for _ in range(rng.choice([1, 2, 6, 7, 8, 12])):
                tx.encode(PositionFrame(x, y))
        msg = tx.encode(PositionFrame(x, y, quality)).message
        data = bytearray(msg.data)
        roll = rng.random()
        if roll < 0.04:  # a bit flipped on the bus: bad CRC
            data[rng.randrange(8)] ^= 1 << rng.randrange(8)
            msg = can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False)
        elif roll < 0.07:  # the same frame twice (counter repeated)
            out.append(msg)
        elif roll < 0.09:  # a stale frame: an old counter, valid CRC
            stale = (data[1] + rng.choice([8, 9, 12, 15])) & 0x0F
            out.append(_crafted(tx, pos, {"X": x, "Y": y, "Counter": stale}))
        elif roll < 0.11:  # out of the DBC range, valid CRC and next counter
            big = rng.choice([8000.5, 8100.0, -8300.0, 8388.0])
            values = {"X": big, "Y": y} if rng.random() < 0.5 else {"X": x, "Y": big}
            msg = _crafted(tx, pos, {**values, "Counter": data[1] & 0x0F})
        elif roll < 0.13:  # the wrong length
            cut = bytes(data[: rng.randrange(8)]) if rng.random() < 0.5 else bytes(data) + b"\0"
            msg = can.Message(arbitration_id=msg.arbitration_id, data=cut, is_extended_id=False)
        elif roll < 0.14:  # a DLC that disagrees with the data
            msg = can.Message(
                arbitration_id=msg.arbitration_id, data=data, dlc=7, is_extended_id=False
            )
            msg.dlc = 7
        elif roll < 0.15:  # error, remote, FD, extended: never a position
            kind = rng.randrange(4)
            msg = can.Message(
                arbitration_id=msg.arbitration_id,
                data=data,
                is_extended_id=kind == 3,
                is_error_frame=kind == 0,
                is_fd=kind == 2,
            )
            if kind == 1:
                msg = can.Message(
                    arbitration_id=msg.arbitration_id,
                    is_remote_frame=True,
                    dlc=8,
                    is_extended_id=False,
                )
        elif roll < 0.16:  # not a message at all, or one without data
            out.append(rng.choice([None, "junk", object()]))
            msg = can.Message(arbitration_id=msg.arbitration_id, dlc=8, is_extended_id=False)
            msg.data = None  # type: ignore[assignment]
        elif roll < 0.18:  # another frame in between (a command, a heartbeat)
            out.append(tx.encode(WheelCommandFrame(DriveUnit.FR, 0.5, 0.1)).message)
        if k == n // 2:  # the sender restarts
            tx.reset_counters()
        out.append(msg)
    return out


def _crafted(tx: Codec, db_msg: object, values: dict[str, float]) -> can.Message:
    data = {s.name: 0 for s in db_msg.signals}  # type: ignore[attr-defined]
    data.update(values)
    raw = db_msg.encode(data, strict=False)  # type: ignore[attr-defined]
    payload = bytearray(raw)
    spec = tx._spec(PositionFrame)
    payload[0] = spec.crc(raw)  # type: ignore[misc]
    return can.Message(arbitration_id=spec.frame_id, data=payload, is_extended_id=False)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_position_decode_equals_the_generic_path(seed: int) -> None:
    fast, generic = Codec(), generic_codec()
    calls = {"fast": 0, "accepted": 0}
    decode_fast = fast._decode_position_fast

    def counted(msg: can.Message) -> PositionFrame | None:
        got = decode_fast(msg)
        calls["fast"] += got is not None
        return got

    fast._decode_position_fast = counted  # type: ignore[method-assign]
    stream = _position_stream(seed, 4000)
    for msg in stream:
        a, b = fast.decode(msg), generic.decode(msg)  # type: ignore[arg-type]
        assert type(a) is type(b)
        assert a == b, msg
        if isinstance(a, PositionFrame):
            assert repr(a) == repr(b) and hash(a) == hash(b)
            calls["accepted"] += 1
    assert fast.rejections == generic.rejections
    assert (fast.skipped, fast.lost_frames) == (generic.skipped, generic.lost_frames)
    assert fast._rx._last == generic._rx._last and fast._rx._pending == generic._rx._pending
    # every kind of rejection was met, and most accepted frames took the fast path
    assert set(fast.rejections) >= {
        "crc",
        "counter_repeated",
        "counter_stale",
        "out_of_range",
        "dlc",
        "malformed",
        "error_frame",
        "remote",
        "unknown_id",
    }
    assert fast.skipped > 50
    assert calls["fast"] > 0.9 * calls["accepted"] > 3000


def test_position_decode_takes_the_fast_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """A usual position frame is decoded without decode_values; a damaged one goes through it."""
    tx, rx = Codec(), Codec()
    assert isinstance(rx.decode(tx.encode(PositionFrame(1.0, 2.0)).message), PositionFrame)

    def generic(msg: can.Message) -> object:
        raise AssertionError("generic path")

    monkeypatch.setattr(rx, "decode_values", generic)
    got = rx.decode(tx.encode(PositionFrame(1.5, 2.5, 3)).message)
    assert got == PositionFrame(1.5, 2.5, 3, 1, 0)
    bad = tx.encode(PositionFrame(1.5, 2.5)).message
    bad.data[3] ^= 0x10
    with pytest.raises(AssertionError, match="generic path"):
        rx.decode(bad)


def test_encode_wheel_equals_the_generic_path() -> None:
    rng = random.Random(5)
    fast, generic = Codec(), Codec()
    values = VALUES + [rng.uniform(-8.0, 8.0) for _ in range(30)] + [np.float64(0.25), -1]
    for i in range(3000):
        unit = rng.randrange(4)
        speed, angle = rng.choice(values), rng.choice(values)
        enable, brake = rng.random() < 0.9, rng.random() < 0.1
        counter = rng.randrange(16) if rng.random() < 0.05 else None
        a, sat_a = fast.encode_wheel(unit, speed, angle, enable, brake, counter=counter)
        b, sat_b = generic_encode_wheel(generic, unit, speed, angle, enable, brake, counter=counter)
        _same_message(a, b)
        assert sat_a == sat_b, (speed, angle)
        if i == 1500:
            fast.reset_counters()
            generic.reset_counters()
    assert fast._tx._next == generic._tx._next and fast._last_angle == generic._last_angle
    for bad in (16, -1):
        with pytest.raises(ValueError, match="counter"):
            fast.encode_wheel(0, 0.0, 0.0, counter=bad)
    with pytest.raises(TypeError, match="counter"):
        fast.encode_wheel(0, 0.0, 0.0, counter=1.0)  # type: ignore[arg-type]
    assert fast._tx._next == generic._tx._next  # a refused counter changes nothing


def test_encode_wheel_takes_the_fast_path(monkeypatch: pytest.MonkeyPatch) -> None:
    codec = Codec()

    def generic(*args: object, **kwargs: object) -> object:
        raise AssertionError("generic path")

    monkeypatch.setattr(codec, "pack", generic)
    msg, sat = codec.encode_wheel(DriveUnit.RR, 1.0, -0.2)
    assert msg.arbitration_id == codec.command_ids[DriveUnit.RR] and sat == ()
    msg, sat = codec.encode_wheel(DriveUnit.RR, math.nan, 9.0)  # saturated: still no pack()
    assert sat == ("Speed", "Angle")


STATUS_VALUES = [
    0.0,
    -0.0,
    0.001,
    1.0,
    2.047,
    2.0475,
    2.1,
    -2.048,
    -3.0,
    16.383,
    17.0,
    40.95,
    41.0,
    4095,
    4096,
    -1,
    math.nan,
    math.inf,
    -math.inf,
    True,
]


def test_status_encode_equals_the_generic_path() -> None:
    rng = random.Random(9)
    fast, generic = Codec(), Codec()
    values = STATUS_VALUES + [rng.uniform(-3.0, 50.0) for _ in range(20)] + [np.float64(0.5)]
    for _ in range(3000):
        frame = ControllerStatusFrame(
            rng.choice([*ControllerState, 0, 3, 4, -1, 2.6, math.nan]),  # type: ignore[arg-type]
            rng.choice(values),
            rng.choice(values),
            rng.choice(values),
            rng.choice(values),
            rng.choice([0, 1, 17, 4095, 4096, 10**6, -3, 2.5, 2.7, math.nan, np.int64(12)]),  # type: ignore[arg-type]
        )
        a, b = fast.encode(frame), generic_encode_status(generic, frame)
        _same_message(a.message, b.message)
        assert a.saturated == b.saturated, frame
    frame = ControllerStatusFrame(ControllerState.TRACKING, 0.1, 0.0, 1.0, 2.0, 0)
    for codec in (fast, generic):
        with pytest.raises(ValueError, match="counter"):
            codec.encode(frame, counter=1) if codec is fast else generic_encode_status(
                codec, frame, counter=1
            )


def test_status_encode_takes_the_fast_path(monkeypatch: pytest.MonkeyPatch) -> None:
    codec = Codec()
    usual = ControllerStatusFrame(ControllerState.TRACKING, 0.01, 0.02, 1.0, 1.5, 3)
    want = codec.encode(usual)

    def generic(*args: object, **kwargs: object) -> object:
        raise AssertionError("generic path")

    monkeypatch.setattr(codec, "encode_values", generic)
    got = codec.encode(usual)
    _same_message(got.message, want.message)
    with pytest.raises(AssertionError, match="generic path"):  # out of range: generic
        codec.encode(ControllerStatusFrame(ControllerState.TRACKING, 99.0, 0.0, 1.0, 1.5, 3))
