"""OdriveCodec.setpoint_encoder packs exactly what OdriveCodec.encode (cantools) gives."""

from __future__ import annotations

import math
import random
import struct

import can
import numpy as np
import pytest

from hilbridge.codec import CodecError
from hilbridge.codec.odrive import COMMANDS, OdriveCodec

FLT_MAX = 3.4028234663852886e38
EDGES = [
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.5,
    -2.25,
    1e-38,  # near float32's smallest normal
    1.17549435e-38,
    1e-40,  # float32 subnormal
    -1e-45,  # rounds to float32's smallest subnormal (or 0)
    1e-46,  # below it: 0 in float32
    3.3e38,
    3.4e38,  # the DBC limit
    -3.4e38,
    3.4000000000000003e38,  # just beyond the DBC limit: saturated
    FLT_MAX,
    -FLT_MAX,
    1e39,
    1e308,
    math.nan,
    -math.nan,
    math.inf,
    -math.inf,
    0,
    7,
    -3,
    2**31,
    2**63,
    10**400,  # an int beyond float
    True,
    False,
    np.float64(0.25),
    np.float32(1.1),
    np.int64(-12),
    1.0000000596046448,  # halfway between two float32s: rounding to even
    1.0000001788139343,
]


def _values(seed: int, n: int) -> list[object]:
    rng = random.Random(seed)
    out: list[object] = list(EDGES)
    for _ in range(n):
        roll = rng.random()
        if roll < 0.3:
            out.append(rng.uniform(-50.0, 50.0))
        elif roll < 0.5:  # any float32 bit pattern (NaNs, infinities, subnormals included)
            out.append(struct.unpack("<f", struct.pack("<I", rng.getrandbits(32)))[0])
        elif roll < 0.7:  # any double (most beyond float32)
            out.append(struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0])
        elif roll < 0.85:
            out.append(rng.uniform(-1.0, 1.0) * 10.0 ** rng.randint(-50, 40))
        else:
            out.append(rng.randint(-(2**40), 2**40))
    return out


def _same(a: can.Message, b: can.Message) -> None:
    assert bytes(a.data) == bytes(b.data)
    assert (a.arbitration_id, a.dlc, a.is_extended_id, a.is_remote_frame, a.is_fd) == (
        b.arbitration_id,
        b.dlc,
        b.is_extended_id,
        b.is_remote_frame,
        b.is_fd,
    )


def _pairs(codec: OdriveCodec) -> list[tuple[int, str, str]]:
    return [
        (n, name, sig.name)
        for n in codec.node_ids
        for name, _, _, sigs in COMMANDS.values()
        for sig in sigs
    ]


def test_which_signals_have_a_struct_layout() -> None:
    """Float32 and unscaled whole-byte integers do; scaled, bit-sized or shared ones do not."""
    codec = OdriveCodec()
    have = {
        (cmd, sig)
        for n, cmd, sig in _pairs(codec)
        if n == 0x10 and codec.setpoint_encoder(n, cmd, sig) is not None
    }
    assert {("Set_Input_Vel", "Input_Vel"), ("Set_Input_Pos", "Input_Pos")} <= have
    assert ("Set_Input_Vel", "Input_Torque_FF") in have  # float32 at byte 4
    assert ("Set_Axis_State", "Axis_Requested_State") in have  # uint32
    assert ("Set_Input_Pos", "Vel_FF") not in have  # int16 with scale 0.001
    assert ("Heartbeat", "Trajectory_Done_Flag") not in have  # one bit
    enc = codec.setpoint_encoder(0x13, "Set_Input_Pos", "Input_Pos")
    assert enc is not None and enc.frame_id == 0x13 << 5 | 0x00C and enc.length == 8
    with pytest.raises(CodecError, match="no message"):
        codec.setpoint_encoder(0x30, "Set_Input_Vel", "Input_Vel")
    with pytest.raises(KeyError, match="no signal"):
        codec.setpoint_encoder(0x10, "Set_Input_Vel", "Input_Pos")


@pytest.mark.slow
@pytest.mark.parametrize("node_ids", [None, (0, 5, 63)], ids=["default", "generated"])
def test_setpoint_encoder_equals_encode(node_ids: tuple[int, ...] | None) -> None:
    """Every signal with a layout, every node, thousands of values: the same message."""
    fast = OdriveCodec() if node_ids is None else OdriveCodec(node_ids)
    generic = OdriveCodec() if node_ids is None else OdriveCodec(node_ids)
    values = _values(11, 3000)
    checked = 0
    for n, cmd, sig in _pairs(fast):
        enc = fast.setpoint_encoder(n, cmd, sig)
        if enc is None:
            continue
        main = (cmd, sig) in {("Set_Input_Vel", "Input_Vel"), ("Set_Input_Pos", "Input_Pos")}
        for v in values if main else values[:400]:
            a = enc(v)  # type: ignore[arg-type]
            b = generic.encode(n, cmd, **{sig: v})  # type: ignore[arg-type]
            _same(a, b)
            checked += 1
    assert checked > 8 * 2 * 3000 if node_ids is None else checked > 3 * 2 * 3000
    assert fast.rejections == generic.rejections


def test_setpoint_encoder_takes_the_fast_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """An in-range value is packed without cantools; a value the codec must saturate is not."""
    codec = OdriveCodec()
    enc = codec.setpoint_encoder(0x11, "Set_Input_Vel", "Input_Vel")
    assert enc is not None
    want = codec.encode(0x11, "Set_Input_Vel", Input_Vel=-7.5)

    def generic(*args: object, **kwargs: object) -> object:
        raise AssertionError("generic path")

    monkeypatch.setattr(codec, "encode_values", generic)
    for spec in codec.specs.values():
        monkeypatch.setattr(spec, "pack", generic)
    _same(enc(-7.5), want)
    assert struct.unpack("<ff", bytes(enc(3.4e38).data)) == (pytest.approx(3.4e38), 0.0)
    for v in (math.nan, math.inf, 3.5e38, "1.0"):
        with pytest.raises(AssertionError, match="generic path"):
            enc(v)  # type: ignore[arg-type]


def test_the_template_keeps_the_other_signals_at_zero() -> None:
    """Input_Torque_FF is 0 in every Set_Input_Vel (the generic path's missing signal)."""
    codec = OdriveCodec()
    enc = codec.setpoint_encoder(0x10, "Set_Input_Vel", "Input_Vel")
    assert enc is not None
    first = bytes(enc(1.25).data)
    assert first == struct.pack("<ff", 1.25, 0.0)
    second = enc(-2.0)
    second.data[4] = 0xFF  # a caller that changes its message does not change the next one
    assert bytes(enc(1.25).data) == first
