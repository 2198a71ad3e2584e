"""``hilbridge demo``; bad numeric options of the node commands."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hilbridge.cli import main

DEMO_KEYS = {
    "rms_ss",
    "max_ss",
    "frames_tx",
    "frames_rx",
    "rejected",
    "watchdog_trips",
    "wall_s",
    "sim_s",
    "latency_p50_ms",
    "latency_p99_ms",
    "overruns",
    "bus_load",
}


@pytest.mark.slow
def test_demo_json_log_and_plot(
    tmp_path: Path, channel: str, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "run.asc"
    rc = main(
        [
            "demo",
            "--duration",
            "2",
            "--noise",
            "fast",
            "--json",
            "--out",
            str(tmp_path / "out"),
            "--log",
            str(log),
            "-i",
            "virtual",
            "-c",
            channel,
        ]
    )
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= DEMO_KEYS
    assert out["mode"] == "lockstep"  # the default on the virtual bus
    assert out["sim_s"] == pytest.approx(2.0)
    assert out["noise"] == "fast" and out["rejected"] == 0
    assert (tmp_path / "out" / "run.png").stat().st_size > 10_000
    from hilbridge.logs import read_sidecar

    side = read_sidecar(log)
    assert side is not None and side["complete"] is True
    # every frame sent in the run is in the log exactly once (logged by the robot's endpoint)
    frames = [ln for ln in log.read_text().splitlines() if " Rx " in ln or " Tx " in ln]
    assert len(frames) == out["frames_tx"]


def test_demo_defaults_work_out_of_the_box(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr("hilbridge.transport.socketcan_available", lambda channel="vcan0": False)
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    rc = main(["demo", "--duration", "1", "--no-plot"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "tracking error" in text and "bus load" in text
    assert (tmp_path / "hilbridge-out" / "run.blf").stat().st_size > 0


def test_demo_bad_config_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[controller.observer]\nl_o = 0.1\n")
    rc = main(["demo", "--config", str(cfg), "--duration", "1", "--no-plot"])
    assert rc == 2
    assert "controller.observer.l_o" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["robot", "--duration", "nan"], "--duration"),
        (["robot", "--duration", "inf"], "--duration"),
        (["controller", "--duration", "-1"], "--duration"),
        (["demo", "--budget-ms", "nan", "--duration", "0.1", "--no-plot"], "--budget-ms"),
        (["controller", "--budget-ms", "-1", "--duration", "0.1"], "--budget-ms"),
        (["robot", "--wait-controller", "nan", "--duration", "0.05", "--lockstep"], "--wait"),
        (["demo", "--bitrate", "0", "--duration", "0.1", "--no-plot"], "--bitrate"),
    ],
)
def test_bad_numeric_options_are_one_line_errors(
    argv: list[str], flag: str, channel: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        rc = main([*argv, "--out", str(tmp_path)] if argv[0] == "demo" else argv)
    except SystemExit as exc:  # checked by the option's type, at parse time (issue 13)
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"hilbridge {argv[0]}: error: {flag}"), err


def test_demo_bus_load_is_a_fraction_of_the_bus_bitrate(
    channel: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["demo", "--duration", "1", "--no-plot", "--json", "--out", str(tmp_path)]
    assert main([*argv, "--bitrate", "250000", "-i", "virtual", "-c", channel]) == 0
    out = json.loads(capsys.readouterr().out)
    # the same traffic (about 18 % of 500 kbit/s) is twice the share of 250 kbit/s
    assert out["bus_bitrate"] == 250_000 and 0.3 < out["bus_load"] < 0.45


def test_demo_unusable_out_dir_fails_before_the_run(
    channel: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    argv = ["demo", "--duration", "1", "--log", str(tmp_path / "run.asc")]
    rc = main([*argv, "--out", str(blocker / "out"), "-i", "virtual", "-c", channel])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("hilbridge demo: error: --out"), err
    assert not (tmp_path / "run.asc").exists()  # nothing was run


def test_demo_trajectory_is_named_and_out_must_be_a_directory(
    channel: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 13: demo and controller take --trajectory; summary and plot title name it; a
    file given as --out is said to be a file."""
    argv = ["demo", "--duration", "0.5", "--no-plot", "-i", "virtual", "-c", channel]
    assert main([*argv, "--trajectory", "figure_eight", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("hilbridge demo: figure_eight, smc controller")
    assert "not measured: the run ended at t = 0.5 s" in out
    assert main([*argv, "--trajectory", "circle", "--json", "--out", str(tmp_path)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["trajectory"] == "circle" and s["interrupted"] is False
    a_file = tmp_path / "file"
    a_file.write_text("")
    assert main([*argv, "--out", str(a_file)]) == 2
    assert (
        capsys.readouterr().err
        == f"hilbridge demo: error: --out {a_file}: is a file, not a directory\n"
    )


def test_an_interrupted_run_says_so() -> None:
    from hilbridge.commands.demo import _text_summary

    summary = {
        "trajectory": "paper_circle",
        "controller": "smc",
        "noise": "none",
        "mode": "realtime",
        "bus": "virtual:x",
        "ideal_drives": False,
        "sim_s": 3.0,
        "wall_s": 3.0,
        "wall_per_sim": 1.0,
        "t_ss": 10.0,
        "rms_ss": None,
        "max_ss": None,
        "rms_meas_ss": None,
        "frames_tx": 1,
        "frames_rx": 1,
        "rejected": 0,
        "rejections": {},
        "lost_frames": 0,
        "watchdog_trips": 0,
        "safe_stops": 0,
        "controller_state": "TRACKING",
        "latency_p50_ms": 0.1,
        "latency_p99_ms": 0.2,
        "overruns": 0,
        "budget_ms": 5.0,
        "bus_bitrate": 500_000,
        "bus_load": 0.17,
    }
    assert "INTERRUPTED" not in _text_summary({**summary, "interrupted": False})
    assert "INTERRUPTED (SIGINT/SIGTERM)" in _text_summary({**summary, "interrupted": True})


def test_a_run_that_ends_normally_is_not_a_fault(
    channel: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """Its duration over: it says so, and a run that tracked to its end ends TRACKING."""
    args = ["demo", "--lockstep", "--duration", "3", "--json", "--no-plot"]
    rc = main([*args, "--interface", "virtual", "--channel", channel])
    s = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert s["stopped_by"] == "duration" and s["interrupted"] is False
    assert s["controller_state"] == "TRACKING" and s["controller_stopped_by"] == "max_ticks"
    assert s["safe_stops"] == 0


def test_sigint_says_interrupted(
    channel: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C: the run ends cleanly, with "interrupted" in the summary."""
    import os
    import signal

    from hilbridge.nodes.robot import RobotNode

    publish = RobotNode._publish

    def publish_then_ctrl_c(self: RobotNode) -> None:
        publish(self)
        if self.k == 50:  # half a second into the run, however long the start took
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(RobotNode, "_publish", publish_then_ctrl_c)
    previous = signal.getsignal(signal.SIGINT)
    try:
        args = ["demo", "--realtime", "--duration", "60", "--json", "--no-plot"]
        rc = main([*args, "--interface", "virtual", "--channel", channel])
    finally:
        signal.signal(signal.SIGINT, previous)
    s = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert s["stopped_by"] == "interrupted" and s["interrupted"] is True
    assert s["controller_stopped_by"] == "stop"
    assert 0.4 < s["sim_s"] < 60
