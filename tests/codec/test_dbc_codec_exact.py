"""DbcCodec's introspection, exactly as the DBC says (found by mutation testing, issue 16).

The bus-load budget (``hilbridge busload``, ``hilbridge idplan``) reads :meth:`message_info`;
receive filters read :meth:`receive_ids`; ``report``'s signals.csv reads
:meth:`signal_values`. The specification of each is the DBC text itself.
"""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest

from hilbridge.codec import Codec, CodecError, DbcCodec, MessageInfo, Rejection, default_dbc_path
from hilbridge.codec.odrive import OdriveCodec

# a drive-style DBC written for node 0 (IDs (node_id << 5) | command), with an extended
# message and a value table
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

BO_ 2147484672 Ext_Status: 8 AXIS
 SG_ Temp : 0|8@1+ (1,0) [0|255] "degC" MASTER

VAL_ 1 Axis_State 1 "IDLE" 8 "CLOSED_LOOP_CONTROL" ;
"""
NODE3 = 3 << 5


def drive_codec() -> DbcCodec:
    return DbcCodec("drive.dbc", text=DRIVE_DBC, id_offset=NODE3)


def test_message_info_is_the_hilbridge_dbc() -> None:
    """Cycle times (GenMsgCycleTime), tick dividers (HilTickDivider, 0 = fixed period: the
    heartbeats), E2E data IDs (HilE2EDataID of the protected ones), DLCs and senders."""
    wheel = [
        MessageInfo(f"WheelCmd_{u}", 0x101 + i, 6, 10, 1, False, 33 + i, ("CONTROLLER",))
        for i, u in enumerate(("FL", "FR", "RL", "RR"))
    ]
    status = [
        MessageInfo(f"DriveStatus_{u}", 0x120 + i, 5, 20, 2, False, None, (f"DU_{u}",))
        for i, u in enumerate(("FL", "FR", "RL", "RR"))
    ]
    assert Codec().message_info() == (
        *wheel,
        MessageInfo("Position", 0x110, 8, 10, 1, False, 49, ("LOC_SENSOR",)),
        *status,
        MessageInfo("ControllerStatus", 0x130, 8, 20, 2, False, None, ("CONTROLLER",)),
        MessageInfo("Heartbeat_Controller", 0x681, 2, 100, 0, False, None, ("CONTROLLER",)),
        MessageInfo("Heartbeat_Robot", 0x682, 2, 100, 0, False, None, ("ROBOT",)),
    )


def test_message_info_with_an_id_offset_keeps_the_e2e_data_ids() -> None:
    codec = DbcCodec(Codec().dbc_path, id_offset=0x10)
    rows = {i.name: i for i in codec.message_info()}
    assert rows["WheelCmd_FL"].frame_id == 0x111 and rows["WheelCmd_FL"].e2e_data_id == 33
    assert rows["Position"].frame_id == 0x120 and rows["Position"].e2e_data_id == 49


def test_message_info_of_a_dbc_without_cycle_times_or_e2e() -> None:
    assert drive_codec().message_info() == (
        MessageInfo("Heartbeat", NODE3 | 1, 8, 0, 0, False, None, ("AXIS",)),
        MessageInfo("Set_Input_Vel", NODE3 | 13, 8, 0, 0, False, None, ("MASTER",)),
        MessageInfo("Ext_Status", 0x400 + NODE3, 8, 0, 0, True, None, ("AXIS",)),
    )
    assert all(i.cycle_time_ms == 0 for i in OdriveCodec().message_info())


def test_receive_ids_and_names_follow_the_id_offset() -> None:
    codec = drive_codec()
    assert codec.receive_ids(["AXIS"]) == (NODE3 | 13,)
    assert codec.receive_ids(["MASTER"]) == (NODE3 | 1,)  # the extended message is not
    assert codec.message_name(NODE3 | 1) == "Heartbeat"
    assert codec.message_name(1) is None and codec.message_name(0x7FF) is None


def test_signal_values_gives_choices_as_numbers_and_empty_units() -> None:
    codec = drive_codec()
    data = bytes([7, 0, 0, 0, 8, 0, 0, 0])  # Axis_State 8 = "CLOSED_LOOP_CONTROL"
    msg = can.Message(arbitration_id=NODE3 | 1, data=data, is_extended_id=False)
    got = codec.signal_values(msg)
    assert got == ("Heartbeat", [("Axis_Error", 7, ""), ("Axis_State", 8, "")])
    assert type(got[1][1][1]) is int


@pytest.mark.parametrize(
    "kind", ["error", "remote", "fd", "extended"], ids=["error", "remote", "fd", "extended"]
)
def test_signal_values_is_none_for_each_kind_of_non_data_frame(kind: str) -> None:
    """Each flag alone (on a standard ID of the DBC with a full-length payload) gives None."""
    codec = Codec()
    flags = {
        "error": {"is_error_frame": True},
        "remote": {"is_remote_frame": True},
        "fd": {"is_fd": True},
        "extended": {"is_extended_id": True},
    }[kind]
    kw: dict[str, bool] = {"is_extended_id": False, **flags}
    msg = can.Message(arbitration_id=codec.position_id, data=bytes(8), check=False, **kw)
    msg.data, msg.dlc = bytearray(8), 8  # python-can drops a remote frame's data: put it back
    assert codec.signal_values(msg) is None


def test_default_dbc_path_prefers_the_wheels_packaged_file(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """In a wheel the DBC is ``hilbridge/data/hilbridge.dbc`` (pyproject force-include)."""
    import importlib.resources

    (tmp_path / "hilbridge" / "data").mkdir(parents=True)
    (tmp_path / "hilbridge" / "data" / "hilbridge.dbc").write_text("packaged")
    (tmp_path / "hilbridge" / "hilbridge.dbc").write_text("not this one")
    monkeypatch.delenv("HILBRIDGE_DBC", raising=False)
    monkeypatch.setattr(importlib.resources, "files", lambda package: tmp_path / package)
    assert default_dbc_path() == tmp_path / "hilbridge" / "data" / "hilbridge.dbc"


def test_a_non_finite_value_becomes_the_range_limit_nearest_zero() -> None:
    """(encode_values' docstring) when 0 is outside a signal's DBC range."""
    text = DRIVE_DBC.replace("[-10|10]", "[0.5|10]")  # Input_Torque_FF: 0.5..10 Nm
    tx, rx = DbcCodec("d.dbc", text=text), DbcCodec("d.dbc", text=text)
    enc = tx.encode_values("Set_Input_Vel", {"Input_Vel": 1.0, "Input_Torque_FF": math.nan})
    assert enc.saturated == ("Input_Torque_FF",)
    decoded = rx.decode_values(enc.message)
    assert not isinstance(decoded, Rejection)
    assert decoded[1]["Input_Torque_FF"] == pytest.approx(0.5)


# signals without a DBC range ([0|0]: cantools reads no minimum or maximum)
RAW_DBC = """VERSION ""

NS_ :

BS_:

BU_: A B

BO_ 5 Raw: 3 A
 SG_ S8 : 0|8@1- (0.5,0) [0|0] "" B
 SG_ U8 : 8|8@1+ (2,10) [0|0] "" B
 SG_ K2 : 16|8@1+ (2,0) [0|0] "" B
"""


@pytest.mark.parametrize(
    ("values", "want", "saturated"),
    [
        ({"S8": -100.0, "U8": 5.0, "K2": -1.0}, {"S8": -64.0, "U8": 10.0, "K2": 0.0}, 3),
        ({"S8": 100.0, "U8": 600.0, "K2": 600.0}, {"S8": 63.5, "U8": 520.0, "K2": 510.0}, 3),
        ({"S8": -64.0, "U8": 10.0, "K2": 510.0}, {"S8": -64.0, "U8": 10.0, "K2": 510.0}, 0),
        ({"S8": 63.5, "U8": 520.0, "K2": 2.6}, {"S8": 63.5, "U8": 520.0, "K2": 2.0}, 0),
    ],
)
def test_a_signal_without_a_dbc_range_gets_the_range_of_its_raw_bits(
    values: dict[str, float], want: dict[str, float], saturated: int
) -> None:
    """Signed 8 bits x 0.5: -64..63.5; unsigned 8 bits x 2 + 10: 10..520; x 2: 0..510. A value
    between two raw steps is sent as the nearest (2.6 with step 2: 2)."""
    tx, rx = DbcCodec("raw.dbc", text=RAW_DBC), DbcCodec("raw.dbc", text=RAW_DBC)
    enc = tx.encode_values("Raw", values)
    assert len(enc.saturated) == saturated
    decoded = rx.decode_values(enc.message)
    assert not isinstance(decoded, Rejection) and decoded[1] == want


def test_compiled_is_false_unless_every_format_is_bitstruct_c(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from types import SimpleNamespace

    codec = DbcCodec("drive.dbc", text=DRIVE_DBC)
    assert codec._check_compiled()  # the compiled bitstruct.c is installed here
    m = codec.db.messages[0]
    pure = SimpleNamespace(big_endian=object(), little_endian=object())
    monkeypatch.setattr(m, "_codecs", {**m._codecs, "formats": pure})
    assert not codec._check_compiled()
    monkeypatch.setattr(m, "_codecs", {})  # a cantools without that layout: cannot tell
    assert not codec._check_compiled()


def _contract_with(extra: str, attrs: str = "", drop: str = "") -> str:
    """hilbridge.dbc with an extra message (before the comments), extra attributes, a line out."""
    text = Codec().dbc_path.read_text()
    if drop:
        assert drop in text
        text = text.replace(drop, "")
    head, sep, tail = text.partition("\nCM_ ")
    return head + "\n" + extra + "\n" + sep + tail + attrs


TINY = 'BO_ 1280 Tiny: {dlc} CONTROLLER\n SG_ CRC : 0|8@1+ (1,0) [0|255] "" ROBOT\n'
TINY_E2E = 'BA_ "HilE2EProfile" BO_ 1280 1;\nBA_ "HilE2EDataID" BO_ 1280 77;\n'


def test_an_e2e_message_needs_room_for_crc_and_counter() -> None:
    with pytest.raises(CodecError, match=r"^DBC tiny\.dbc: Tiny: E2E needs DLC >= 2$"):
        DbcCodec("tiny.dbc", text=_contract_with(TINY.format(dlc=1), TINY_E2E))
    two = DbcCodec("tiny.dbc", text=_contract_with(TINY.format(dlc=2), TINY_E2E))
    assert two.spec("Tiny").data_id == 77


def test_a_protected_message_without_a_data_id_does_not_fit() -> None:
    text = _contract_with("", drop='BA_ "HilE2EDataID" BO_ 272 49;\n')
    with pytest.raises(CodecError, match=r"^DBC p\.dbc does not fit the codec: KeyError"):
        DbcCodec("p.dbc", text=text)


def test_only_a_dbc_is_loaded_strictly(tmp_path: Path) -> None:
    """Another format's text is refused, and cantools' strict checks apply (overlapping
    signals), from text and from a file."""
    kcd = Codec().db.as_kcd_string()
    with pytest.raises(CodecError, match=r"^cannot load DBC k\.dbc: .*Invalid syntax"):
        DbcCodec("k.dbc", text=kcd)
    overlap = DRIVE_DBC.replace("SG_ Axis_State : 32|8@1+", "SG_ Axis_State : 28|8@1+")
    with pytest.raises(CodecError, match=r"^cannot load DBC o\.dbc: .*overlap"):
        DbcCodec("o.dbc", text=overlap)
    path = tmp_path / "o.dbc"
    path.write_text(overlap)
    with pytest.raises(CodecError, match=r"overlap"):
        DbcCodec(path)


def test_a_database_that_is_not_can_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    import cantools

    monkeypatch.setattr(cantools.database, "load_file", lambda *a, **k: object())
    with pytest.raises(CodecError, match=r"^x\.cdd is not a CAN database$"):
        DbcCodec("x.cdd")


def test_the_contract_codec_does_not_know_the_dbcs_other_messages(tmp_path: Path) -> None:
    path = tmp_path / "more.dbc"
    path.write_text(_contract_with(TINY.format(dlc=2)))
    codec = Codec(path)
    r = codec.decode(can.Message(arbitration_id=1280, data=bytes(2), is_extended_id=False))
    assert r == Rejection("unknown_id", 1280, "ID 0x500 not in the DBC")


def test_the_raw_value_is_rounded_after_the_offset() -> None:
    """raw = round((v - offset) / scale), half to even (cantools): offset 0.5: 1.2 -> raw 1
    -> 1.5; offset 1: 2.5 -> raw 1.5 -> 2 -> 3.0 (rounding v first would give 1.5 and 2.0)."""
    text = RAW_DBC.replace('(0.5,0) [0|0] "" B', '(1,0.5) [0|0] "" B').replace(
        '(2,10) [0|0] "" B', '(1,1) [0|0] "" B'
    )
    tx, rx = DbcCodec("r.dbc", text=text), DbcCodec("r.dbc", text=text)
    decoded = rx.decode_values(tx.encode_values("Raw", {"S8": 1.2, "U8": 2.5, "K2": 0.0}).message)
    assert not isinstance(decoded, Rejection)
    assert (decoded[1]["S8"], decoded[1]["U8"]) == (1.5, 3.0)
