"""decode never raises: every bad frame is a counted Rejection with the right reason."""

from __future__ import annotations

import math
from collections.abc import Callable

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilbridge.codec import (
    REJECTION_REASONS,
    Codec,
    ControllerStatusFrame,
    DriveUnit,
    PositionFrame,
    Rejection,
    WheelCommandFrame,
)

RX = Codec()


def reason(r: object) -> str:
    assert isinstance(r, Rejection), r
    assert r.reason in REJECTION_REASONS
    return r.reason


def test_unknown_standard_id(rx: Codec) -> None:
    r = rx.decode(can.Message(arbitration_id=0x124, data=bytes(8), is_extended_id=False))
    assert reason(r) == "unknown_id" and r.arbitration_id == 0x124
    assert rx.rejections == {"unknown_id": 1}


def test_extended_id_even_with_a_known_number(rx: Codec) -> None:
    msg = can.Message(arbitration_id=rx.position_id, data=bytes(8), is_extended_id=True)
    assert reason(rx.decode(msg)) == "unknown_id"


@pytest.mark.parametrize("n", [0, 1, 5, 7])
def test_wrong_dlc(tx: Codec, rx: Codec, n: int) -> None:
    good = tx.encode(PositionFrame(1.0, 2.0)).message
    short = can.Message(
        arbitration_id=good.arbitration_id, data=good.data[:n], is_extended_id=False
    )
    assert reason(rx.decode(short)) == "dlc"


def test_too_long_for_status(tx: Codec, rx: Codec) -> None:
    msg = can.Message(
        arbitration_id=tx.drive_status_ids[DriveUnit.FL], data=bytes(8), is_extended_id=False
    )
    assert reason(rx.decode(msg)) == "dlc"


def test_remote_error_and_fd_frames(rx: Codec) -> None:
    remote = can.Message(
        arbitration_id=rx.position_id, is_remote_frame=True, dlc=8, is_extended_id=False
    )
    error = can.Message(arbitration_id=0, is_error_frame=True)
    fd = can.Message(
        arbitration_id=rx.position_id, data=bytes(12), is_fd=True, is_extended_id=False
    )
    assert [reason(rx.decode(m)) for m in (remote, error, fd)] == [
        "remote",
        "error_frame",
        "malformed",
    ]
    assert sum(rx.rejections.values()) == 3


def test_out_of_range_values(rx: Codec, craft: Callable[..., can.Message]) -> None:
    r = rx.decode(craft(rx, "WheelCmd_FL", {"Speed": 5.5}, counter=0))
    assert reason(r) == "out_of_range" and "Speed" in r.detail
    r = rx.decode(craft(rx, "Position", {"X": 8100.0}, counter=0))
    assert reason(r) == "out_of_range"
    r = rx.decode(craft(rx, "DriveStatus_RL", {"Angle": -2.0}))
    assert reason(r) == "out_of_range"
    assert rx.rejections["out_of_range"] == 3


def test_range_limits_themselves_accepted(rx: Codec, craft: Callable[..., can.Message]) -> None:
    d = rx.decode(craft(rx, "WheelCmd_FL", {"Speed": -5.0, "Angle": 1.6}, counter=0))
    assert isinstance(d, WheelCommandFrame) and d.speed == pytest.approx(-5.0)


def test_not_a_message_is_malformed(rx: Codec) -> None:
    assert reason(rx.decode(None)) == "malformed"  # type: ignore[arg-type]
    assert reason(rx.decode("junk")) == "malformed"  # type: ignore[arg-type]


@settings(max_examples=400)
@given(
    arbitration_id=st.sampled_from(
        [0x101, 0x102, 0x103, 0x104, 0x110, 0x120, 0x123, 0x130, 0x681, 0x682]
    )
    | st.integers(0, 0x7FF),
    data=st.binary(min_size=0, max_size=8),
    extended=st.booleans(),
    remote=st.booleans(),
)
def test_random_frames_never_raise_and_accepted_ones_are_sane(
    arbitration_id: int, data: bytes, extended: bool, remote: bool
) -> None:
    rx = RX  # module-level: hypothesis does not reset function fixtures between examples
    msg = can.Message(
        arbitration_id=arbitration_id, data=data, is_extended_id=extended, is_remote_frame=remote
    )
    before = sum(rx.rejections.values())
    out = rx.decode(msg)
    if isinstance(out, Rejection):
        assert sum(rx.rejections.values()) == before + 1
        return
    assert not extended and not remote
    for name, value in vars(out).items():
        if isinstance(value, float):
            assert math.isfinite(value), name
    if isinstance(out, WheelCommandFrame):
        assert abs(out.speed) <= 5 and abs(out.angle) <= 1.6
    if isinstance(out, ControllerStatusFrame):
        assert 0 <= out.error <= 16.383
