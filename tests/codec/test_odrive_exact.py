"""The ODrive CANSimple codec, exactly (found by mutation testing, issue 16).

Protocol facts (ODrive firmware 0.6, ``odrive_can`` ``can_simple_messages.hpp``): the
11-bit ID is ``node_id << 5 | cmd_id``, so a node ID has 6 bits (0..63); Set_Input_Vel
(0x00D) carries Input_Vel and Input_Torque_FF as float32. The DBC ships in the wheel as
``hilbridge/data/odrive-cansimple.dbc`` (pyproject force-include) and is read from the
repository's ``dbc/`` in an editable install.
"""

from __future__ import annotations

from pathlib import Path

import can
import pytest

import hilbridge.codec.odrive as odrive
from hilbridge.codec.odrive import OdriveCodec, dbc_text


def test_node_ids_are_six_bits() -> None:
    text = dbc_text([0, 63])
    assert "BO_ 1 Node0_Heartbeat: 8 ODRIVE_0" in text  # 0 << 5 | 0x001
    assert f"BO_ {63 << 5 | 0x00D} Node63_Set_Input_Vel: 8 CONTROLLER" in text
    for bad in (-1, 64):
        with pytest.raises(ValueError, match=rf"^ODrive node ID must be 0\.\.63, got {bad}$"):
            dbc_text([bad])


def test_a_missing_signal_is_sent_as_zero() -> None:
    tx, rx = OdriveCodec(), OdriveCodec()
    msg = tx.encode(0x10, "Set_Input_Vel", Input_Vel=1.5)
    assert msg.arbitration_id == 0x10 << 5 | 0x00D
    frame = rx.decode(msg)
    assert frame is not None and dict(frame.signals) == {"Input_Vel": 1.5, "Input_Torque_FF": 0.0}


def test_frames_that_are_not_ours_are_not_counted() -> None:
    rx = OdriveCodec()
    ours = 0x10 << 5 | 0x009
    assert rx.decode(can.Message(arbitration_id=0x101, data=bytes(6), is_extended_id=False)) is None
    assert rx.decode(can.Message(arbitration_id=ours, data=bytes(8), is_extended_id=True)) is None
    assert dict(rx.rejections) == {} and rx.rejected == 0
    short = can.Message(arbitration_id=ours, data=bytes(4), is_extended_id=False)
    assert rx.decode(short) is None and rx.rejected == 1  # ours but wrong: counted


def _fake_install(root: Path, packaged: bool) -> None:
    (root / "src" / "hilbridge" / "codec").mkdir(parents=True)
    (root / "dbc").mkdir()
    (root / "dbc" / "odrive-cansimple.dbc").write_text("repo")
    if packaged:
        (root / "src" / "hilbridge" / "data").mkdir()
        (root / "src" / "hilbridge" / "data" / "odrive-cansimple.dbc").write_text("wheel")


@pytest.mark.parametrize("packaged", [True, False], ids=["wheel", "editable"])
def test_default_dbc_path_wheel_then_repository(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, packaged: bool
) -> None:
    _fake_install(tmp_path, packaged)
    monkeypatch.delenv("HILBRIDGE_ODRIVE_DBC", raising=False)
    monkeypatch.setattr(odrive, "__file__", str(tmp_path / "src/hilbridge/codec/odrive.py"))
    want = "src/hilbridge/data/odrive-cansimple.dbc" if packaged else "dbc/odrive-cansimple.dbc"
    assert odrive.default_odrive_dbc_path() == tmp_path / want


def test_default_dbc_path_from_the_environment(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("HILBRIDGE_ODRIVE_DBC", str(tmp_path / "mine.dbc"))
    assert odrive.default_odrive_dbc_path() == tmp_path / "mine.dbc"
    monkeypatch.delenv("HILBRIDGE_ODRIVE_DBC")
    repo = Path(__file__).resolve().parents[2]
    assert odrive.default_odrive_dbc_path().resolve() == (repo / "dbc/odrive-cansimple.dbc")
