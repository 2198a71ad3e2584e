"""Encode/decode round trip of every message over its DBC range (hypothesis)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from hilbridge.codec import (
    Codec,
    ControllerState,
    ControllerStatusFrame,
    DriveStatusFrame,
    DriveUnit,
    HeartbeatFrame,
    PositionFrame,
    WheelCommandFrame,
)

# one sender and one receiver for the whole module: every encoded frame is decoded, so the
# E2E counters stay consecutive across hypothesis examples
TX = Codec()
RX = Codec()
units = st.sampled_from(list(DriveUnit))


def rng(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def roundtrip(frame):  # type: ignore[no-untyped-def]
    encoded = TX.encode(frame)
    assert encoded.saturated == ()
    decoded = RX.decode(encoded.message)
    assert type(decoded) is type(frame), decoded
    return decoded


@given(x=rng(-8000, 8000), y=rng(-8000, 8000), q=st.integers(0, 15))
def test_position(x: float, y: float, q: int) -> None:
    d = roundtrip(PositionFrame(x, y, q))
    assert abs(d.x - x) <= 0.0005 + 1e-9 and abs(d.y - y) <= 0.0005 + 1e-9
    assert d.quality == q and d.lost == 0


@given(u=units, v=rng(-5, 5), a=rng(-1.6, 1.6), en=st.booleans(), br=st.booleans())
def test_wheel_command(u: DriveUnit, v: float, a: float, en: bool, br: bool) -> None:
    d = roundtrip(WheelCommandFrame(u, v, a, en, br))
    assert d.unit is u and d.enable is en and d.brake is br and d.lost == 0
    assert abs(d.speed - v) <= 0.0005 + 1e-9 and abs(d.angle - a) <= 0.0005 + 1e-9


@given(
    u=units,
    v=rng(-10, 10),
    a=rng(-1.7, 1.7),
    flags=st.tuples(st.booleans(), st.booleans(), st.booleans(), st.booleans()),
)
def test_drive_status(u: DriveUnit, v: float, a: float, flags: tuple[bool, ...]) -> None:
    d = roundtrip(DriveStatusFrame(u, v, a, *flags))
    assert d.unit is u and (d.enabled, d.watchdog, d.limit, d.fault) == flags
    assert abs(d.speed - v) <= 0.0005 + 1e-9 and abs(d.angle - a) <= 0.0005 + 1e-9


@given(
    state=st.sampled_from(list(ControllerState)),
    e=rng(0, 16.383),
    p3=rng(-2.048, 2.047),
    p4=rng(-2.048, 2.047),
    lat=rng(0, 40.95),
    over=st.integers(0, 4095),
)
def test_controller_status(
    state: ControllerState, e: float, p3: float, p4: float, lat: float, over: int
) -> None:
    d = roundtrip(ControllerStatusFrame(state, e, p3, p4, lat, over))
    assert d.state is state and d.overruns == over
    assert abs(d.error - e) <= 0.0005 + 1e-9
    assert abs(d.p3_hat - p3) <= 0.0005 + 1e-9 and abs(d.p4_hat - p4) <= 0.0005 + 1e-9
    assert abs(d.latency_ms - lat) <= 0.005 + 1e-9


@given(node=st.sampled_from([1, 2]), state=st.integers(0, 255), alive=st.integers(0, 255))
def test_heartbeat(node: int, state: int, alive: int) -> None:
    assert roundtrip(HeartbeatFrame(node, state, alive)) == HeartbeatFrame(node, state, alive)


@settings(max_examples=200)
@given(
    u=units,
    v=st.floats() | st.sampled_from([math.nan, math.inf, -math.inf, 1e308]),
    a=st.floats(),
    en=st.booleans(),
    br=st.booleans(),
)
def test_any_float_command_decodes_finite_within_range(
    u: DriveUnit, v: float, a: float, en: bool, br: bool
) -> None:
    """Whatever float the controller produces, the wire carries a finite in-range command."""
    encoded = TX.encode(WheelCommandFrame(u, v, a, en, br))
    d = RX.decode(encoded.message)
    assert isinstance(d, WheelCommandFrame)
    assert math.isfinite(d.speed) and -5 <= d.speed <= 5
    assert math.isfinite(d.angle) and -1.6 <= d.angle <= 1.6
    if not (math.isfinite(v) and math.isfinite(a)):
        assert d.speed == 0 and d.brake
    in_range = math.isfinite(v) and math.isfinite(a) and abs(v) <= 5 and abs(a) <= 1.6
    assert (encoded.saturated == ()) == in_range
