"""The controller deployed on an emulated arm64 board, under systemd (issue 17).

``hil/with-arm64`` boots Debian 12 arm64 (its own kernel, systemd as PID 1) under QEMU's
software emulation. The host builds the hilbridge wheel, downloads its aarch64 dependencies
(cached: the board has no network) and stages them with ``hil/`` and ``docs/deploy.md`` as
the guide copies them to a board; tests/arm64/on_board.py then runs the guide step by step
inside, exercises the units and records systemd's view and a ``candump -L`` of vcan0. The
tests here decode that log with the DBC and check what the issue asks for, reading the
drives' state from the robot's side (its DriveStatus frames).

    python -m pytest -m arm64_smoke tests/arm64   # boot, install, one controller start
    python -m pytest -m arm64 tests/arm64         # everything (see docs/deploy.md)

Timings are printed (emulated: absolute times mean little), never asserted.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
WITH_ARM64 = ROOT / "hil" / "with-arm64"
DBC = ROOT / "dbc" / "hilbridge.dbc"
CONTROLLER_UNIT = "hilbridge-controller@vcan0.service"
WHEEL = "hilbridge-0.1.0-py3-none-any.whl"  # the name docs/deploy.md installs
# the board: Debian 12's Python 3.11 on aarch64 (glibc 2.36)
PLATFORM = [
    "--only-binary=:all:",
    "--implementation",
    "cp",
    "--python-version",
    "3.11",
    "--platform",
    "manylinux2014_aarch64",
    "--platform",
    "manylinux_2_28_aarch64",
]
BOARD_TIMEOUT = {"smoke": 3000.0, "full": 5400.0}  # s, boot and everything in the VM (CI: 90 min)
BUILD_TIMEOUT = 7200.0  # s, more for an image build on an empty cache


def cache_dir() -> Path:
    return Path(
        os.environ.get("HIL_ARM64_CACHE")
        or Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "hilbridge-arm64"
    )


def build_wheel(out: Path) -> Path:
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--wheel-dir", str(out), str(ROOT)],
        check=True,
        capture_output=True,
        timeout=600,
    )
    wheel = out / WHEEL
    assert wheel.is_file(), f"pip wheel did not write {wheel}: {sorted(os.listdir(out))}"
    return wheel


def requirements(wheel: Path) -> list[str]:
    with zipfile.ZipFile(wheel) as z:
        meta = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        text = z.read(meta).decode()
    return [
        line.split(":", 1)[1].strip()
        for line in text.splitlines()
        if line.startswith("Requires-Dist:") and "extra ==" not in line
    ]


def wheelhouse(wheel: Path) -> Path:
    """The aarch64 wheels of ``wheel``'s dependencies, cached by its requirements."""
    reqs = requirements(wheel)
    key = hashlib.sha256(("\n".join(sorted(reqs)) + " ".join(PLATFORM)).encode()).hexdigest()
    house = cache_dir() / f"wheelhouse-{key[:16]}"
    if (house / ".complete").is_file():
        return house
    tmp = house.with_name(house.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    # the guide's command (docs/deploy.md, section 3), for the board's platform
    subprocess.run(
        [sys.executable, "-m", "pip", "download", "--dest", str(tmp), *PLATFORM, str(wheel)],
        check=True,
        capture_output=True,
        timeout=1800,
    )
    (tmp / wheel.name).unlink(missing_ok=True)  # hilbridge itself comes from the stage
    (tmp / ".complete").write_text("\n".join(reqs) + "\n")
    shutil.rmtree(house, ignore_errors=True)
    os.replace(tmp, house)
    return house


@dataclass
class Board:
    part: str
    stage: Path
    returncode: int
    seconds: float
    res: dict[str, Any]
    output: str

    def fail_message(self) -> str:
        return (
            f"the board run ({self.part}) failed (exit {self.returncode}): "
            f"{self.res.get('error', 'no results')}\n--- output (tail) ---\n"
            + self.output[-6000:]
            + "\n--- journal (tail) ---\n"
            + str(self.res.get("journal_tail", ""))[-4000:]
        )


def run_board(part: str, stage: Path) -> Board:
    """Boot the board and run on_board.py ``part`` in it; results and the bus log in ``stage``."""
    wheel = build_wheel(stage)
    shutil.copytree(wheelhouse(wheel), stage / "wheelhouse")
    shutil.copytree(ROOT / "hil", stage / "hil")
    (stage / "docs").mkdir()
    shutil.copy2(ROOT / "docs" / "deploy.md", stage / "docs" / "deploy.md")
    shutil.copy2(Path(__file__).with_name("on_board.py"), stage / "on_board.py")
    out = stage / "board-output.txt"
    t0 = time.monotonic()
    argv = [
        str(WITH_ARM64),
        "-v",
        "--timeout",
        str(BOARD_TIMEOUT[part]),
        "python3",
        "on_board.py",
        "--part",
        part,
        "--out",
        "results.json",
        "--ids",
        ",".join(hex(i) for i in (*DRIVE_STATUS_IDS, HEARTBEAT_CONTROLLER_ID)),
    ]
    with out.open("wb") as f:
        try:
            returncode = subprocess.run(
                argv,
                cwd=stage,
                stdin=subprocess.DEVNULL,
                stdout=f,
                stderr=subprocess.STDOUT,
                timeout=BOARD_TIMEOUT[part] + BUILD_TIMEOUT,
                check=False,
            ).returncode
        except subprocess.TimeoutExpired:
            # hil/with-arm64 enforces --timeout itself; this is the build hanging
            limit = BOARD_TIMEOUT[part] + BUILD_TIMEOUT
            f.write(f"\n(hil/with-arm64 killed by the test after {limit:.0f} s)\n".encode())
            returncode = 124
    seconds = time.monotonic() - t0
    res: dict[str, Any] = {}
    if (stage / "results.json").is_file():
        res = json.loads((stage / "results.json").read_text())
    return Board(part, stage, returncode, seconds, res, out.read_text(errors="replace"))


# --------------------------------------------------------------------------- the bus log


@dataclass(frozen=True)
class Frame:
    t: float
    can_id: int
    signals: dict[str, Any]


def bus_log(path: Path) -> list[Frame]:
    """The ``candump -L`` log, decoded with the DBC (no E2E checks: restarts reset counters)."""
    import can
    import cantools

    db = cantools.database.load_file(str(DBC))
    ids = {m.frame_id for m in db.messages}
    frames = []
    for msg in can.LogReader(str(path)):
        if msg.arbitration_id in ids:
            sig = db.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
            frames.append(Frame(msg.timestamp, msg.arbitration_id, dict(sig)))
    return frames


def _ids(*names: str) -> tuple[int, ...]:
    import cantools

    db = cantools.database.load_file(str(DBC))
    return tuple(db.get_message_by_name(n).frame_id for n in names)


WHEELS = ("FL", "FR", "RL", "RR")
WHEEL_CMD_IDS = _ids(*(f"WheelCmd_{w}" for w in WHEELS))
DRIVE_STATUS_IDS = _ids(*(f"DriveStatus_{w}" for w in WHEELS))
HEARTBEAT_CONTROLLER_ID = _ids("Heartbeat_Controller")[0]


def drives_stopped_at(frames: list[Frame], after: float) -> float | None:
    """First time after ``after`` at which the last status of all four drives says speed 0."""
    last: dict[int, float] = {}
    for f in frames:
        if f.t <= after or f.can_id not in DRIVE_STATUS_IDS:
            continue
        last[f.can_id] = f.signals["Speed"]
        if len(last) == 4 and all(abs(v) < 1e-3 for v in last.values()):
            return f.t
    return None


def first_motion_command(frames: list[Frame], after: float) -> float | None:
    """First wheel command after ``after`` that asks for a non-zero speed."""
    for f in frames:
        if f.t > after and f.can_id in WHEEL_CMD_IDS and abs(f.signals["Speed"]) >= 1e-3:
            return f.t
    return None


def mono_to_real(board: Board, usec: str) -> float:
    """A systemd ...TimestampMonotonic (µs) on the board's wall clock (candump's)."""
    return int(usec) / 1e6 + float(board.res["mono_offset"])


# --------------------------------------------------------------------------- fixtures


def _board(part: str) -> Board:
    # not under pytest's basetemp: other pytest runs on the machine rotate those away, and
    # a board run takes many minutes; kept afterwards for inspection (results, bus log)
    stage = Path(tempfile.mkdtemp(prefix=f"hilbridge-arm64-{part}-"))
    board = run_board(part, stage)
    print(f"\narm64 board ({part}): {board.seconds:.0f} s in all; stage {board.stage}")
    for line in board.output.splitlines():
        if line.startswith("hil/with-arm64:"):
            print(line)
    for step in board.res.get("steps", []):
        print(f"  guide step {step['name']}: {step['s']:.1f} s")
    return board


@pytest.fixture(scope="module")
def smoke_board() -> Board:
    return _board("smoke")


@pytest.fixture(scope="module")
def board() -> Board:
    return _board("full")


@pytest.fixture(scope="module")
def frames(board: Board) -> list[Frame]:
    assert board.res.get("ok"), board.fail_message()
    return bus_log(board.stage / "candump.log")


def _check_ready(board: Board) -> None:
    assert board.res.get("ok"), board.fail_message()
    res = board.res
    assert res["uname"]["machine"] == "aarch64"
    assert res["pid1"] == "systemd"
    assert res["cpus"] == 4
    steps = [s["name"] for s in res["steps"]]
    assert steps[:7] == [
        "offline-pip",
        "install",
        "can-up",
        "config",
        "bench-config",
        "units",
        "bench-rig",
    ]
    ctl = res["ready"]["controller"]
    # `systemctl enable --now` of a Type=notify unit returns once READY=1 arrived
    assert ctl["Type"] == "notify"
    assert (ctl["ActiveState"], ctl["SubState"], ctl["Result"]) == ("active", "running", "success")
    assert ctl["NRestarts"] == "0"
    assert ctl["WatchdogUSec"] == "2s"
    started = int(ctl["ExecMainStartTimestampMonotonic"])
    ready = int(ctl["ActiveEnterTimestampMonotonic"])
    assert ready > started > 0
    assert res["ready"]["robot"]["SubState"] == "running"
    facts = res["ready"]["facts"]
    # the hardened unit: a dynamic user, no capability, a seccomp filter
    assert facts["uid"] != 0 and int(facts["cap_eff"], 16) == 0 and facts["seccomp"] == 2
    rss_mib = res["ready"]["facts_tracking"]["rss_kb"] / 1024
    print(
        f"Type=notify READY {(ready - started) / 1e6:.1f} s after the controller's exec "
        f"(emulated arm64); RSS while tracking {rss_mib:.1f} MiB; systemd watchdog restarts "
        f"before the drives moved: {res['ready'].get('restarts_before_tracking')}"
    )


# --------------------------------------------------------------------------- smoke


@pytest.mark.arm64_smoke
def test_smoke_install_and_start_under_systemd(smoke_board: Board) -> None:
    """Boot, the guide's install, one controller start under systemd (READY, drives moving)."""
    _check_ready(smoke_board)
    frames = bus_log(smoke_board.stage / "candump.log")
    t0 = float(smoke_board.res["t_start"])
    assert first_motion_command(frames, t0) is not None
    moving = [f for f in frames if f.can_id in DRIVE_STATUS_IDS and abs(f.signals["Speed"]) > 0.3]
    assert {f.can_id for f in moving} == set(DRIVE_STATUS_IDS)


# --------------------------------------------------------------------------- the full set


@pytest.mark.arm64
def test_guide_install_and_type_notify_ready(board: Board) -> None:
    _check_ready(board)


@pytest.mark.arm64
def test_restart_always_after_sigkill_with_drives_at_zero_in_between(
    board: Board, frames: list[Frame]
) -> None:
    kill = board.res["sigkill"]
    t_kill = float(kill["t"])
    after = kill["after"]
    assert int(after["MainPID"]) != kill["pid"]
    assert int(after["NRestarts"]) >= 1
    t_exec = mono_to_real(board, after["ExecMainStartTimestampMonotonic"])
    t_ready = mono_to_real(board, after["ActiveEnterTimestampMonotonic"])
    assert t_kill < t_exec < t_ready
    t_zero = drives_stopped_at(frames, t_kill)
    # the new process's first motion command: a frame the killed one had queued can reach the
    # bus a fraction of a millisecond after the kill (seen: 0.17 ms), so look after the exec
    t_resume = first_motion_command(frames, t_exec)
    # and the killed process commanded nothing after its death but what it had queued
    late = [f.t for f in frames if t_kill + 0.05 < f.t < t_exec and f.can_id in WHEEL_CMD_IDS]
    assert not late, f"wheel commands {[round(t - t_kill, 3) for t in late]} s after the SIGKILL"
    assert t_zero is not None, "the drives never reported zero speed after the SIGKILL"
    assert t_resume is not None, "the restarted controller never commanded motion"
    assert t_zero < t_resume
    # in between, every drive status says zero: nothing moved without a controller
    between = [
        f.signals["Speed"]
        for f in frames
        if t_zero <= f.t < t_resume and f.can_id in DRIVE_STATUS_IDS
    ]
    assert between and all(abs(v) < 1e-3 for v in between)
    print(
        f"SIGKILL: drives at zero {t_zero - t_kill:.2f} s after it (robot's DriveStatus); "
        f"new process exec'd {t_exec - t_kill:.1f} s, READY {t_ready - t_kill:.1f} s, "
        f"motion commanded again {t_resume - t_kill:.1f} s after it; at zero for "
        f"{t_resume - t_zero:.1f} s in between ({len(between)} status frames, all zero)"
    )


@pytest.mark.arm64
def test_watchdog_restarts_a_stopped_controller(board: Board, frames: list[Frame]) -> None:
    stop = board.res["sigstop"]
    t_stop = float(stop["t"])
    after = stop["after"]
    assert int(after["MainPID"]) != stop["pid"]
    watchdog = [
        e
        for e in board.res["journal"]
        if e["t"] >= t_stop - 1 and "controller" in e["unit"] and "Watchdog timeout" in e["msg"]
    ]
    assert watchdog, "systemd logged no watchdog timeout for the stopped controller"
    t_wd = watchdog[0]["t"]
    t_exec = mono_to_real(board, after["ExecMainStartTimestampMonotonic"])
    t_ready = mono_to_real(board, after["ActiveEnterTimestampMonotonic"])
    assert t_stop < t_wd < t_exec < t_ready
    t_zero = drives_stopped_at(frames, t_stop)
    assert t_zero is not None and t_zero < t_exec
    print(
        f"SIGSTOP: watchdog timeout logged {t_wd - t_stop:.2f} s after it (WatchdogSec=2s); "
        f"new process exec'd {t_exec - t_stop:.1f} s, READY {t_ready - t_stop:.1f} s after it; "
        f"drives at zero {t_zero - t_stop:.2f} s after it; journal: {watchdog[0]['msg']!r}"
    )


@pytest.mark.arm64
def test_systemctl_stop_brakes_the_drives_before_exit(board: Board, frames: list[Frame]) -> None:
    stop = board.res["stop"]
    t_req = float(stop["t"])
    after = stop["after"]
    assert after["Result"] == "success", after  # SIGINT handled: not killed after a timeout
    assert after["ActiveState"] == "inactive"
    t_exit = mono_to_real(board, after["ExecMainExitTimestampMonotonic"])
    assert t_req < t_exit
    last: dict[int, Frame] = {}
    for f in frames:
        if f.can_id in WHEEL_CMD_IDS and f.t <= t_exit:
            last[f.can_id] = f
    assert set(last) == set(WHEEL_CMD_IDS)
    for f in last.values():
        # the controller's last word to each drive, sent after the stop request: brake, zero
        assert t_req <= f.t <= t_exit
        assert f.signals["Brake"] == 1 and f.signals["Speed"] == 0, f
    t_brake = min(f.t for f in last.values())
    print(
        f"systemctl stop: brake commands to all four drives {t_brake - t_req:.2f} s after the "
        f"request, process exit {t_exit - t_req:.2f} s after it "
        f"(ExecMainCode {after['ExecMainCode']}, status {after['ExecMainStatus']})"
    )


@pytest.mark.arm64
def test_realtime_drop_in_takes_effect(board: Board) -> None:
    rt = board.res["realtime"]
    facts = rt["facts"]
    assert rt["show"]["SubState"] == "running"
    assert (facts["policy"], facts["priority"]) == ("SCHED_FIFO", 40), facts
    assert facts["reset_on_fork"], facts  # CPUSchedulingResetOnFork=yes: children run normal
    assert facts["affinity"] == [3]
    assert facts["locked_kb"] > 0  # [timing] mlock = true with the drop-in's LimitMEMLOCK
    assert facts["uid"] != 0 and int(facts["cap_eff"], 16) == 0 and facts["seccomp"] == 2
    print(
        f"real-time drop-in: {facts['chrt']!r}; affinity {facts['affinity']}; "
        f"locked {facts['locked_kb'] / 1024:.1f} MiB of RSS {facts['rss_kb'] / 1024:.1f} MiB"
    )


@pytest.mark.arm64
def test_exposure_of_the_running_unit_on_the_board(board: Board) -> None:
    """systemd-analyze security on the board itself (not --offline), the unit running."""
    assert board.res.get("ok"), board.fail_message()
    table = board.res["security"]
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+) (\w+)", table)
    assert m, f"no exposure figure in systemd-analyze's output on the board:\n{table}"
    assert float(m.group(1)) <= 2.0, table
    print(f"systemd-analyze security {CONTROLLER_UNIT} on the board: {m.group(1)} {m.group(2)}")


