"""RunLog writing and robust log reading (hilbridge.logs)."""

from __future__ import annotations

import dataclasses
import enum
import gzip
import hashlib
import json
import os
import stat
import subprocess
import sys
import threading
from pathlib import Path

import can
import pytest
from logs_fixtures import OLD_LOG, edit_sidecar, small_log

from hilbridge.config import Config, from_mapping
from hilbridge.logs import (
    DIGEST_HEAD_FRAMES,
    SIDECAR_SCHEMA,
    UPGRADE_NOTES,
    FrameDigest,
    LogError,
    RunLog,
    check_sidecar,
    read_log,
    read_sidecar,
    sidecar_path,
)

# (suffix, timestamp resolution of the format in s, keeps direction)
FORMATS = [
    (".blf", 1e-8, True),
    (".asc", 1e-6, True),
    (".log", 1e-6, True),
    (".asc.gz", 1e-6, True),
    (".log.gz", 1e-6, True),
    (".trc", 1e-6, True),
    (".csv", 1e-6, False),  # python-can's CSV has no direction column
]
T0 = 1_765_000_000.0  # a plausible wall-clock time (s)


def sample_messages(n: int = 300) -> list[can.Message]:
    """Frames with standard and extended ids, every DLC 0..8, both directions."""
    msgs = []
    for i in range(n):
        dlc = i % 9
        msgs.append(
            can.Message(
                timestamp=T0 + i * 0.001 + (i % 7) * 1e-5,
                arbitration_id=(0x100 + i % 16) if i % 5 else (0x18DAF100 + i % 3),
                is_extended_id=not bool(i % 5),
                data=bytes((i * 7 + k) % 256 for k in range(dlc)),
                dlc=dlc,
                is_rx=bool(i % 3),
                channel=0,
            )
        )
    return msgs


def write(path: Path, msgs: list[can.Message], meta: dict | None = None) -> None:
    with RunLog(path, meta or {"seed": 1}) as log:
        for m in msgs:
            log(m)


def assert_same(a: list[can.Message], b: list[can.Message], resolution: float, rx: bool) -> None:
    assert len(a) == len(b)
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        assert (x.arbitration_id, x.is_extended_id, x.dlc, bytes(x.data)) == (
            y.arbitration_id,
            y.is_extended_id,
            y.dlc,
            bytes(y.data),
        ), i
        if rx:
            assert x.is_rx == y.is_rx, i
        # every format keeps time relative to the first frame (ASC stores only that)
        dt_a = x.timestamp - a[0].timestamp
        dt_b = y.timestamp - b[0].timestamp
        assert abs(dt_a - dt_b) <= resolution + 1e-9, (i, dt_a, dt_b)


@pytest.mark.parametrize(("suffix", "resolution", "rx"), FORMATS)
def test_round_trip(tmp_path: Path, suffix: str, resolution: float, rx: bool) -> None:
    msgs = sample_messages()
    path = tmp_path / f"run{suffix}"
    write(path, msgs)
    got = read_log(path)
    assert got.complete and got.problem is None
    assert_same(msgs, got.messages, resolution, rx)
    if suffix in (".blf", ".log", ".log.gz"):  # absolute time kept
        assert abs(got.messages[0].timestamp - msgs[0].timestamp) < 1e-3


def test_mf4_round_trip_or_clear_error(tmp_path: Path) -> None:
    """.mf4 needs python-can's mf4 extra (asammdf): a round trip with it, a clear error without."""
    path = tmp_path / "run.mf4"
    try:
        import asammdf  # noqa: F401
    except ImportError:
        with pytest.raises(LogError, match="asammdf"):
            RunLog(path, {})
        return
    msgs = [m for m in sample_messages() if m.dlc > 0]
    write(path, msgs)
    assert_same(msgs, read_log(path).messages, 1e-6, True)


