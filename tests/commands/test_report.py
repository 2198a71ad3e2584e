"""``hilbridge report``: CSV, PNG and summary from logs; bad input is a one-line error."""

from __future__ import annotations

import csv
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from logs_fixtures import DEMO_TICKS, OLD_LOG, edit_sidecar, small_log

from hilbridge.cli import main as cli
from hilbridge.codec import Codec, PositionFrame, default_dbc_path
from hilbridge.logs import read_log

PNGS = ("path.png", "errors.png", "wheels.png", "observer.png", "rejections.png")


@pytest.mark.slow
def test_report_of_a_demo_log(demo_logs: Callable[[str], Path], tmp_path: Path) -> None:
    log = demo_logs(".blf")
    out = tmp_path / "rep"
    assert cli(["report", str(log), "-o", str(out)]) == 0
    n_frames = len(read_log(log).messages)
    for name in PNGS:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    with (out / "frames.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == n_frames  # the robot's view: every frame once
    assert {r["status"] for r in rows} == {"ok"}
    with (out / "signals.csv").open() as f:
        signals = list(csv.DictReader(f))
    xs = [float(r["value"]) for r in signals if r["name"] == "Position.X"]
    assert len(xs) == DEMO_TICKS
    names = {r["name"] for r in signals}
    for needed in ["WheelCmd_RR.Angle", "DriveStatus_FL.Watchdog", "ControllerStatus.P3Hat"]:
        assert needed in names
    summary = (out / "summary.md").read_text()
    assert "rms" in summary and f"| Position | {DEMO_TICKS} |" in summary
    assert "rejected: 0" in summary and "TRACKING" in summary
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]  # no temp dir left


def test_rejected_frames_are_reported(demo_logs: Callable[[str], Path], tmp_path: Path) -> None:
    src = demo_logs(".log")
    log = tmp_path / "bad.log"
    lines = src.read_text().splitlines(keepends=True)
    i = [k for k, ln in enumerate(lines) if " 110#" in ln][50]
    head, rest = lines[i].rsplit("#", 1)
    data, direction = rest.split()
    raw = bytearray(bytes.fromhex(data))
    raw[0] ^= 0xFF  # break the E2E CRC of the 51st position frame
    lines[i] = f"{head}#{raw.hex().upper()} {direction}\n"
    log.write_text("".join(lines))  # no sidecar: a foreign log
    out = tmp_path / "rep"
    assert cli(["report", str(log), "-o", str(out), "--no-plots"]) == 0
    with (out / "frames.csv").open() as f:
        rows = list(csv.DictReader(f))
    bad = [r for r in rows if r["status"] != "ok"]
    assert [r["status"] for r in bad] == ["crc"] and bad[0]["id"] == "0x110"
    summary = (out / "summary.md").read_text()
    assert "rejected: 1 (crc 1)" in summary and "no sidecar" in summary


