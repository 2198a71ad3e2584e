"""``hilbridge robot``: a timed run."""

from __future__ import annotations

import json

import pytest

from hilbridge.cli import main


def test_robot_command_runs_for_duration(channel: str, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(
        ["robot", "--realtime", "--duration", "0.3", "--json", "-i", "virtual", "-c", channel]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["node"] == "robot" and out["periods"] == 31
    assert out["commands_rx"] == 0 and out["watchdog_trips"] == 0
    assert "deadline_p99_ms" in out


def test_robot_on_the_in_process_bus_warns(capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 13: as the controller does, the robot says nothing outside can reach it."""
    argv = ["robot", "-i", "virtual", "-c", "robot-warn-test", "--realtime", "--duration", "0.05"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "hilbridge robot: warning: the virtual bus is in-process only" in err
