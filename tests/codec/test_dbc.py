"""The real data file dbc/hilbridge.dbc: strict cantools, canmatrix, contents, tools."""

from __future__ import annotations

import logging
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import can
import cantools
import pytest

from hilbridge.codec import (
    Codec,
    CodecError,
    ControllerState,
    DriveUnit,
    HeartbeatFrame,
    PositionFrame,
    WheelCommandFrame,
    default_dbc_path,
)

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "dbc" / "hilbridge.dbc"


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    loaded = cantools.database.load_file(str(DBC), strict=True)
    assert isinstance(loaded, cantools.database.can.Database)
    return loaded


def test_default_path_is_the_repo_file_and_packaged_by_pyproject(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("HILBRIDGE_DBC", raising=False)
    assert default_dbc_path().resolve() == DBC.resolve()
    pyproject = tomllib.loads((REPO / "pyproject.toml").read_text())
    include = pyproject["tool"]["hatch"]["build"]["targets"]["wheel"]["force-include"]
    assert include["dbc/hilbridge.dbc"] == "hilbridge/data/hilbridge.dbc"


def test_env_var_and_bad_path(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("HILBRIDGE_DBC", str(tmp_path / "missing.dbc"))
    with pytest.raises(CodecError, match="not found"):
        Codec()
    broken = tmp_path / "broken.dbc"
    broken.write_text('VERSION ""\nBO_ 1 X: 8 Vector__XXX\n SG_ A : 0|80@1+ (1,0) [0|1] "" X\n')
    with pytest.raises(CodecError):
        Codec(broken)


def test_canmatrix_parses_without_warnings(caplog: pytest.LogCaptureFixture) -> None:
    import canmatrix.formats

    with caplog.at_level(logging.WARNING):
        dbs = canmatrix.formats.loadp(str(DBC))
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING], caplog.text
    frames = {f.name: f for f in dbs[""].frames}
    assert len(frames) == 12
    assert frames["Position"].cycle_time == 10
    assert frames["WheelCmd_FL"].attributes["HilE2EProfile"] == "P02"


def test_nodes_and_messages(db: cantools.database.can.Database) -> None:
    assert {n.name for n in db.nodes} >= {
        "LOC_SENSOR",
        "CONTROLLER",
        "DU_FL",
        "DU_FR",
        "DU_RL",
        "DU_RR",
    }
    assert all(not m.is_extended_frame and m.frame_id <= 0x7FF for m in db.messages)
    for m in db.messages:
        assert m.comment, m.name
        assert m.cycle_time, m.name
        for s in m.signals:
            assert s.comment, (m.name, s.name)
            assert s.minimum is not None and s.maximum is not None, (m.name, s.name)


def test_priorities_safety_first(db: cantools.database.can.Database) -> None:
    ids = {m.name: m.frame_id for m in db.messages}
    safety = [ids["Position"]] + [ids[f"WheelCmd_{u.name}"] for u in DriveUnit]
    others = [
        i for n, i in ids.items() if n.startswith(("DriveStatus", "ControllerStatus", "Heartbeat"))
    ]
    assert max(safety) < min(others)
    assert ids["Position"] == 0x110 and ids["WheelCmd_FL"] == 0x101


def test_cycle_times_100hz(db: cantools.database.can.Database) -> None:
    for m in db.messages:
        if m.name == "Position" or m.name.startswith("WheelCmd"):
            assert m.cycle_time == 10


def test_resolution_and_ranges(db: cantools.database.can.Database) -> None:
    pos = db.get_message_by_name("Position")
    for name in ("X", "Y"):
        s = pos.get_signal_by_name(name)
        assert s.scale <= 0.001 and s.unit == "m"
        assert s.minimum <= -1000 and s.maximum >= 1000
        raw_max = 2 ** (s.length - 1) - 1
        assert raw_max * s.scale >= s.maximum  # range representable
    for u in DriveUnit:
        cmd = db.get_message_by_name(f"WheelCmd_{u.name}")
        v, a = cmd.get_signal_by_name("Speed"), cmd.get_signal_by_name("Angle")
        assert v.scale <= 0.001 and v.unit == "m/s" and (v.minimum, v.maximum) == (-5, 5)
        assert a.scale <= 0.001 and a.unit == "rad" and a.maximum >= math.pi / 2
        assert {"Enable", "Brake"} <= {s.name for s in cmd.signals}
        st = db.get_message_by_name(f"DriveStatus_{u.name}")
        assert {"Speed", "Angle", "Watchdog", "Limit", "Fault"} <= {s.name for s in st.signals}
    ctl = db.get_message_by_name("ControllerStatus")
    choices = ctl.get_signal_by_name("State").choices
    assert choices is not None and {int(k): str(v) for k, v in choices.items()} == {
        s.value: s.name for s in ControllerState
    }


@pytest.mark.slow
def test_cantools_dump_lists_every_message(db: cantools.database.can.Database) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(DBC)],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    for m in db.messages:
        assert f"Name:           {m.name}" in out


@pytest.mark.slow
def test_cantools_decode_reads_a_candump_log(tmp_path: Path) -> None:
    codec = Codec()
    log = tmp_path / "run.log"
    writer = can.CanutilsLogWriter(str(log), channel="vcan0")
    frames = [
        PositionFrame(1.5, -2.25),
        WheelCommandFrame(DriveUnit.RR, 0.75, -0.125),
        HeartbeatFrame(2, 0, 7),
    ]
    for k, f in enumerate(frames):
        msg = codec.encode(f).message
        msg.timestamp = 1.0 + k
        writer(msg)
    writer.stop()
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC)],
        stdin=log.open(),
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    assert "Position(" in out and "X: 1.5 m" in out and "Y: -2.25 m" in out
    assert "WheelCmd_RR(" in out and "Speed: 0.75 m/s" in out and "Angle: -0.125 rad" in out
    assert "Heartbeat_Robot(" in out and "Alive: 7" in out


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda t: t.replace("BO_ 1666 Heartbeat_Robot", "BO_ 1667 Heartbeat_Other"),
            "Heartbeat_Robot",
        ),
        (lambda t: t.replace('BA_ "HilE2EProfile" BO_ 272 1;\n', ""), "Position must be E2E"),
        (lambda t: t.replace("BO_ 257 WheelCmd_FL: 6", "BO_ 257 WheelCmd_FL: 1"), "WheelCmd_FL"),
    ],
)
def test_dbc_that_does_not_fit_the_contract(tmp_path: Path, edit, match: str) -> None:  # type: ignore[no-untyped-def]
    bad = tmp_path / "bad.dbc"
    bad.write_text(edit(DBC.read_text()))
    with pytest.raises(CodecError, match=match):
        Codec(bad)