def test_python_can_logger_output_reads(tmp_path: Path) -> None:
    """A log written by python-can itself (no sidecar) reads the same."""
    msgs = sample_messages(50)
    for suffix in (".blf", ".asc", ".log"):
        path = tmp_path / f"pc{suffix}"
        with can.Logger(path) as w:
            for m in msgs:
                w.on_message_received(m)
        got = read_log(path)
        assert got.sidecar is None
        assert_same(msgs, got.messages, 1e-6, True)


def test_candump_l_output_reads(tmp_path: Path) -> None:
    """Lines exactly as ``candump -L`` prints them (no direction column)."""
    path = tmp_path / "candump.log"
    path.write_text(
        "(1436509052.249713) vcan0 110#B100A80900401F00\n"
        "(1436509052.250105) vcan0 100#56020000A00F\n"
        "(1436509052.451512) vcan0 18DAF110#0102\n"
        "(1436509052.652007) vcan0 701#R\n"
    )
    got = read_log(path)
    assert [m.arbitration_id for m in got.messages] == [0x110, 0x100, 0x18DAF110, 0x701]
    assert got.messages[0].data == bytes.fromhex("B100A80900401F00")
    assert got.messages[2].is_extended_id and not got.messages[1].is_extended_id
    assert got.messages[3].is_remote_frame
    assert got.messages[1].timestamp == pytest.approx(1436509052.250105, abs=1e-6)


class Mode(enum.Enum):
    FAST = 1


@dataclasses.dataclass(frozen=True)
class Params:
    gain: float = 2.5
    mode: Mode = Mode.FAST
    pair: tuple[float, float] = (1.0, float("inf"))


def test_sidecar(tmp_path: Path) -> None:
    dbc = tmp_path / "x.dbc"
    dbc.write_bytes(b'VERSION ""\n')
    path = tmp_path / "run.blf"
    msgs = sample_messages(20)
    with RunLog(path, {"seed": 7, "params": Params(), "dbc_path": dbc}) as log:
        side = read_sidecar(path)
        assert side is not None and side["complete"] is False and side["frames"] == 0
        for m in msgs:
            log(m)
    side = read_sidecar(path)
    assert side is not None
    assert side["schema"] == "hilbridge-runlog/1"
    assert side["complete"] is True and side["error"] is None
    assert side["frames"] == 20
    assert side["tx"] == sum(not m.is_rx for m in msgs)
    assert side["rx"] == sum(m.is_rx for m in msgs)
    assert side["dbc"]["sha256"] == hashlib.sha256(dbc.read_bytes()).hexdigest()
    assert side["run"]["seed"] == 7
    assert side["run"]["params"] == {"gain": 2.5, "mode": "fast", "pair": [1.0, "inf"]}
    assert side["versions"]["python-can"] == can.__version__
    assert side["first_timestamp"] == msgs[0].timestamp
    # the sidecar is strict JSON and no temp file is left behind
    json.loads(sidecar_path(path).read_text(), parse_constant=pytest.fail)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.blf", "run.blf.json", "x.dbc"]


def test_direction_clock_and_callers_message_untouched(tmp_path: Path) -> None:
    path = tmp_path / "run.log"
    ticks = iter([10.0, 10.01, 10.02])
    m = can.Message(arbitration_id=0x100, data=b"\x01", is_extended_id=False, timestamp=0.0)
    with RunLog(path, {}, clock=lambda: next(ticks)) as log:
        log(m, tx=True)
        log(m)
        log(m, tx=False)
    assert m.is_rx and m.timestamp == 0.0  # the caller's object is not modified
    got = read_log(path).messages
    assert [g.is_rx for g in got] == [False, True, True]
    assert [g.timestamp for g in got] == pytest.approx([10.0, 10.01, 10.02])


def test_unstamped_frames_get_wall_clock(tmp_path: Path) -> None:
    path = tmp_path / "run.log"
    with RunLog(path, {}) as log:
        log(can.Message(arbitration_id=1, data=b"", is_extended_id=False, timestamp=0.0))
    assert read_log(path).messages[0].timestamp > 1.6e9


