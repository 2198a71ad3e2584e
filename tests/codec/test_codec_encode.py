"""Encoding saturates to the DBC range, reports it, and maps non-finite values to safe ones."""

from __future__ import annotations

import math

import pytest

from hilbridge.codec import (
    POSITION_QUALITY_INVALID,
    Codec,
    ControllerState,
    ControllerStatusFrame,
    DriveStatusFrame,
    DriveUnit,
    HeartbeatFrame,
    PositionFrame,
    WheelCommandFrame,
)


def test_command_saturation_reported(tx: Codec, rx: Codec) -> None:
    e = tx.encode(WheelCommandFrame(DriveUnit.FR, 7.0, -2.0))
    assert e.saturated == ("Speed", "Angle")
    d = rx.decode(e.message)
    assert isinstance(d, WheelCommandFrame)
    assert d.speed == pytest.approx(5.0) and d.angle == pytest.approx(-1.6)
    assert not d.brake  # saturation alone is not a fault


def test_in_range_not_reported(tx: Codec) -> None:
    assert tx.encode(WheelCommandFrame(DriveUnit.FR, 4.9999, 1.5999)).saturated == ()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_speed_stops_and_brakes(tx: Codec, rx: Codec, bad: float) -> None:
    tx.encode(WheelCommandFrame(DriveUnit.RL, 1.0, 0.3))
    e = tx.encode(WheelCommandFrame(DriveUnit.RL, bad, 0.4))
    assert "Speed" in e.saturated
    d = rx.decode(e.message)
    assert isinstance(d, WheelCommandFrame) and d.speed == 0 and d.brake
    assert d.angle == pytest.approx(0.4)


def test_non_finite_angle_holds_last_angle(tx: Codec, rx: Codec) -> None:
    rx.decode(tx.encode(WheelCommandFrame(DriveUnit.RR, 1.0, -0.7)).message)
    e = tx.encode(WheelCommandFrame(DriveUnit.RR, 1.0, math.nan))
    assert e.saturated == ("Angle",)
    d = rx.decode(e.message)
    assert isinstance(d, WheelCommandFrame)
    assert d.speed == 0 and d.brake and d.angle == pytest.approx(-0.7)


def test_non_finite_position_is_invalid_quality(tx: Codec, rx: Codec) -> None:
    e = tx.encode(PositionFrame(math.nan, 3.0, 0))
    assert e.saturated == ("X",)
    d = rx.decode(e.message)
    assert isinstance(d, PositionFrame) and d.quality == POSITION_QUALITY_INVALID


def test_position_saturates(tx: Codec) -> None:
    assert tx.encode(PositionFrame(1e6, -1e6, 99)).saturated == ("X", "Y", "Quality")


def test_status_frames_saturate(tx: Codec, rx: Codec) -> None:
    e = tx.encode(ControllerStatusFrame(ControllerState.DEGRADED, 99.0, math.nan, -3.0, 1e3, 10**6))
    assert set(e.saturated) == {"Error", "P3Hat", "P4Hat", "Latency", "Overruns"}
    d = rx.decode(e.message)
    assert isinstance(d, ControllerStatusFrame)
    assert d.state is ControllerState.DEGRADED and d.overruns == 4095 and d.p3_hat == 0
    e = tx.encode(DriveStatusFrame(DriveUnit.FL, math.inf, 0.0, True, True, False, True))
    assert e.saturated == ("Speed",)


def test_heartbeat_alive_wraps_and_unknown_node_raises(tx: Codec, rx: Codec) -> None:
    e = tx.encode(HeartbeatFrame(1, 2, 257))
    assert e.saturated == () and rx.decode(e.message) == HeartbeatFrame(1, 2, 1)
    assert e.message.arbitration_id == tx.heartbeat_ids[1]
    with pytest.raises(ValueError, match="node"):
        tx.encode(HeartbeatFrame(9, 0, 0))
    with pytest.raises(TypeError):
        tx.encode(object())  # type: ignore[arg-type]


def test_encoded_message_is_classic_standard(tx: Codec) -> None:
    for frame in (PositionFrame(0.0, 0.0), HeartbeatFrame(2, 0, 0)):
        m = tx.encode(frame).message
        assert not m.is_extended_id and not m.is_fd and m.dlc == len(m.data)


def test_compiled_bitstruct_in_use() -> None:
    assert Codec().compiled


def test_warns_when_not_compiled(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(Codec, "_check_compiled", lambda self: False)
    with pytest.warns(RuntimeWarning, match="bitstruct"):
        Codec()


def test_bad_status_state_saturates_instead_of_raising(tx: Codec, rx: Codec) -> None:
    e = tx.encode(ControllerStatusFrame(7, 0.0, 0.0, 1.0, 0.1, 0))  # type: ignore[arg-type]
    assert e.saturated == ("State",)
    d = rx.decode(e.message)
    assert isinstance(d, ControllerStatusFrame) and d.state is ControllerState.SAFE_STOP
    e = tx.encode(ControllerStatusFrame(math.nan, 0.0, 0.0, 1.0, 0.1, 0))  # type: ignore[arg-type]
    assert e.saturated == ("State",)


def test_through_a_python_can_virtual_bus(tx: Codec, rx: Codec) -> None:
    import can

    with (
        can.Bus(interface="virtual", channel="codec-test", receive_own_messages=False) as a,
        can.Bus(interface="virtual", channel="codec-test", receive_own_messages=False) as b,
    ):
        sent = [PositionFrame(1.25, -3.5, 0), WheelCommandFrame(DriveUnit.FL, -0.5, 0.25)]
        for f in sent:
            a.send(tx.encode(f).message)
        got = [rx.decode(b.recv(timeout=1.0)) for _ in sent]  # type: ignore[arg-type]
    assert got == sent


def test_ints_beyond_float_are_treated_as_non_finite(tx: Codec, rx: Codec) -> None:
    huge = 10**400  # math.isfinite raises OverflowError for it
    msg, sat = tx.encode_wheel(DriveUnit.FL, huge, 0.2)
    d = rx.decode(msg)
    assert sat == ("Speed",) and isinstance(d, WheelCommandFrame) and d.speed == 0 and d.brake
    e = tx.encode(DriveStatusFrame(DriveUnit.FL, huge, 0.1, True, False, False, False))
    assert "Speed" in e.saturated
    assert tx.encode(PositionFrame(huge, 1.0)).saturated == ("X",)
