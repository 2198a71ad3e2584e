"""``hilbridge replay``: every frame in order, timing options, bad input."""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from logs_fixtures import small_log

from hilbridge.cli import main as cli
from hilbridge.commands.replay import parse_ids
from hilbridge.logs import RunLog
from hilbridge.transport import open_bus

CHANNEL = "hilbridge-test-replay"


@pytest.fixture
def rx() -> Iterator[can.BusABC]:
    bus = open_bus(interface="virtual", channel=CHANNEL)
    yield bus
    bus.shutdown()


def drain(bus: can.BusABC) -> list[can.Message]:
    got = []
    while (m := bus.recv(0.0)) is not None:
        got.append(m)
    return got


def write_log(path: Path, n: int = 120) -> list[can.Message]:
    msgs = [
        can.Message(
            timestamp=100.0 + i * 0.001,
            arbitration_id=(0x100, 0x101, 0x110, 0x200)[i % 4],
            is_extended_id=False,
            data=bytes([i % 256, 1, 2, 3]),
            is_rx=bool(i % 2),
        )
        for i in range(n)
    ]
    with RunLog(path, {"command": "test"}) as log:
        for m in msgs:
            log(m)
    return msgs


BUS = ["--interface", "virtual", "--channel", CHANNEL, "--quiet"]


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_replay_sends_every_frame_in_order(tmp_path: Path, rx: can.BusABC, suffix: str) -> None:
    path = tmp_path / f"run{suffix}"
    msgs = write_log(path)
    assert cli(["replay", str(path), "--fast", *BUS]) == 0
    got = drain(rx)
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [
        (m.arbitration_id, bytes(m.data)) for m in msgs
    ]


def test_replay_in_time_at_speed_and_only(tmp_path: Path, rx: can.BusABC) -> None:
    path = tmp_path / "run.log"
    msgs = write_log(path)  # 0.12 s of traffic: x10 plays it in ~12 ms
    assert cli(["replay", str(path), "--speed", "10", "--only", "0x100,0x110-0x111", *BUS]) == 0
    got = drain(rx)
    want = [m for m in msgs if m.arbitration_id in (0x100, 0x110)]
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in want]


def test_broken_log_sends_nothing(
    tmp_path: Path, rx: can.BusABC, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "run.log"
    write_log(path)
    text = path.read_text()
    path.write_text(text[: len(text) // 2 + 7])
    assert cli(["replay", str(path), "--fast", *BUS]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "line" in err and "--partial" in err
    assert drain(rx) == []
    assert cli(["replay", str(path), "--fast", "--partial", *BUS]) == 0
    assert 0 < len(drain(rx)) < 120


def test_empty_selection(
    tmp_path: Path, rx: can.BusABC, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "run.log"
    write_log(path)
    assert cli(["replay", str(path), "--only", "0x7FF", *BUS]) == 2
    assert "no frames" in capsys.readouterr().err


def test_parse_ids() -> None:
    assert parse_ids("0x100,0x200-0x202, 512") == frozenset({0x100, 0x200, 0x201, 0x202})
    for bad in ("", "zz", "0x300-0x200", "-1", "0x20000000"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_ids(bad)


@pytest.mark.parametrize("argv", [["--speed", "0"], ["--speed", "2", "--fast"], ["--only", "q"]])
def test_bad_options(tmp_path: Path, argv: list[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli(["replay", str(tmp_path / "x.log"), *argv])
    assert exc.value.code == 2


@pytest.mark.parametrize("value", ["0", "-1", "nan"])
def test_replay_refuses_a_skip_that_is_not_positive(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], value: str
) -> None:
    path = small_log(tmp_path / "run.log")
    with pytest.raises(SystemExit) as exc:
        cli(["replay", str(path), "--skip", value, "--fast", "-q", "-i", "virtual", "-c", "r3"])
    assert exc.value.code == 2
    assert "--skip: must be > 0" in capsys.readouterr().err


def test_replay_on_the_in_process_bus_warns(
    tmp_path: Path, rx: can.BusABC, capsys: pytest.CaptureFixture[str]
) -> None:
    """Issue 13: like the controller, replay says nothing outside this process sees it."""
    path = tmp_path / "run.log"
    write_log(path)
    assert cli(["replay", str(path), "--fast", *BUS]) == 0
    assert (
        "hilbridge replay: warning: the virtual bus is in-process only" in capsys.readouterr().err
    )
    drain(rx)


@pytest.mark.parametrize(
    ("content", "helps"),
    [(b"", False), (bytes((k * 89 + 7) % 256 for k in range(2048)), False), (None, True)],
)
def test_partial_is_suggested_only_where_it_helps(
    tmp_path: Path,
    rx: can.BusABC,
    capsys: pytest.CaptureFixture[str],
    content: bytes | None,
    helps: bool,
) -> None:
    """Issue 13: --partial was suggested for an empty file and random bytes."""
    path = tmp_path / "run.blf"
    if content is None:  # a log cut in the middle: --partial keeps its first half
        write_log(path)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    else:
        path.write_bytes(content)
    assert cli(["replay", str(path), "--fast", *BUS]) == 2
    assert ("--partial" in capsys.readouterr().err) is helps
    assert drain(rx) == []