def test_threads_share_one_log(tmp_path: Path) -> None:
    path = tmp_path / "run.asc"
    n = 1500

    def worker(base: int, log: RunLog) -> None:
        for i in range(n):
            log(can.Message(arbitration_id=base, data=i.to_bytes(2, "big"), is_extended_id=False))

    with RunLog(path, {}) as log:
        threads = [threading.Thread(target=worker, args=(b, log)) for b in (0x100, 0x200)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    got = read_log(path).messages
    assert len(got) == 2 * n
    for base in (0x100, 0x200):  # every frame present, in each thread's order
        seq = [int.from_bytes(m.data, "big") for m in got if m.arbitration_id == base]
        assert seq == list(range(n))


def test_write_failure_is_reported_on_close(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "run.log"
    log = RunLog(path, {})
    log(can.Message(arbitration_id=1, data=b"\x00", is_extended_id=False))

    def broken(msg: can.Message) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(log._writer, "on_message_received", broken)
    log(can.Message(arbitration_id=2, data=b"\x00", is_extended_id=False))  # must not raise
    assert log.error is not None and "No space" in log.error
    with pytest.raises(LogError, match="No space left"):
        log.close()
    side = read_sidecar(path)
    assert side is not None and side["complete"] is False and "No space" in side["error"]


def test_unwritable_or_unknown_path(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="cannot open"):
        RunLog(tmp_path / "missing" / "run.blf", {})
    with pytest.raises(LogError, match="cannot open"):
        RunLog(tmp_path / "run.xyz", {})
    with pytest.raises(LogError, match="no such log"):
        read_log(tmp_path / "nothing.blf")
    (tmp_path / "run.xyz").write_text("hello\n")
    with pytest.raises(LogError, match="unknown log format"):
        read_log(tmp_path / "run.xyz")


# --------------------------------------------------------------------------- empty logs


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_empty_run_log(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"empty{suffix}"
    RunLog(path, {}).close()
    got = read_log(path)
    assert got.messages == [] and got.complete


def test_zero_byte_files(tmp_path: Path) -> None:
    (tmp_path / "z.log").write_bytes(b"")
    assert read_log(tmp_path / "z.log").messages == []
    (tmp_path / "z.blf").write_bytes(b"")
    with pytest.raises(LogError, match=r"z\.blf: byte offset 0: not a BLF file"):
        read_log(tmp_path / "z.blf")


# --------------------------------------------------------------------------- broken logs


@pytest.mark.parametrize(
    ("suffix", "where"), [(".blf", "byte offset"), (".asc", "line"), (".log", "line")]
)
def test_truncated_log(tmp_path: Path, suffix: str, where: str) -> None:
    msgs = sample_messages(3000)
    full = tmp_path / f"full{suffix}"
    write(full, msgs)
    data = full.read_bytes()
    for frac in (0.3, 0.77):
        cut = tmp_path / f"cut{suffix}"
        # cut inside a line / record, never at a boundary (strict readers need the sidecar)
        n = int(len(data) * frac)
        while suffix != ".blf" and data[n - 1 : n] == b"\n":
            n += 1
        cut.write_bytes(data[:n])
        with pytest.raises(LogError) as err:
            read_log(cut)
        text = str(err.value)
        assert str(cut) in text and where in text, text
        part = read_log(cut, partial=True)
        assert not part.complete and part.problem and where in part.problem
        assert 0 < len(part.messages) < len(msgs)
        # what a partial read keeps is exactly the start of the run
        assert_same(msgs[: len(part.messages)], part.messages, 1e-6, True)


def test_truncated_at_line_boundary_caught_by_sidecar(tmp_path: Path) -> None:
    path = tmp_path / "run.log"
    write(path, sample_messages(100))
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(lines[:60]))
    with pytest.raises(LogError, match=r"run\.log: frame 60: the sidecar records 100 frames"):
        read_log(path)


def test_corrupt_text_line(tmp_path: Path) -> None:
    path = tmp_path / "run.log"
    write(path, sample_messages(100))
    lines = path.read_text().splitlines(keepends=True)
    lines[41] = "(1765000000.041000) can0 1G0#ZZ T\n"
    path.write_text("".join(lines))
    with pytest.raises(LogError, match=r"run\.log: line 42: cannot parse"):
        read_log(path)
    lines[41] = "\x00\xff garbage\n"
    path.write_bytes("".join(lines).encode("latin-1"))
    with pytest.raises(LogError, match=r"run\.log: line 42: not UTF-8 text"):
        read_log(path)


def test_asc_frame_with_missing_bytes(tmp_path: Path) -> None:
    path = tmp_path / "run.asc"
    write(path, [m for m in sample_messages(50) if m.dlc == 8])
    lines = path.read_text().splitlines(keepends=True)
    i = next(i for i, ln in enumerate(lines) if " d 8 " in ln)
    lines[i] = lines[i].rsplit(" ", 3)[0] + "\n"  # drop the last three data bytes
    path.write_text("".join(lines))
    with pytest.raises(LogError, match=rf"line {i + 1}: frame 0x\w+ has DLC 8 but 5 data bytes"):
        read_log(path)


def test_corrupt_blf(tmp_path: Path) -> None:
    path = tmp_path / "run.blf"
    write(path, sample_messages(3000))
    data = bytearray(path.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 16] = b"\x55" * 16
    path.write_bytes(bytes(data))
    with pytest.raises(LogError, match=r"run\.blf: byte offset \d+: corrupt BLF object"):
        read_log(path)
    (tmp_path / "text.blf").write_text("(1.0) can0 100#00\n" * 20)
    with pytest.raises(LogError, match=r"text\.blf: byte offset 0: not a BLF file"):
        read_log(tmp_path / "text.blf")


def test_gzip_cut_short(tmp_path: Path) -> None:
    path = tmp_path / "run.log.gz"
    write(path, sample_messages(2000))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError, match=r"run\.log\.gz: line \d+"):
        read_log(path)
    assert gzip.decompress(data)  # the intact file was fine


def test_corrupt_sidecar(tmp_path: Path) -> None:
    path = tmp_path / "run.log"
    write(path, sample_messages(5))
    sidecar_path(path).write_text('{"complete": true,\n "frames": ')
    with pytest.raises(LogError, match=r"run\.log\.json: line 2 column \d+"):
        read_log(path)


CRASH = """
import os, sys, can
from hilbridge.logs import RunLog
log = RunLog(sys.argv[1], {"crash": True}, flush_interval=0.0)
for i in range(int(sys.argv[2])):
    log(can.Message(arbitration_id=0x100 + i % 4, data=i.to_bytes(4, "big"),
                    is_extended_id=False, timestamp=1000.0 + i * 0.001))
os._exit(3)  # killed: no close()
"""


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_crashed_run_leaves_a_readable_partial_log(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"crash{suffix}"
    n = 2000
    proc = subprocess.run([sys.executable, "-c", CRASH, str(path), str(n)], timeout=60)
    assert proc.returncode == 3
    side = read_sidecar(path)
    assert side is not None and side["complete"] is False
    got = read_log(path)
    assert not got.complete and got.problem
    # text formats lose nothing flushed; BLF loses at most its last container (16 KiB)
    assert len(got.messages) >= (n if suffix != ".blf" else n - 16 * 1024 // 48)
    assert [int.from_bytes(m.data, "big") for m in got.messages] == list(range(len(got.messages)))


# --------------------------------------------------------------------------- python-can tools


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_python_can_tools_accept_our_logs(tmp_path: Path, suffix: str) -> None:
    msgs = [m for m in sample_messages(200)]
    path = tmp_path / f"run{suffix}"
    write(path, msgs)
    out = tmp_path / f"converted{'.asc' if suffix != '.asc' else '.log'}"
    conv = subprocess.run(
        [sys.executable, "-m", "can.logconvert", str(path), str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert conv.returncode == 0, conv.stderr
    assert_same(msgs, read_log(out).messages, 1e-6, True)
    play = subprocess.run(
        [
            sys.executable,
            "-m",
            "can.player",
            "-i",
            "virtual",
            "-c",
            "hilbridge-test",
            "--ignore-timestamps",
            "-g",
            "0",
            str(path),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert play.returncode == 0, play.stderr
    assert "Traceback" not in play.stderr


def test_a_frame_the_writer_refuses_is_counted(tmp_path: Path) -> None:
    path = tmp_path / "run.log"
    with RunLog(path, {}) as log:
        log(can.Message(arbitration_id=1, data=b"\x01", is_extended_id=False, timestamp=1.0))
        bad = can.Message(arbitration_id=2, data=b"\x02", is_extended_id=False, timestamp=1.1)
        bad.data = None  # type: ignore[assignment] - a broken object from a buggy caller
        log(bad)
        log(can.Message(arbitration_id=3, data=b"\x03", is_extended_id=False, timestamp=1.2))
    assert log.unlogged == 1 and log.error is None
    side = read_sidecar(path)
    assert side is not None and side["unlogged"] == 1 and side["frames"] == 2
    assert [m.arbitration_id for m in read_log(path).messages] == [1, 3]


def test_sidecar_has_the_logs_permissions(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        path = small_log(tmp_path / "run.log")
    finally:
        os.umask(old)
    mode = stat.S_IMODE(path.stat().st_mode)
    assert mode == 0o644
    assert stat.S_IMODE(sidecar_path(path).stat().st_mode) == mode


def test_a_boolean_frame_count_is_not_a_count(tmp_path: Path) -> None:
    path = small_log(tmp_path / "run.log", n=1)
    edit_sidecar(path, frames=False)  # False == 0 != 1, but a bool is not a frame count
    contents = read_log(path)
    assert contents.complete and len(contents.messages) == 1


def test_a_text_log_cut_mid_line_says_truncated(tmp_path: Path) -> None:
    path = small_log(tmp_path / "run.log", n=20)
    text = path.read_bytes()
    cut = text.rfind(b"(", 0, len(text) // 2) + 5  # inside a timestamp
    (tmp_path / "cut.log").write_bytes(text[:cut])
    with pytest.raises(ValueError, match=r"cut\.log: line \d+: .*truncated"):
        read_log(tmp_path / "cut.log")


# --------------------------------------------------------------------------- sidecar vs log


@pytest.mark.parametrize("suffix", [f for f, _, _ in FORMATS] + [".mf4"])
def test_frame_digest_survives_every_format(tmp_path: Path, suffix: str) -> None:
    """What the sidecar hashes (ID, extended flag, payload) is what every format keeps."""
    if suffix == ".mf4":
        pytest.importorskip("asammdf")  # the dev extra installs it; without it: other formats
    msgs = [m for m in sample_messages() if suffix != ".mf4" or m.dlc > 0]
    path = tmp_path / f"run{suffix}"
    write(path, msgs)
    got = read_log(path)
    side = got.sidecar
    assert side is not None and side["frames_sha256"] == FrameDigest.of(msgs).hexdigest
    assert side["head_sha256"] == FrameDigest.of(msgs[:DIGEST_HEAD_FRAMES]).hexdigest
    assert check_sidecar(got, side).refused is None


def test_another_runs_sidecar_is_refused_with_the_reason(tmp_path: Path) -> None:
    a, b = tmp_path / "a.blf", tmp_path / "b.blf"
    msgs = sample_messages()
    write(a, msgs)
    # the same IDs and counts, other payloads: only the digest tells them apart
    write(b, [_zeroed(m) for m in msgs])
    log_a = read_log(a)
    assert check_sidecar(log_a, read_sidecar(a)).refused is None
    reason = check_sidecar(log_a, read_sidecar(b)).refused
    assert reason is not None and "SHA-256 differs" in reason and "another run" in reason
    # another frame count or another ID mix is named as such
    c = tmp_path / "c.blf"
    write(c, msgs[:-1])
    assert "records 299 frames, the log holds 300" in str(
        check_sidecar(log_a, read_sidecar(c)).refused
    )
    d = tmp_path / "d.blf"
    write(d, [*msgs[:-1], _zeroed(msgs[-1], arbitration_id=0x7FF)])
    assert "frames of ID" in str(check_sidecar(log_a, read_sidecar(d)).refused)


def test_another_run_with_another_frame_count_is_named_another_run(tmp_path: Path) -> None:
    """Two runs can record a frame or two more or less at their ends (a lockstep demo under
    load: 2323 against 2325): frames that part early still say "another run", not a count."""
    a, b = tmp_path / "a.blf", tmp_path / "b.blf"
    msgs = sample_messages()
    write(a, msgs)
    write(b, [_zeroed(m) for m in msgs[:-2]])
    reason = check_sidecar(read_log(a), read_sidecar(b)).refused
    assert reason is not None and "SHA-256 differs" in reason and "another run" in reason


def test_sidecar_of_another_schema_is_refused(tmp_path: Path) -> None:
    path = small_log(tmp_path / "run.blf")
    edit_sidecar(path, schema="hilbridge-runlog/99")
    reason = check_sidecar(read_log(path), read_sidecar(path)).refused
    assert (
        reason == "its schema is 'hilbridge-runlog/99', this hilbridge reads 'hilbridge-runlog/1'"
    )


def test_sidecar_without_digest_is_checked_on_its_counts(tmp_path: Path) -> None:
    """Sidecars written before the digest existed: frames, IDs and time span checked."""
    a, b = tmp_path / "a.blf", tmp_path / "b.blf"
    msgs = sample_messages()
    write(a, msgs)
    write(b, [_zeroed(m) for m in msgs])
    edit_sidecar(b, frames_sha256=None, head_sha256=None)
    log_a = read_log(a)
    assert check_sidecar(log_a, read_sidecar(b)).refused is None  # same frames, same time span
    old_a = read_sidecar(a)
    assert old_a is not None
    old_a.update(frames_sha256=None, last_timestamp=old_a["last_timestamp"] + 0.5)
    reason = check_sidecar(log_a, old_a).refused
    assert reason is not None and "without frame digest" in reason
    edit_sidecar(b, ids={"0x100": 1})
    assert "frames of ID" in str(check_sidecar(log_a, read_sidecar(b)).refused)


def test_a_cut_log_is_checked_on_its_first_frames(tmp_path: Path) -> None:
    msgs = sample_messages(3000)
    full, other = tmp_path / "full.blf", tmp_path / "other.blf"
    write(full, msgs)
    write(other, [_zeroed(m) for m in msgs])
    cut = tmp_path / "cut.blf"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    part = read_log(cut, partial=True)
    assert not part.complete and len(part.messages) > DIGEST_HEAD_FRAMES
    assert check_sidecar(part, read_sidecar(full)).refused is None
    reason = check_sidecar(part, read_sidecar(other)).refused
    assert reason is not None and f"first {DIGEST_HEAD_FRAMES} frames" in reason


def _zeroed(msg: can.Message, **changes: object) -> can.Message:
    """``msg`` with an all-0xA5 payload of the same length (and ``changes``)."""
    fields = {
        "timestamp": msg.timestamp,
        "arbitration_id": msg.arbitration_id,
        "is_extended_id": msg.is_extended_id,
        "data": bytes([0xA5] * len(msg.data)),
        "dlc": msg.dlc,
        "is_rx": msg.is_rx,
        "channel": msg.channel,
    }
    fields.update(changes)
    return can.Message(**fields)  # type: ignore[arg-type]


def test_frames_changed_after_the_recording_warn(tmp_path: Path) -> None:
    """The same run with a frame edited later: not another run, but said."""
    path = tmp_path / "run.blf"
    msgs = sample_messages(1000)
    write(path, msgs)
    edited = list(read_log(path).messages)
    edited[901] = _zeroed(edited[901])  # frame 901: 8 data bytes
    assert bytes(edited[901].data) != bytes(msgs[901].data)
    contents = dataclasses.replace(read_log(path), messages=edited)
    check = check_sidecar(contents, read_sidecar(path))
    assert check.refused is None
    assert check.warning is not None and "edited or corrupted" in check.warning
    # the same edit within the first frames: that is where other runs differ: refused
    edited = list(read_log(path).messages)
    edited[11] = _zeroed(edited[11])
    contents = dataclasses.replace(read_log(path), messages=edited)
    assert "another run" in str(check_sidecar(contents, read_sidecar(path)).refused)


# --------------------------------------------------------------------------- what errors say


def test_partial_is_said_to_help_only_when_frames_came_before_the_break(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 13: --partial was suggested for an empty file, random bytes, a missing asammdf
    and a corrupt sidecar, where it keeps nothing."""
    full = tmp_path / "full.blf"
    write(full, sample_messages(3000))
    cut = tmp_path / "cut.blf"
    cut.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
    empty = tmp_path / "empty.blf"
    empty.write_bytes(b"")
    noise = tmp_path / "noise.blf"
    noise.write_bytes(bytes((k * 97 + 13) % 256 for k in range(4096)))
    bad_side = tmp_path / "bad.blf"
    write(bad_side, sample_messages(10))
    sidecar_path(bad_side).write_text('{"schema": 1, garbage')
    helps = {}
    for path in (cut, empty, noise, bad_side):
        with pytest.raises(LogError) as err:
            read_log(path)
        helps[path.name] = err.value.partial_helps
    assert helps == {"cut.blf": True, "empty.blf": False, "noise.blf": False, "bad.blf": False}
    assert read_log(cut, partial=True).messages  # where it is said to help, it does

    pytest.importorskip("asammdf")  # the dev extra installs it: a real .mf4 to read
    import can.io.mf4

    mf4 = tmp_path / "run.mf4"
    write(mf4, [m for m in sample_messages(20) if m.dlc > 0])
    monkeypatch.setattr(can.io.mf4, "asammdf", None)  # as on a machine without it
    with pytest.raises(LogError, match="asammdf") as err:
        read_log(mf4)
    assert err.value.partial_helps is False


def test_a_directory_is_not_called_missing(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="is a directory, not a log file"):
        read_log(tmp_path)
    with pytest.raises(LogError, match="no such log file"):
        read_log(tmp_path / "missing.blf")


def test_an_older_sidecar_is_upgraded_as_it_is_read() -> None:
    # recorded by hilbridge 302f049: run.config has robot.sensor_rate_hz, safety.sensor_period
    raw = json.loads(sidecar_path(OLD_LOG).read_text())
    side = read_sidecar(OLD_LOG)
    assert side is not None and side["schema"] == raw["schema"] == SIDECAR_SCHEMA
    assert side[UPGRADE_NOTES] == [
        "config.controller.trajectory.on_stop = 'catch_up' added: recorded before the "
        "setting existed, and that is what the run did",
        "config.robot.sensor_rate_hz = 100.0 dropped: no longer a setting, "
        "controller.rate_hz = 100 gives the same",
        "config.safety.sensor_period = 0.01 dropped: no longer a setting, "
        "1 / controller.rate_hz = 0.01 gives the same",
    ]
    assert UPGRADE_NOTES not in raw
    config = side["run"]["config"]
    del raw["run"]["config"]["robot"]["sensor_rate_hz"]
    del raw["run"]["config"]["safety"]["sensor_period"]
    raw["run"]["config"]["controller"]["trajectory"]["on_stop"] = "catch_up"
    assert config == raw["run"]["config"]  # all else as recorded
    assert {k: v for k, v in side.items() if k != UPGRADE_NOTES} == raw
    loaded = from_mapping(Config, config, "config")
    assert loaded.controller.rate_hz == 100.0 and loaded.timing.mode == "realtime"
    contents = read_log(OLD_LOG)
    assert contents.complete and contents.sidecar == side
    assert check_sidecar(contents, side).refused is None


def test_a_current_sidecar_is_read_as_written(tmp_path: Path) -> None:
    path = tmp_path / "a.blf"
    with RunLog(path, {"command": "test", "config": Config()}):
        pass
    side = read_sidecar(path)
    assert side is not None and side["run"]["config"]["safety"]["stale_periods"] == 3
    assert side == json.loads(sidecar_path(path).read_text())
