"""The codec's exact answers, found by mutation testing (issue 16): each rejection as a whole
(reason, ID, what was wrong), the safe values of a broken frame, the counter on every path.

The specification is the DBC (``dbc/hilbridge.dbc``: IDs, DLCs, ranges) and the codec's
docstrings: decode never raises, a rejection names the frame and the check that failed;
encode saturates to the DBC range and reports only what it changed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from types import SimpleNamespace

import can
import pytest

from hilbridge.codec import (
    Codec,
    ControllerState,
    ControllerStatusFrame,
    DriveStatusFrame,
    DriveUnit,
    HeartbeatFrame,
    PositionFrame,
    Rejection,
    WheelCommandFrame,
)


def std(arbitration_id: int, data: bytes, **kw: object) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False, **kw)


def test_each_rejection_names_the_frame_and_the_check(
    tx: Codec, rx: Codec, craft: Callable[..., can.Message]
) -> None:
    pos = tx.encode(PositionFrame(1.0, 2.0)).message  # counter 0
    bad_crc = bytearray(pos.data)
    bad_crc[0] ^= 0xFF
    cases = [
        (
            can.Message(arbitration_id=0x110, is_error_frame=True, is_extended_id=False),
            Rejection("error_frame", 0x110, "CAN error frame"),
        ),
        (
            can.Message(arbitration_id=0x110, is_remote_frame=True, dlc=8, is_extended_id=False),
            Rejection("remote", 0x110, "remote frame"),
        ),
        (
            std(0x110, bytes(12), is_fd=True),
            Rejection("malformed", 0x110, "CAN FD frame on a classic CAN contract"),
        ),
        (
            can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=True),
            Rejection("unknown_id", 0x110, "extended ID 0x00000110"),
        ),
        (std(0x124, bytes(8)), Rejection("unknown_id", 0x124, "ID 0x124 not in the DBC")),
        (std(0x110, bytes(5)), Rejection("dlc", 0x110, "Position: DLC 5/5 bytes, want 8")),
        (
            std(0x110, bytes(bad_crc)),
            Rejection(
                "crc", 0x110, f"Position: CRC 0x{bad_crc[0]:02X}, computed 0x{pos.data[0]:02X}"
            ),
        ),
        (pos, None),  # accepted: counter 0
        (pos, Rejection("counter_repeated", 0x110, "Position: counter 0 repeated")),
        (
            craft(rx, "Position", {}, counter=9),
            Rejection("counter_stale", 0x110, "Position: counter 0 -> 9 (step 9 > 7)"),
        ),
        (
            craft(rx, "WheelCmd_FL", {"Speed": 5.5}, counter=0),
            Rejection("out_of_range", 0x101, "WheelCmd_FL.Speed = 5.5 outside [-5.0, 5.0]"),
        ),
    ]
    for msg, want in cases:
        got = rx.decode(msg)
        if want is None:
            assert isinstance(got, PositionFrame)
        else:
            assert got == want
    assert dict(rx.rejections) == {
        "error_frame": 1, "remote": 1, "malformed": 1, "unknown_id": 2, "dlc": 1, "crc": 1,
        "counter_repeated": 1, "counter_stale": 1, "out_of_range": 1,
    }  # fmt: skip


def test_a_dlc_field_that_disagrees_with_the_payload_is_rejected(tx: Codec, rx: Codec) -> None:
    """The DLC must match the DBC in both the field and the payload (a driver bug shows here)."""
    good = tx.encode(PositionFrame(1.0, 2.0)).message
    msg = std(good.arbitration_id, bytes(good.data), dlc=7, check=False)
    assert rx.decode(msg) == Rejection("dlc", 0x110, "Position: DLC 7/8 bytes, want 8")


def test_not_a_message_is_malformed_with_the_id_it_has(rx: Codec) -> None:
    r = rx.decode(SimpleNamespace(arbitration_id=0x110))  # type: ignore[arg-type]
    assert isinstance(r, Rejection) and (r.reason, r.arbitration_id) == ("malformed", 0x110)
    assert r.detail == (
        "AttributeError: 'types.SimpleNamespace' object has no attribute 'is_error_frame'"
    )
    for junk in (object(), SimpleNamespace(arbitration_id="x")):
        r = rx.decode(junk)  # type: ignore[arg-type]
        assert isinstance(r, Rejection) and (r.reason, r.arbitration_id) == ("malformed", -1)
        assert r.detail.startswith(("AttributeError: ", "TypeError: "))
    assert rx.rejections == {"malformed": 3}


def test_a_frame_builder_that_raises_is_a_counted_malformed_rejection(tx: Codec, rx: Codec) -> None:
    """decode never raises, even when the typed frame cannot be built from accepted values."""

    def broken(*args: object) -> object:
        raise ValueError("no such state")

    spec = rx.spec("ControllerStatus")
    spec.kind = replace(spec.kind, decode=broken)
    msg = tx.encode(ControllerStatusFrame(ControllerState.INIT, 0.1, 0.0, 0.0, 1.0, 0)).message
    assert rx.decode(msg) == Rejection("malformed", 0x130, "ValueError: no such state")
    assert rx.rejections == {"malformed": 1}


def test_encode_wheel_is_encode_with_the_frame_defaults(tx: Codec) -> None:
    """encode_wheel(unit, v, a) sends what WheelCommandFrame(unit, v, a) does: enable, no brake."""
    other = Codec()
    msg, sat = tx.encode_wheel(DriveUnit.FR, 1.0, 0.2)
    want = other.encode(WheelCommandFrame(DriveUnit.FR, 1.0, 0.2))
    assert bytes(msg.data) == bytes(want.message.data) and sat == want.saturated == ()
    d = Codec().decode(msg)
    assert isinstance(d, WheelCommandFrame) and d.enable and not d.brake


def test_a_range_limit_is_not_saturation_beside_an_out_of_range_value(tx: Codec) -> None:
    """+-5 m/s and +-1.6 rad are inside the DBC range: only the other signal is reported."""
    assert tx.encode_wheel(DriveUnit.FL, 5.0, 2.0)[1] == ("Angle",)
    assert tx.encode_wheel(DriveUnit.FL, -5.0, -2.0)[1] == ("Angle",)
    assert tx.encode_wheel(DriveUnit.FL, 6.0, 1.6)[1] == ("Speed",)
    assert tx.encode_wheel(DriveUnit.FL, -6.0, -1.6)[1] == ("Speed",)


def test_a_speed_that_is_not_a_number_stops_the_wheel(tx: Codec, rx: Codec) -> None:
    msg, sat = tx.encode_wheel(DriveUnit.RL, None, 0.3)  # type: ignore[arg-type]
    assert sat == ("Speed",)
    d = rx.decode(msg)
    assert isinstance(d, WheelCommandFrame)
    assert (d.speed, d.brake, d.angle) == (0.0, True, pytest.approx(0.3))


def test_every_protected_encode_path_sends_the_given_counter(tx: Codec) -> None:
    rx = Codec()
    wheel = tx.encode(WheelCommandFrame(DriveUnit.RR, 1.0, 0.0), counter=11).message
    no_fix = tx.encode(PositionFrame(math.nan, 1.0), counter=6).message
    assert wheel.data[1] & 0x0F == 11 and no_fix.data[1] & 0x0F == 6
    d = rx.decode(no_fix)
    assert isinstance(d, PositionFrame) and d.counter == 6
    # the codec's own sequence did not move
    assert tx.encode(PositionFrame(0.0, 0.0)).message.data[1] & 0x0F == 0


@pytest.mark.parametrize(
    "frame",
    [
        DriveStatusFrame(DriveUnit.FL, 0.0, 0.0, True, False, False, False),
        HeartbeatFrame(1, 0, 0),
    ],
)
def test_a_counter_for_an_unprotected_frame_is_a_programming_error(
    tx: Codec, frame: object
) -> None:
    with pytest.raises(ValueError, match="has no E2E counter"):
        tx.encode(frame, counter=1)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("x", "y", "saturated"),
    [(math.nan, 1.0, ("X",)), (1.0, math.inf, ("Y",)), (math.nan, -math.inf, ("X", "Y"))],
)
def test_no_fix_is_sent_at_the_origin_with_invalid_quality(
    tx: Codec, rx: Codec, x: float, y: float, saturated: tuple[str, ...]
) -> None:
    e = tx.encode(PositionFrame(x, y, 0))
    assert e.saturated == saturated
    assert rx.decode(e.message) == PositionFrame(0.0, 0.0, 15, 0, 0)


@pytest.mark.parametrize("alive", [math.nan, math.inf])
def test_a_non_finite_heartbeat_alive_is_sent_as_zero(tx: Codec, rx: Codec, alive: float) -> None:
    e = tx.encode(HeartbeatFrame(2, 3, alive))  # type: ignore[arg-type]
    assert rx.decode(e.message) == HeartbeatFrame(2, 3, 0)


def test_the_ids_are_the_dbcs() -> None:
    """The ID plan (docs/drives.md, dbc/hilbridge.dbc) as the codec exposes it."""
    c = Codec()
    units = list(DriveUnit)
    assert c.position_id == 0x110 and c.controller_status_id == 0x130
    assert c.command_ids == dict(zip(units, (0x101, 0x102, 0x103, 0x104), strict=True))
    assert c.drive_status_ids == dict(zip(units, (0x120, 0x121, 0x122, 0x123), strict=True))
    assert c.heartbeat_ids == {1: 0x681, 2: 0x682}


def test_a_first_command_without_an_angle_steers_straight_ahead(tx: Codec, rx: Codec) -> None:
    """No angle encoded yet: the held angle is 0 (straight ahead), on every unit."""
    for unit in DriveUnit:
        d = rx.decode(tx.encode_wheel(unit, 1.0, math.nan)[0])
        assert isinstance(d, WheelCommandFrame) and (d.angle, d.speed, d.brake) == (0.0, 0.0, True)


def test_encode_names_what_is_not_a_frame(tx: Codec) -> None:
    with pytest.raises(TypeError, match=r"^not a hilbridge frame: str$"):
        tx.encode("Position")  # type: ignore[arg-type]


def test_skipped_and_lost_frames_add_up(tx: Codec, rx: Codec) -> None:
    """Two accepted frames after losses: skipped counts both, lost_frames sums the losses."""
    frames = [tx.encode(PositionFrame(0.0, float(k))).message for k in range(8)]
    for k in (0, 2, 6):  # 1 lost, then 3 lost
        assert isinstance(rx.decode(frames[k]), PositionFrame)
    assert (rx.skipped, rx.lost_frames) == (2, 4)


def test_the_slow_packer_warning_says_why_and_points_outside_the_codec(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import hilbridge.codec.codec as codec_module

    monkeypatch.setattr(Codec, "_check_compiled", lambda self: False)
    with pytest.warns(RuntimeWarning) as record:
        Codec()
    (w,) = record.list
    assert str(w.message) == (
        "cantools is not using the compiled bitstruct.c: encode/decode are several "
        "times slower (reinstall bitstruct with its C extension)"
    )
    assert w.filename != codec_module.__file__  # at the caller (stacklevel), not in the codec
