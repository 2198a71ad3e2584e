"""AUTOSAR E2E profile 2 on the protected frames: CRC and alive counter."""

from __future__ import annotations

import itertools
from collections.abc import Callable

import can
import pytest
from cantools.autosar.end_to_end import check_profile2_crc

from hilbridge.codec import (
    Codec,
    DriveUnit,
    PositionFrame,
    Rejection,
    WheelCommandFrame,
)

PROTECTED = [
    PositionFrame(12.345, -678.9, 2),
    PositionFrame(-7999.999, 7999.999, 0),
    *[WheelCommandFrame(u, -4.321, 1.234, True, False) for u in DriveUnit],
    *[WheelCommandFrame(u, 0.0, -0.001, False, True) for u in DriveUnit],
]


def flip(msg: can.Message, bits: tuple[int, ...]) -> can.Message:
    data = bytearray(msg.data)
    for b in bits:
        data[b // 8] ^= 1 << (b % 8)
    return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False)


def test_protected_set_is_position_and_commands(tx: Codec) -> None:
    protected = {i.name for i in tx.message_info() if i.e2e_data_id is not None}
    assert protected == {"Position", "WheelCmd_FL", "WheelCmd_FR", "WheelCmd_RL", "WheelCmd_RR"}
    data_ids = [i.e2e_data_id for i in tx.message_info() if i.e2e_data_id is not None]
    assert len(set(data_ids)) == len(data_ids)


def test_layout_crc_byte0_counter_low_nibble_byte1(tx: Codec) -> None:
    infos = {i.frame_id: i for i in tx.message_info()}
    for k in range(20):
        msg = tx.encode(PositionFrame(1.0, 2.0, 5)).message
        assert msg.data[1] & 0x0F == k % 16 and msg.data[1] >> 4 == 5
        data_id = infos[msg.arbitration_id].e2e_data_id
        assert data_id is not None
        assert check_profile2_crc(bytes(msg.data), data_id) is True


@pytest.mark.parametrize("frame", PROTECTED, ids=repr)
def test_every_single_bit_flip_is_a_crc_rejection(tx: Codec, rx: Codec, frame) -> None:  # type: ignore[no-untyped-def]
    msg = tx.encode(frame).message
    assert not isinstance(rx.decode(msg), Rejection)
    for bit in range(8 * len(msg.data)):
        rx.reset_counters()  # no history: only the CRC can reject
        r = rx.decode(flip(msg, (bit,)))
        assert isinstance(r, Rejection) and r.reason == "crc", (bit, r)
    assert rx.rejections["crc"] == 8 * len(msg.data)


@pytest.mark.parametrize("frame", PROTECTED[:3], ids=repr)
def test_every_double_bit_flip_is_detected(tx: Codec, rx: Codec, frame) -> None:  # type: ignore[no-untyped-def]
    """CRC-8H2F has Hamming distance 4 at this length: all 2-bit errors are caught too."""
    msg = tx.encode(frame).message
    n = 8 * len(msg.data)
    for bits in itertools.combinations(range(n), 2):
        rx.reset_counters()
        r = rx.decode(flip(msg, bits))
        assert isinstance(r, Rejection) and r.reason == "crc", (bits, r)


def test_frame_on_another_units_id_is_rejected(tx: Codec, rx: Codec) -> None:
    """The per-message data ID catches a valid payload on the wrong ID (masquerade)."""
    msg = tx.encode(WheelCommandFrame(DriveUnit.FL, 1.0, 0.2)).message
    for unit in (DriveUnit.FR, DriveUnit.RL, DriveUnit.RR):
        moved = can.Message(
            arbitration_id=tx.command_ids[unit], data=msg.data, is_extended_id=False
        )
        r = rx.decode(moved)
        assert isinstance(r, Rejection) and r.reason == "crc"


def test_repeated_counter_rejected(tx: Codec, rx: Codec) -> None:
    msg = tx.encode(PositionFrame(1.0, 1.0)).message
    assert isinstance(rx.decode(msg), PositionFrame)
    r = rx.decode(msg)
    assert isinstance(r, Rejection) and r.reason == "counter_repeated"
    assert rx.rejections == {"counter_repeated": 1}
    # the stream continues normally afterwards
    d = rx.decode(tx.encode(PositionFrame(1.0, 1.0)).message)
    assert isinstance(d, PositionFrame) and d.lost == 0


@pytest.mark.parametrize("n_lost", range(1, 7))
def test_skipped_counters_accepted_with_lost(tx: Codec, rx: Codec, n_lost: int) -> None:
    assert isinstance(rx.decode(tx.encode(PositionFrame(0.0, 0.0)).message), PositionFrame)
    for _ in range(n_lost):
        tx.encode(PositionFrame(0.0, 0.0))  # lost on the bus
    d = rx.decode(tx.encode(PositionFrame(0.0, 0.0)).message)
    assert isinstance(d, PositionFrame) and d.lost == n_lost
    assert rx.skipped == 1 and rx.lost_frames == n_lost and not rx.rejections


def test_counters_are_per_message(tx: Codec, rx: Codec) -> None:
    for _ in range(3):
        for unit in DriveUnit:
            d = rx.decode(tx.encode(WheelCommandFrame(unit, 0.1, 0.0)).message)
            assert isinstance(d, WheelCommandFrame) and d.lost == 0
    assert rx.skipped == 0


def test_counter_wraps_without_loss(tx: Codec, rx: Codec) -> None:
    for k in range(40):
        d = rx.decode(tx.encode(PositionFrame(0.0, float(k))).message)
        assert isinstance(d, PositionFrame) and d.counter == k % 16 and d.lost == 0


