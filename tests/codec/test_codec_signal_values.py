"""Codec.signal_values: every DBC signal by its DBC name, as cantools decodes it (exports)."""

from __future__ import annotations

import can
import cantools

from hilbridge.codec import Codec, DriveUnit, PositionFrame, WheelCommandFrame, default_dbc_path


def test_every_signal_by_dbc_name_crc_and_counter_included(tx: Codec, rx: Codec) -> None:
    db = cantools.database.load_file(str(default_dbc_path()))
    msg = tx.encode(WheelCommandFrame(DriveUnit.RL, 1.25, -0.5, True, False)).message
    name, sigs = rx.signal_values(msg)
    dbc_msg = db.get_message_by_name("WheelCmd_RL")
    assert name == "WheelCmd_RL"
    assert [s for s, _, _ in sigs] == [s.name for s in dbc_msg.signals]
    assert {"CRC", "Counter"} <= {s for s, _, _ in sigs}
    decoded = dbc_msg.decode(bytes(msg.data), decode_choices=False)
    assert {s: v for s, v, _ in sigs} == decoded
    assert dict((s, u) for s, _, u in sigs)["Speed"] == "m/s"


def test_leaves_the_e2e_receive_state_alone(tx: Codec, rx: Codec) -> None:
    first = tx.encode(PositionFrame(1.0, 2.0)).message
    second = tx.encode(PositionFrame(1.0, 2.0)).message
    assert rx.signal_values(first) is not None
    assert rx.signal_values(first) is not None  # twice: no counter_repeated
    assert isinstance(rx.decode(first), PositionFrame)
    assert isinstance(rx.decode(second), PositionFrame)
    assert rx.lost_frames == 0 and not rx.rejections


def test_none_where_the_dbc_says_nothing(rx: Codec) -> None:
    assert rx.signal_values(can.Message(arbitration_id=0x7FF, data=bytes(8))) is None
    pos = rx.position_id
    assert rx.signal_values(can.Message(arbitration_id=pos, data=bytes(3))) is None
    assert (
        rx.signal_values(can.Message(arbitration_id=pos, data=bytes(8), is_error_frame=True))
        is None
    )
    assert (
        rx.signal_values(can.Message(arbitration_id=pos, data=bytes(8), is_extended_id=True))
        is None
    )
