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


def test_drive_fault_option_parses_and_refuses_bad_specs(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from hilbridge.commands.robot import parse_drive_fault

    assert parse_drive_fault("emcy:FR:traction@5") == ("emcy", "FR", "traction", 5.0)
    assert parse_drive_fault("power_cycle:RL:steering@0.5") == (
        "power_cycle",
        "RL",
        "steering",
        0.5,
    )
    for bad, says in (
        ("emcy:XX:traction@1", "UNIT one of FL, FR, RL, RR"),
        ("boom:FR:traction@1", "KIND one of emcy"),
        ("emcy:FR:wheel@1", "AXIS must be traction or steering"),
        ("emcy:FR:traction@soon", "@T must be a time in s"),
        ("emcy:FR:traction@nan", "@T must be a finite time >= 0 s"),
        ("emcy:FR:traction@-1", "@T must be a finite time >= 0 s"),
    ):
        with pytest.raises(SystemExit) as info:
            main(["robot", "--drive-fault", bad])
        assert info.value.code == 2
        err = capsys.readouterr().err
        assert "hilbridge robot: error: --drive-fault:" in err and says in err, (bad, err)


def test_drive_fault_needs_an_emulated_drive(
    channel: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # (behaviour change, issue 12: our own units are a twin too, with fault_bit and silent)
    argv = ["robot", "--drive-fault", "emcy:FR:traction@1", "-i", "virtual", "-c", channel]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert (
        "--drive-fault: our drive units (--drives dbc) emulate fault_bit, silent, not 'emcy'" in err
    )


def test_drive_fault_of_our_own_units(channel: str, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["robot", "--lockstep", "--duration", "0.2", "--json", "--wait-controller", "0"]
    argv += ["--lockstep-timeout", "0.01", "--drive-fault", "fault_bit:RL:traction@0.1"]
    assert main([*argv, "-i", "virtual", "-c", channel]) == 0
    out = json.loads(capsys.readouterr().out)
    (f,) = out["drive_faults_injected"]
    assert (f["kind"], f["unit"]) == ("fault_bit", "RL") and f["t"] == pytest.approx(0.1)
    assert out["drives"]["protocol"] == "dbc"


def test_drive_fault_is_injected_at_its_time(
    channel: str, capsys: pytest.CaptureFixture[str]
) -> None:
    # no controller: the emulated drives boot and wait; the fault is injected all the same
    argv = ["robot", "--lockstep", "--drives", "odrive", "--duration", "0.2", "--json"]
    argv += ["--wait-controller", "0", "--lockstep-timeout", "0.01"]
    argv += ["--drive-fault", "axis_error:RR:steering@0.1", "-i", "virtual", "-c", channel]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    (f,) = out["drive_faults_injected"]
    assert (f["kind"], f["unit"], f["axis"]) == ("axis_error", "RR", "steering")
    assert 0.1 - 1e-9 <= f["t"] < 0.1 + 0.03