@pytest.mark.arm64
def test_bench_on_the_board(board: Board) -> None:
    assert board.res.get("ok"), board.fail_message()
    b = board.res["bench"]
    assert b["machine"] == "aarch64"
    assert b["samples"] > 0 and b["ratio_p50"] > 0
    print(
        f"hilbridge bench on emulated arm64: ratio_p50 {b['ratio_p50']:.2f} (tick p50 "
        f"{b['tick_p50_us']:.0f} µs / floor p50 {b['floor_p50_us']:.0f} µs), tick p99 / "
        f"floor p99 {b['tick_p99_us'] / b['floor_p99_us']:.2f}; start-up {b['startup_s']:.1f} s "
        f"(import {b['import_s']:.1f} s), RSS {b['rss_mb']:.1f} MB; crc {b['crc_backend']}"
    )


@pytest.mark.arm64
def test_realtime_run_at_20_hz_on_the_board(board: Board) -> None:
    assert board.res.get("ok"), board.fail_message()
    c = board.res["rt_run"]["controller"]
    r = board.res["rt_run"]["robot"]
    period_ms = 50.0
    assert r["rejected"] == 0 and c["rejected"] == 0
    assert any(tr["to"] == "TRACKING" for tr in c["transitions"])
    n = r["periods"]
    print(
        f"20 Hz real-time run on emulated arm64 ({n} periods): controller tick p50 "
        f"{c['latency_p50_ms']:.1f} ms p99 {c['latency_p99_ms']:.1f} ms = "
        f"{c['latency_p50_ms'] / period_ms:.2f} / {c['latency_p99_ms'] / period_ms:.2f} of the "
        f"period, overruns {c['overruns']}/{c['ticks']}; sensor lateness p50 "
        f"{r.get('deadline_p50_ms', float('nan')):.2f} ms p99 "
        f"{r.get('deadline_p99_ms', float('nan')):.2f} ms, missed {r['sensor_missed']}/{n}"
    )