@pytest.mark.parametrize("step", range(8, 16))
def test_large_counter_jump_is_stale(
    rx: Codec, craft: Callable[..., can.Message], step: int
) -> None:
    assert isinstance(rx.decode(craft(rx, "Position", {}, counter=0)), PositionFrame)
    r = rx.decode(craft(rx, "Position", {}, counter=step))
    assert isinstance(r, Rejection) and r.reason == "counter_stale"


def test_lone_old_frame_does_not_disturb_the_stream(tx: Codec, rx: Codec) -> None:
    old = tx.encode(PositionFrame(0.0, 0.0)).message
    assert isinstance(rx.decode(old), PositionFrame)
    assert isinstance(rx.decode(tx.encode(PositionFrame(0.0, 0.0)).message), PositionFrame)
    r = rx.decode(old)  # delayed duplicate of an older frame: step 15
    assert isinstance(r, Rejection) and r.reason == "counter_stale"
    d = rx.decode(tx.encode(PositionFrame(0.0, 0.0)).message)
    assert isinstance(d, PositionFrame) and d.lost == 0


def test_resynchronises_after_sender_restart(rx: Codec, craft: Callable[..., can.Message]) -> None:
    for c in range(5):
        assert isinstance(rx.decode(craft(rx, "Position", {}, counter=c)), PositionFrame)
    # the sender restarts at counter 12 (step 8 from 4): first frame stale, then resync
    r = rx.decode(craft(rx, "Position", {}, counter=12))
    assert isinstance(r, Rejection) and r.reason == "counter_stale"
    d = rx.decode(craft(rx, "Position", {}, counter=13))
    assert isinstance(d, PositionFrame) and d.counter == 13
    d = rx.decode(craft(rx, "Position", {}, counter=14))
    assert isinstance(d, PositionFrame) and d.lost == 0


def test_rejected_frame_counts_as_lost_for_the_time_base(
    rx: Codec, craft: Callable[..., can.Message]
) -> None:
    """An out-of-range frame does not advance the receiver: the next one shows lost=1."""
    assert isinstance(rx.decode(craft(rx, "WheelCmd_RR", {"Speed": 1.0}, 0)), WheelCommandFrame)
    r = rx.decode(craft(rx, "WheelCmd_RR", {"Speed": 7.0}, 1))
    assert isinstance(r, Rejection) and r.reason == "out_of_range"
    d = rx.decode(craft(rx, "WheelCmd_RR", {"Speed": 1.0}, 2))
    assert isinstance(d, WheelCommandFrame) and d.lost == 1


def test_max_delta_counter_validated() -> None:
    with pytest.raises(ValueError, match="max_delta_counter"):
        Codec(max_delta_counter=16)


def cantools_only_codec(monkeypatch: pytest.MonkeyPatch) -> Codec:
    """A codec forced onto cantools' own (crccheck) CRC path."""
    import hilbridge.codec.e2e as codec_module

    monkeypatch.setattr(codec_module, "_fast_crc8", None)
    return Codec()


def test_cantools_crc_path_detects_bit_flips(monkeypatch: pytest.MonkeyPatch) -> None:
    tx = cantools_only_codec(monkeypatch)
    rx = cantools_only_codec(monkeypatch)
    assert tx.crc_backend == rx.crc_backend == "cantools"
    for frame in (PositionFrame(3.0, -1.0, 1), WheelCommandFrame(DriveUnit.FL, 2.0, 0.5)):
        msg = tx.encode(frame).message
        assert rx.decode(msg) == type(frame)(**{**vars(frame), "counter": 0})
        for bit in range(8 * len(msg.data)):
            rx.reset_counters()
            r = rx.decode(flip(msg, (bit,)))
            assert isinstance(r, Rejection) and r.reason == "crc"


def test_fast_crc_path_is_byte_identical_to_cantools(monkeypatch: pytest.MonkeyPatch) -> None:
    # skip only when fastcrc really is missing; installed, the codec must use it: a fast path
    # that disagrees with cantools falls back silently (bytes right, ~60x slower), and that
    # is a failure here, not a skip
    pytest.importorskip("fastcrc.crc8", reason="fastcrc not installed: only the cantools path")
    fast = Codec()
    assert fast.crc_backend == "fastcrc"
    slow = cantools_only_codec(monkeypatch)
    frames = [PositionFrame(k * 1.37 - 500, 31.0 - k * 0.29, k % 16) for k in range(40)]
    frames += [
        WheelCommandFrame(DriveUnit(k % 4), k * 0.11 - 2, 0.05 * k - 1, True, k % 3 == 0)
        for k in range(40)
    ]
    for f in frames:
        assert fast.encode(f).message.data == slow.encode(f).message.data


def test_a_fast_crc_that_disagrees_is_not_used(monkeypatch: pytest.MonkeyPatch) -> None:
    """The start-up check: a fastcrc giving other CRCs than cantools is replaced by cantools."""
    import hilbridge.codec.e2e as codec_module

    reference = cantools_only_codec(monkeypatch)
    monkeypatch.setattr(codec_module, "_fast_crc8", lambda data: 0x5A)  # wrong for most
    tx, rx = Codec(), Codec()
    assert tx.crc_backend == "cantools"
    frame = PositionFrame(3.0, -1.0, 1)
    msg = tx.encode(frame).message
    assert msg.data == reference.encode(frame).message.data
    assert rx.decode(msg) == PositionFrame(3.0, -1.0, 1, 0, 0)
