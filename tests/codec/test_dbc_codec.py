"""DbcCodec: the codec machinery on a DBC other than hilbridge's (as a drive's DBC uses it)."""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest

from hilbridge.codec import Codec, CodecError, DbcCodec, PositionFrame, Rejection

# a drive-style DBC written for node 0: IDs are (node_id << 5) | command, no E2E
DRIVE_DBC = """VERSION ""

NS_ :

BS_:

BU_: MASTER AXIS

BO_ 13 Set_Input_Vel: 8 MASTER
 SG_ Input_Vel : 0|32@1- (0.001,0) [-100|100] "rev/s" AXIS
 SG_ Input_Torque_FF : 32|32@1- (0.001,0) [-10|10] "Nm" AXIS

BO_ 1 Heartbeat: 8 AXIS
 SG_ Axis_Error : 0|32@1+ (1,0) [0|4294967295] "" MASTER
 SG_ Axis_State : 32|8@1+ (1,0) [0|13] "" MASTER

"""


@pytest.fixture
def dbc(tmp_path: Path) -> Path:
    path = tmp_path / "drive.dbc"
    path.write_text(DRIVE_DBC)
    return path


def test_encode_saturates_and_decode_round_trips(dbc: Path) -> None:
    tx, rx = DbcCodec(dbc, id_offset=3 << 5), DbcCodec(dbc, id_offset=3 << 5)
    enc = tx.encode_values("Set_Input_Vel", {"Input_Vel": 250.0, "Input_Torque_FF": math.nan})
    assert enc.message.arbitration_id == (3 << 5) | 13 and len(enc.message.data) == 8
    assert enc.saturated == ("Input_Vel", "Input_Torque_FF")
    decoded = rx.decode_values(enc.message)
    assert not isinstance(decoded, Rejection)
    spec, values, counter, lost = decoded
    assert spec.name == "Set_Input_Vel" and (counter, lost) == (0, 0)
    assert values["Input_Vel"] == pytest.approx(100.0) and values["Input_Torque_FF"] == 0.0
    assert tx.crc_backend == "none" and tx.message_name((3 << 5) | 1) == "Heartbeat"


def test_decode_rejects_and_counts(dbc: Path) -> None:
    rx = DbcCodec(dbc, id_offset=3 << 5)
    other_node = can.Message(arbitration_id=13, data=bytes(8), is_extended_id=False)
    short = can.Message(arbitration_id=(3 << 5) | 1, data=bytes(4), is_extended_id=False)
    bad_state = bytearray(8)
    bad_state[4] = 14  # Axis_State beyond its DBC range
    out_of_range = can.Message(arbitration_id=(3 << 5) | 1, data=bad_state, is_extended_id=False)
    reasons = [rx.decode_values(m) for m in (other_node, short, out_of_range)]
    assert [r.reason for r in reasons if isinstance(r, Rejection)] == [
        "unknown_id",
        "dlc",
        "out_of_range",
    ]
    assert dict(rx.rejections) == {"unknown_id": 1, "dlc": 1, "out_of_range": 1}


def test_receive_ids_and_unknown_message(dbc: Path) -> None:
    codec = DbcCodec(dbc)
    assert codec.receive_ids(["AXIS"]) == (13,) and codec.receive_ids(["MASTER"]) == (1,)
    with pytest.raises(CodecError, match="no message 'Get_Iq'"):
        codec.spec("Get_Iq")
    with pytest.raises(KeyError):
        codec.encode_values("Set_Input_Vel", {"Input_Vel": 1.0, "Nope": 0.0})


def test_hilbridge_codec_is_this_machinery_on_its_own_dbc() -> None:
    codec = Codec()
    assert isinstance(codec, DbcCodec)
    spec = codec.spec("Position")
    enc = codec.encode_values(spec, {"X": 1.5, "Y": -2.0, "Quality": 0})
    assert enc.message.arbitration_id == codec.position_id and enc.saturated == ()
    assert Codec().decode(enc.message) == PositionFrame(1.5, -2.0, 0, 0, 0)
