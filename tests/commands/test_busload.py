"""``hilbridge busload``: the table, JSON and one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hilbridge.cli import main
from hilbridge.codec import default_dbc_path


def test_command_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["busload", "--bitrate", "500000", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert 0 < out["load"] <= 0.30
    assert {m["name"] for m in out["messages"]} >= {"Position", "WheelCmd_FL", "Heartbeat_Robot"}


def test_command_table_and_bad_args(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["busload", "--bitrate", "250000", "--rate", "50"]) == 0
    assert "total" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["busload", "--rate", "-1"])
    assert main(["busload", "--dbc", "/nonexistent.dbc"]) == 2


def test_command_fd_message_in_dbc_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = default_dbc_path().read_text()
    extra = 'BO_ 1000 BigFd: 64 ROBOT\n SG_ A : 0|8@1+ (1,0) [0|255] "" CONTROLLER\n\n'
    dbc = tmp_path / "fd.dbc"
    dbc.write_text(text.replace('CM_ "hilbridge CAN', extra + 'CM_ "hilbridge CAN', 1))
    assert main(["busload", "--dbc", str(dbc)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "fd.dbc" in err[0] and "BigFd (ID 0x3E8)" in err[0], err


def test_python_can_bus_options_and_the_overload_exit_status(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 13: busload takes python-can's -b (and its configured bit rate); a rate
    the bus cannot carry is said and exits 1; an absurd rate is refused."""
    assert main(["busload", "-b", "250000", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["bitrate"] == 250_000
    monkeypatch.setenv("CAN_BITRATE", "125000")
    assert main(["busload", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["bitrate"] == 125_000
    assert main(["busload", "--rate", "2000"]) == 1
    assert "overloaded" in capsys.readouterr().out
    for rate in ("1e6", "nan", "0"):
        with pytest.raises(SystemExit) as exc:
            main(["busload", "--rate", rate])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith("hilbridge busload: error: --rate: must be") and err.count("\n") == 1
