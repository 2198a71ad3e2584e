"""``hilbridge scenarios``: JSON output and option errors."""

from __future__ import annotations

import json

import pytest

from hilbridge.cli import main


@pytest.mark.slow
def test_cli_json(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["scenarios", "--only", "repeated_counter", "--json", "--start", "2"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert [o["scenario"] for o in out] == ["repeated_counter"]
    keys = {"scenario", "injected", "detected", "time_to_safe_stop_s", "rms_after_recovery"}
    assert keys | {"passed"} <= set(out[0])
    assert out[0]["passed"] is True and out[0]["time_to_safe_stop_s"] is None


def test_cli_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios", "--only", "nope"]) == 2
    assert "unknown scenario nope" in capsys.readouterr().err
    assert main(["scenarios", "--start", "-1"]) == 2
    assert main(["scenarios", "--list"]) == 0
    assert "sensor_loss" in capsys.readouterr().out
