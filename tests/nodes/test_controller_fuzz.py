"""Fuzz (hypothesis): every decoder and the controller's receive path with random frames.

No exception escapes, nothing hangs, and every wheel command the controller emits is finite
and within the DBC range (checked on the wire) and within the core's limits (before the
codec's saturation, which must not be what keeps it in range).
"""

from __future__ import annotations

import itertools
import math

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hilbridge.codec import (
    Codec,
    DriveStatusFrame,
    DriveUnit,
    HeartbeatFrame,
    PositionFrame,
    Rejection,
    WheelCommandFrame,
)
from hilbridge.core.params import ControllerParams
from hilbridge.core.safety import ControllerState, SafetyParams
from hilbridge.nodes.controller import ControllerNode
from hilbridge.scenarios import CommandWatch
from hilbridge.timing import ManualClock

CODEC = Codec()
KNOWN_IDS = sorted(
    {
        CODEC.position_id,
        CODEC.controller_status_id,
        *CODEC.command_ids.values(),
        *CODEC.drive_status_ids.values(),
        *CODEC.heartbeat_ids.values(),
    }
)
_channels = itertools.count()

ids = st.one_of(
    st.sampled_from(KNOWN_IDS),
    st.integers(0, 0x7FF),
    st.integers(0, 0x1FFFFFFF),
)


@st.composite
def messages(draw: st.DrawFn) -> can.Message:
    """Arbitrary classic/FD/error/remote frames, including DLC/length mismatches."""
    arbitration_id = draw(ids)
    extended = draw(st.booleans()) if arbitration_id <= 0x7FF else True
    fd = draw(st.integers(0, 9)) == 0
    data = draw(st.binary(min_size=0, max_size=64 if fd else 8))
    dlc = draw(st.one_of(st.just(len(data)), st.integers(0, 15)))
    return can.Message(
        arbitration_id=arbitration_id,
        is_extended_id=extended,
        is_remote_frame=draw(st.integers(0, 19)) == 0,
        is_error_frame=draw(st.integers(0, 19)) == 0,
        is_fd=fd,
        dlc=dlc,
        data=data,
        check=False,
    )


def with_valid_crc(msg: can.Message) -> can.Message:
    """Give a random payload on a protected ID a CRC the codec accepts (random values then
    reach the range checks). The CRC byte is searched with fresh codecs: no CRC table here."""
    for crc in range(256):
        data = bytearray(msg.data)
        data[0] = crc
        candidate = can.Message(
            arbitration_id=msg.arbitration_id, is_extended_id=False, data=bytes(data), dlc=len(data)
        )
        result = _FRESH.decode(candidate)
        _FRESH.reset_counters()
        if not (isinstance(result, Rejection) and result.reason == "crc"):
            return candidate
    return msg


_FRESH = Codec()


@st.composite
def protected_payloads(draw: st.DrawFn) -> can.Message:
    """Random payloads with a valid CRC on the E2E-protected IDs."""
    fid = draw(st.sampled_from([CODEC.position_id, *CODEC.command_ids.values()]))
    length = 8 if fid == CODEC.position_id else 6
    data = draw(st.binary(min_size=length, max_size=length))
    return with_valid_crc(can.Message(arbitration_id=fid, is_extended_id=False, data=data))


floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@st.composite
def encoded_frames(draw: st.DrawFn) -> can.Message:
    """Valid frames of every kind with arbitrary (also non-finite, out-of-range) values."""
    kind = draw(st.sampled_from(["pos", "cmd", "status", "hb"]))
    enc = draw(st.sampled_from([_ENC_A, _ENC_B]))  # two senders: counters jump
    if kind == "pos":
        frame = PositionFrame(draw(floats), draw(floats), quality=draw(st.integers(-5, 40)))
    elif kind == "cmd":
        frame = WheelCommandFrame(
            draw(st.sampled_from(list(DriveUnit))),
            draw(floats),
            draw(floats),
            enable=draw(st.booleans()),
            brake=draw(st.booleans()),
        )
    elif kind == "status":
        frame = DriveStatusFrame(
            draw(st.sampled_from(list(DriveUnit))),
            draw(floats),
            draw(floats),
            *draw(st.tuples(st.booleans(), st.booleans(), st.booleans(), st.booleans())),
        )
    else:
        frame = HeartbeatFrame(
            draw(st.sampled_from([1, 2])), draw(st.integers(-9, 999)), draw(st.integers(-9, 999))
        )
    return enc.encode(frame).message