def test_broken_log_writes_nothing(
    demo_logs: Callable[[str], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = demo_logs(".blf")
    log = tmp_path / "cut.blf"
    log.write_bytes(src.read_bytes()[: src.stat().st_size // 2])
    out = tmp_path / "rep"
    assert cli(["report", str(log), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(log) in err and "byte offset" in err
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cut.blf"]
    # an existing report directory is left as it was
    out.mkdir()
    (out / "summary.md").write_text("old")
    assert cli(["report", str(log), "-o", str(out)]) == 2
    assert (out / "summary.md").read_text() == "old" and len(list(out.iterdir())) == 1


def test_report_other_dbc_and_empty_log(
    demo_logs: Callable[[str], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "other.dbc"
    other.write_text(default_dbc_path().read_text().replace('"hilbridge"', '"other"', 1))
    log = tmp_path / "run.blf"
    shutil.copy(demo_logs(".blf"), log)
    shutil.copy(demo_logs(".blf").with_name("run.blf.json"), tmp_path / "run.blf.json")
    assert cli(["report", str(log), "--dbc", str(other), "-o", str(tmp_path / "r")]) == 2
    assert "another DBC" in capsys.readouterr().err
    empty = tmp_path / "empty.log"
    empty.write_text("")
    assert cli(["report", str(empty), "-o", str(tmp_path / "r")]) == 2
    assert "no frames" in capsys.readouterr().err
    foreign = tmp_path / "foreign.log"
    foreign.write_text("(0.000000) can0 7E8#0102 R\n(0.010000) can0 7E9#0102 R\n")
    assert cli(["report", str(foreign), "-o", str(tmp_path / "r")]) == 2
    assert "none of its 2 frames is in the DBC" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_candump_log_of_hilbridge_frames(tmp_path: Path) -> None:
    """A capture by candump -L (no direction, no sidecar) of a few position frames."""
    codec = Codec()
    lines = []
    for k in range(20):
        msg = codec.encode(PositionFrame(2.0 * k / 100, 2.0, 0)).message
        lines.append(f"({1000 + k * 0.01:.6f}) vcan0 110#{msg.data.hex().upper()}\n")
    log = tmp_path / "candump.log"
    log.write_text("".join(lines))
    out = tmp_path / "rep"
    assert cli(["report", str(log), "-o", str(out)]) == 0
    assert "| Position | 20 |" in (out / "summary.md").read_text()


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        ({"run": "x"}, "'run' is not a table"),
        ({"dbc": "x"}, "'dbc' is not a table"),
        ({"dbc": {"sha256": 5}}, "dbc.sha256 is not a string"),
    ],
)
@pytest.mark.parametrize("command", ["rerun", "report"])
def test_malformed_sidecar_is_a_one_line_error(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    changes: dict[str, Any],
    words: str,
    command: str,
) -> None:
    path = small_log(tmp_path / "run.log")
    edit_sidecar(path, **changes)
    extra = ["-o", str(tmp_path / "rep"), "--no-plots"] if command == "report" else []
    assert cli([command, str(path), *extra]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"hilbridge {command}: error: {path}: ") and words in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "rep").exists()


def test_report_into_an_existing_file_is_a_one_line_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = small_log(tmp_path / "run.log")
    target = tmp_path / "taken"
    target.write_text("keep me")
    assert cli(["report", str(path), "-o", str(target), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"hilbridge report: error: {target}: cannot write the report")
    assert target.read_text() == "keep me"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".taken.")] == []


def test_report_tolerates_odd_sidecar_versions(tmp_path: Path) -> None:
    path = small_log(tmp_path / "run.log")
    edit_sidecar(path, versions="unknown")
    assert cli(["report", str(path), "-o", str(tmp_path / "rep"), "--no-plots"]) == 0
    assert "hilbridge None" in (tmp_path / "rep" / "summary.md").read_text()


def test_numbers_and_paths_are_checked(
    demo_logs: Callable[[str], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 13: --t-ss nan ran ("t >= nan s"); a directory was "no such log file"."""
    log = demo_logs(".blf")
    for value in ("nan", "-1", "inf"):
        with pytest.raises(SystemExit) as exc:
            cli(["report", str(log), "--t-ss", value, "-o", str(tmp_path / "r")])
        assert exc.value.code == 2
        assert capsys.readouterr().err.startswith("hilbridge report: error: --t-ss: must be")
    assert not (tmp_path / "r").exists()
    assert cli(["report", str(tmp_path)]) == 2
    assert f"{tmp_path}: is a directory, not a log file" in capsys.readouterr().err


def test_signals_csv_joins_with_cantools_and_the_dbc(
    demo_logs: Callable[[str], Path], tmp_path: Path
) -> None:
    """signals.csv: every signal of every frame, by the DBC's names, CRC and counter too,
    with the values cantools decodes and the DBC's units (issue 13)."""
    import cantools

    log = demo_logs(".blf")
    out = tmp_path / "rep"
    assert cli(["report", str(log), "-o", str(out), "--no-plots"]) == 0
    with (out / "signals.csv").open() as f:
        rows = list(csv.DictReader(f))
    with (out / "frames.csv").open() as f:
        frames = {int(r["index"]): r for r in csv.DictReader(f)}
    db = cantools.database.load_file(str(default_dbc_path()))
    expected: dict[tuple[int, str], tuple[float, str]] = {}
    for index, msg in enumerate(read_log(log).messages):
        if index not in frames:
            continue  # a frame seen twice (sent and received) is reported once
        m = db.get_message_by_frame_id(msg.arbitration_id)
        values = m.decode(bytes(msg.data), decode_choices=False)
        for sig in m.signals:
            expected[(index, f"{m.name}.{sig.name}")] = (float(values[sig.name]), sig.unit or "")
    got = {(int(r["index"]), r["name"]): (float(r["value"]), r["unit"]) for r in rows}
    assert got == expected
    assert {r["name"] for r in rows} >= {"Position.CRC", "Position.Counter", "WheelCmd_FL.CRC"}
    assert all(r["name"] == f"{r['message']}.{r['signal']}" for r in rows)
    assert {r["status"] for r in rows} == {"ok"}


def test_another_runs_sidecar_is_refused_unless_forced(
    demo_logs: Callable[[str], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 13: a sidecar from another run gave an rms of metres and exit 0."""
    from logs_fixtures import record_demo

    log = demo_logs(".blf")
    other = tmp_path / "other.blf"
    record_demo(other, "--noise", "fast")  # same length and IDs, other frames
    side = str(other) + ".json"
    out = tmp_path / "rep"
    capsys.readouterr()
    assert cli(["report", str(log), "--sidecar", side, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"not the sidecar of {log}" in err and "SHA-256 differs" in err and "--force" in err
    assert not out.exists()
    assert (
        cli(["report", str(log), "--sidecar", side, "-o", str(out), "--force", "--no-plots"]) == 0
    )
    assert "warning" in capsys.readouterr().err
    # its own sidecar is the right one
    assert cli(["report", str(log), "-o", str(tmp_path / "own"), "--no-plots"]) == 0


@pytest.mark.slow
def test_without_a_sidecar_no_tracking_error_is_made_up(
    demo_logs: Callable[[str], Path], tmp_path: Path
) -> None:
    """Issue 13: a converted log without a sidecar was measured against the default path."""
    log = tmp_path / "converted.asc"
    log.write_bytes(demo_logs(".asc").read_bytes())
    out = tmp_path / "rep"
    assert cli(["report", str(log), "-o", str(out)]) == 0
    summary = (out / "summary.md").read_text()
    assert "reference path is unknown" in summary and "rms" not in summary.split("## Frames")[0]
    assert not (out / "errors.png").exists()


def test_report_of_a_log_recorded_before_the_rate_was_stored_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a real log of hilbridge 302f049 (tests/data/runlog1-302f049), whose sidecar's
    # configuration holds robot.sensor_rate_hz and safety.sensor_period, retired since
    out = tmp_path / "report"
    assert cli(["report", str(OLD_LOG), "-o", str(out), "--no-plots"]) == 0
    err = capsys.readouterr().err
    assert err.count("warning: ") == err.count("recorded by an older hilbridge: ") == 3, err
    summary = (out / "summary.md").read_text()
    assert "- recorded by `hilbridge demo`" in summary and "rate 100 Hz" in summary
    for key, now in (
        ("robot.sensor_rate_hz = 100.0", "controller.rate_hz = 100"),
        ("safety.sensor_period = 0.01", "1 / controller.rate_hz = 0.01"),
    ):
        assert (
            f"- recorded by an older hilbridge: config.{key} dropped: no longer a setting, "
            f"{now} gives the same"
        ) in summary
    assert "- reference: paper_circle" in summary  # the recorded configuration's path
    with (out / "signals.csv").open() as f:
        assert sum(1 for _ in f) > DEMO_TICKS