@pytest.mark.arm64
def test_demo_at_20_hz_real_time_against_lockstep_on_the_board(board: Board) -> None:
    """``hilbridge demo`` at 20 Hz on the board, real time and lockstep: the ratio of one run."""
    assert board.res.get("ok"), board.fail_message()
    d = board.res["demo_20hz"]
    assert "error" not in d, d["error"]
    rt, ls = d["realtime"], d["lockstep"]
    for run in (rt, ls):
        assert run["safe_stops"] == 0 and run["rejected"] == 0, run
        assert run["controller_state"] == "TRACKING", run
        assert math.isfinite(run["rms_ss"]) and run["rms_ss"] > 0, run
    assert (rt["mode"], ls["mode"]) == ("realtime", "lockstep")
    ratio = rt["rms_ss"] / ls["rms_ss"]
    assert ratio == pytest.approx(d["rms_ss_ratio"])
    print(
        f"hilbridge demo at 20 Hz on emulated arm64 ({d['duration']:g} s, vcan0): rms_ss real "
        f"time {rt['rms_ss'] * 1e3:.2f} mm / lockstep {ls['rms_ss'] * 1e3:.2f} mm = {ratio:.3f}; "
        f"real time: tick p50 {rt['latency_p50_ms']:.1f} ms p99 {rt['latency_p99_ms']:.1f} ms, "
        f"overruns {rt['overruns']}, watchdog trips {rt['watchdog_trips']}, lost frames "
        f"{rt['lost_frames']}; process outside the run (start-up, set-up, exit) "
        f"{rt['outside_run_s']:.1f} s real time / {ls['outside_run_s']:.1f} s lockstep; peak RSS "
        f"{rt['maxrss_kb'] / 1024:.1f} / {ls['maxrss_kb'] / 1024:.1f} MiB"
    )