_ENC_A, _ENC_B = Codec(), Codec()

any_frame = st.one_of(messages(), protected_payloads(), encoded_frames())


@pytest.mark.slow
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(any_frame, min_size=1, max_size=20))
def test_decode_never_raises(msgs: list[can.Message]) -> None:
    rx = _RX  # module level: counters carry over between examples, like a long run
    for msg in msgs:
        result = rx.decode(msg)
        assert isinstance(result, Rejection) or hasattr(result, "__dataclass_fields__")
        if isinstance(result, Rejection):
            assert result.reason in (
                "unknown_id",
                "dlc",
                "crc",
                "counter_repeated",
                "counter_stale",
                "out_of_range",
                "malformed",
                "remote",
                "error_frame",
            )
        else:
            for value in vars(result).values():
                if isinstance(value, float):
                    assert math.isfinite(value)


_RX = Codec()


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.one_of(
            any_frame,
            st.tuples(floats, floats).map(lambda xy: ("pos", xy)),
            st.just(("gap", None)),
        ),
        min_size=1,
        max_size=40,
    )
)
def test_controller_receive_path(items: list[object]) -> None:
    channel = f"fuzz-controller-{next(_channels)}"
    c_bus = can.Bus(interface="virtual", channel=channel)
    feeder = can.Bus(interface="virtual", channel=channel)
    clock = ManualClock()
    watch = CommandWatch(clock)
    params = ControllerParams()
    sensor = Codec()
    try:
        node = ControllerNode(
            c_bus,
            params,
            SafetyParams(),
            listeners=[watch],
            clock=clock,
            notifier=_Null(),
            brake_on_exit=False,
        )
        # a plausible start, so the node tracks and emits commands before the fuzz
        for n in range(3):
            feeder.send(sensor.encode(PositionFrame(3.0 + 0.02 * n, 1.0)).message)
            clock.t = n * 0.01
            while node.poll(0):
                pass
        assert watch.commands > 0
        for n, item in enumerate(items, start=3):
            clock.t = n * 0.01
            if isinstance(item, can.Message):
                feeder.send(item)
            elif item[0] == "pos":  # a plausible-looking sensor frame with these values
                x, y = item[1]
                feeder.send(sensor.encode(PositionFrame(x, y)).message)
            else:  # a sensor gap: let the staleness timer run
                clock.t += 0.05
            for _ in range(100):  # bounded: poll must return, never hang
                if not node.poll(0):
                    break
            out = node.last_out
            if out is not None:
                for wheel in out.wheels:
                    assert math.isfinite(wheel.speed) and math.isfinite(wheel.angle)
                    assert abs(wheel.speed) <= params.limits.wheel_speed_max + 1e-9
                    assert abs(wheel.angle) <= params.limits.steer_angle_max + 1e-9
        assert node.safety.state in tuple(ControllerState)
    finally:
        c_bus.shutdown()
        feeder.shutdown()
    assert watch.invalid == 0
    assert "Speed" not in node.endpoint.saturated  # the core kept speeds in range itself
    assert "Angle" not in node.endpoint.saturated


class _Null:
    watchdog_interval = None

    def ready(self) -> None: ...
    def watchdog(self) -> None: ...
    def status(self, text: str) -> None: ...
    def stopping(self) -> None: ...
