"""``hilbridge rerun``: bit-exact re-runs of lockstep logs recorded by the real nodes.

Needs the nodes and ``demo`` through the ``demo_logs`` fixture.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from logs_fixtures import DEMO_TICKS, OLD_LOG

from hilbridge.cli import main as cli
from hilbridge.codec import Codec, default_dbc_path
from hilbridge.logs import RunLog, read_log, sidecar_path
from hilbridge.rerun import controller_view, rerun, setup_from_sidecar


def run_json(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict]:
    rc = cli(["rerun", *argv, "--json"])
    out = capsys.readouterr().out
    return rc, (json.loads(out) if out.strip() else {})


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log"])
def test_lockstep_log_reruns_bit_exact(
    demo_logs: Callable[[str], Path], capsys: pytest.CaptureFixture[str], suffix: str
) -> None:
    rc, out = run_json(capsys, str(demo_logs(suffix)))
    assert rc == 0, out
    assert out["mode"] == "exact" and out["lockstep"] is True
    assert out["mismatches"] == 0 and out["first_mismatch"] is None
    # one tick per position frame, plus the brake the controller sends on exit if logged
    assert out["positions"] == DEMO_TICKS and out["timer_ticks"] == 0
    assert out["ticks"] == DEMO_TICKS + out["exit_brake"]
    assert out["commands"] == 4 * out["ticks"]
    assert out["ticks_per_s"] > 0


def test_a_changed_command_is_found_and_described(
    demo_logs: Callable[[str], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = demo_logs(".log")
    path = tmp_path / "edited.log"
    shutil.copy(src, path)
    shutil.copy(src.with_name(src.name + ".json"), path.with_name(path.name + ".json"))
    lines = path.read_text().splitlines(keepends=True)
    # the 100th WheelCmd_FR frame (ID 0x102): flip one bit of its speed
    hits = [i for i, ln in enumerate(lines) if ") " in ln and " 102#" in ln]
    i = hits[99]
    head, payload = lines[i].rsplit("#", 1)
    data, direction = payload.split()
    raw = bytearray(bytes.fromhex(data))
    raw[2] ^= 0x01
    lines[i] = f"{head}#{raw.hex().upper()} {direction}\n"
    path.write_text("".join(lines))
    rc, out = run_json(capsys, str(path))
    assert rc == 1
    assert out["mismatches"] == 1
    first = out["first_mismatch"]
    assert first["tick"] == 99 and first["id"] == "0x102" and first["name"] == "WheelCmd_FR"
    assert first["t"] == pytest.approx(0.99)
    assert first["expected"].replace(" ", "") == raw.hex().upper()
    assert first["got"].replace(" ", "") == data
    assert first["expected_signals"] == {
        "rejected": "crc",
        "detail": first["expected_signals"]["detail"],
    }
    assert set(first["got_signals"]) == {"speed", "angle", "enable", "brake", "counter"}
    # the text form names the tick and both payloads
    assert cli(["rerun", str(path)]) == 1
    text = capsys.readouterr().out
    assert "first mismatch: tick 99" in text and data[:4] in text.replace(" ", "")


@pytest.mark.parametrize(
    ("argv", "controller"),
    [(["--controller", "dfl"], "dfl"), (["--set", "controller.smc.k1=4.0"], "smc")],
)
def test_other_controller_or_gains_is_open_loop(
    demo_logs: Callable[[str], Path],
    capsys: pytest.CaptureFixture[str],
    argv: list[str],
    controller: str,
) -> None:
    rc, out = run_json(capsys, str(demo_logs(".blf")), *argv)
    assert rc == 0
    assert out["mode"] == "open_loop" and out["controller"] == controller
    assert out["positions"] == DEMO_TICKS
    speeds = [out["rms"][w]["speed"] for w in ("FL", "FR", "RL", "RR")]
    angles = [out["rms"][w]["angle"] for w in ("FL", "FR", "RL", "RR")]
    assert all(0.0 < v < 10.0 for v in speeds), speeds
    assert all(0.0 <= v < 3.2 for v in angles), angles


def test_same_controller_named_explicitly_is_still_exact(
    demo_logs: Callable[[str], Path], capsys: pytest.CaptureFixture[str]
) -> None:
    rc, out = run_json(capsys, str(demo_logs(".blf")), "--controller", "smc")
    assert rc == 0 and out["mode"] == "exact" and out["mismatches"] == 0


def test_controller_side_and_doubled_logs(demo_logs: Callable[[str], Path], tmp_path: Path) -> None:
    """The same traffic seen by the controller, and with both copies of every frame."""
    contents = read_log(demo_logs(".blf"))
    setup = setup_from_sidecar(contents.sidecar)
    flipped = []
    doubled = []
    for m in contents.messages:
        other = can.Message(
            timestamp=m.timestamp,
            arbitration_id=m.arbitration_id,
            is_extended_id=m.is_extended_id,
            data=m.data,
            is_rx=not m.is_rx,
        )
        flipped.append(other)
        doubled += [m, other]
    for msgs in (flipped, doubled):
        res = rerun(msgs, setup, sidecar=contents.sidecar)
        assert res.mismatches == 0 and res.positions == DEMO_TICKS
    codec = Codec()
    view = controller_view(doubled, codec)
    assert len(view) == len(controller_view(contents.messages, codec))


def test_partial_log_reruns_its_readable_part(
    demo_logs: Callable[[str], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = demo_logs(".asc")
    path = tmp_path / "cut.asc"
    data = src.read_bytes()
    n = len(data) // 2
    while data[n - 1 : n] == b"\n":
        n += 1
    path.write_bytes(data[:n])
    rc = cli(["rerun", str(path), "--json"])
    err = capsys.readouterr().err
    assert rc == 2 and str(path) in err and "line" in err
    rc, out = run_json(capsys, str(path), "--partial")
    assert rc == 0 and out["mismatches"] == 0 and 0 < out["ticks"] < DEMO_TICKS, out


def test_log_from_another_dbc_is_refused(
    demo_logs: Callable[[str], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    other = tmp_path / "other.dbc"
    other.write_text(default_dbc_path().read_text().replace('"hilbridge"', '"other"', 1))
    assert other.read_bytes() != default_dbc_path().read_bytes()
    rc = cli(["rerun", str(demo_logs(".blf")), "--dbc", str(other)])
    err = capsys.readouterr().err
    assert rc == 2 and "another DBC" in err and "sha256" in err


def test_foreign_log_without_sidecar(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "foreign.log"
    path.write_text("".join(f"({i * 0.01:.6f}) can0 7E8#0241{i:02X}00 R\n" for i in range(50)))
    rc = cli(["rerun", str(path)])
    err = capsys.readouterr().err
    assert rc == 2 and "no position frames" in err and "0x7E8" in err and "another DBC" in err


def test_empty_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "empty.blf"
    with RunLog(path, {"command": "test"}):
        pass
    rc = cli(["rerun", str(path)])
    assert rc == 2 and "no frames" in capsys.readouterr().err


def test_broken_sidecar_config_names_the_field(
    demo_logs: Callable[[str], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = demo_logs(".blf")
    path = tmp_path / "run.blf"
    shutil.copy(src, path)
    side = json.loads(src.with_name(src.name + ".json").read_text())
    side["run"]["config"]["controller"]["observer"]["l_o"] = 0.1
    path.with_name("run.blf.json").write_text(json.dumps(side))
    rc = cli(["rerun", str(path)])
    err = capsys.readouterr().err
    assert rc == 2 and "observer.l_o" in err


def test_controller_log_with_lost_and_corrupt_positions(tmp_path: Path) -> None:
    """A controller-side log of a lockstep run whose controller lost and rejected positions.

    The controller's view decides the time base (``t`` jumps by ``1 + lost`` periods), the
    safety states (DEGRADED, coasting, SAFE_STOP on the wall-clock timeout, recovery) and
    the timer ticks; the re-run must reproduce all of it from the log alone.
    """
    import threading

    from hilbridge.config import Config
    from hilbridge.faults import FaultRule, FaultyBus
    from hilbridge.nodes.controller import ControllerNode
    from hilbridge.nodes.robot import RobotNode
    from hilbridge.transport import open_bus

    cfg = Config()
    path = tmp_path / "controller.blf"
    channel = "hilbridge-test-rerun-faults"
    bus_r = open_bus(interface="virtual", channel=channel)
    inner = open_bus(interface="virtual", channel=channel)
    rules = [
        FaultRule("drop", ids=frozenset({0x110}), p=0.03),
        FaultRule("bitflip", ids=frozenset({0x110}), p=0.03),
    ]
    bus_c = FaultyBus(inner, rules)
    meta = {"command": "test", "mode": "lockstep", "config": cfg, "dbc_path": default_dbc_path()}
    try:
        with RunLog(path, meta) as log:
            controller = ControllerNode(
                bus_c,
                cfg.controller,
                cfg.safety,
                listeners=[log],
                lockstep=True,
                lockstep_timeout=0.02,
            )
            robot = RobotNode(
                bus_r,
                cfg.robot,
                cfg.drive,
                cfg.noise,
                cfg.controller.geometry,
                lockstep=True,
                lockstep_timeout=0.05,
            )
            stop = threading.Event()
            worker = threading.Thread(target=controller.run, args=(stop,))
            worker.start()
            try:
                robot.run(stop, duration=2.0)
            finally:
                stop.set()
                worker.join(10.0)
    finally:
        bus_r.shutdown()
        bus_c.shutdown()
    assert bus_c.injected["drop"] > 0 and bus_c.injected["bitflip"] > 0
    assert controller.codec.lost_frames > 0 and controller.position_rejected > 0
    contents = read_log(path)
    res = rerun(contents.messages, setup_from_sidecar(contents.sidecar), sidecar=contents.sidecar)
    assert res.mismatches == 0, res.first_mismatch and res.first_mismatch.describe()
    assert res.position_rejected == controller.position_rejected
    assert res.ticks == controller.core.ticks + controller.core.coasts + controller.core.stops


def test_garbage_frames_never_crash_rerun_or_report(
    demo_logs: Callable[[str], Path], tmp_path: Path
) -> None:
    """Error, remote, FD, extended, short and random frames mixed into a real log."""
    import random

    rnd = random.Random(6)
    msgs = list(read_log(demo_logs(".blf")).messages[:2000])
    junk = []
    for i in range(400):
        kind = i % 6
        fid = rnd.choice([0x100, 0x101, 0x110, 0x200, 0x300, 0x701, rnd.randrange(0x800)])
        n = rnd.randrange(9)
        m = can.Message(
            timestamp=msgs[0].timestamp + i * 1e-3,
            arbitration_id=fid if kind != 3 else fid | 0x1000000,
            is_extended_id=kind == 3,
            is_error_frame=kind == 0,
            is_remote_frame=kind == 1,
            is_fd=kind == 2,
            data=bytes(rnd.randrange(256) for _ in range(n if kind != 2 else 12)),
            is_rx=bool(rnd.randrange(2)),
        )
        junk.append(m)
    for j, m in enumerate(junk):
        msgs.insert(rnd.randrange(len(msgs)) if j else 0, m)
    path = tmp_path / "junk.blf"
    with RunLog(path, {"command": "test"}) as log:
        for m in msgs:
            log(m)
    contents = read_log(path)
    res = rerun(contents.messages, setup_from_sidecar(None))
    assert res.ticks > 0 and res.position_rejected > 0
    assert cli(["report", str(path), "-o", str(tmp_path / "rep"), "--no-plots"]) == 0


def test_capture_without_sidecar_reruns_with_the_original_sidecar(
    demo_logs: Callable[[str], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """As ``candump -L`` would write it: no direction, no sidecar, other timestamps."""
    src = demo_logs(".log")
    capture = tmp_path / "capture.log"
    lines = []
    for i, m in enumerate(read_log(src).messages):
        lines.append(
            f"({5000 + i * 1e-4:.6f}) vcan0 {m.arbitration_id:03X}#{m.data.hex().upper()}\n"
        )
    capture.write_text("".join(lines))
    rc, out = run_json(capsys, str(capture), "--sidecar", str(src.with_name(src.name + ".json")))
    assert rc == 0 and out["lockstep"] and out["mismatches"] == 0
    assert out["positions"] == DEMO_TICKS
    rc, out = run_json(capsys, str(capture), "--sidecar", str(tmp_path / "missing.json"))
    assert rc == 2


def test_another_runs_sidecar_is_refused_unless_forced(
    demo_logs: Callable[[str], Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from logs_fixtures import record_demo

    log = demo_logs(".blf")
    other = tmp_path / "other.blf"
    record_demo(other, "--controller", "pid")
    side = str(other) + ".json"
    capsys.readouterr()
    assert cli(["rerun", str(log), "--sidecar", side]) == 2
    err = capsys.readouterr().err
    assert "not the sidecar of" in err and "--force" in err  # (pid: even the frame count)
    # forced: the re-run goes ahead and shows the mismatches (pid against a smc log)
    assert cli(["rerun", str(log), "--sidecar", side, "--force"]) == 1


def test_a_log_recorded_before_the_rate_was_stored_once_reruns_exact(
    capsys: pytest.CaptureFixture[str],
) -> None:
    # a real log of hilbridge 302f049 (tests/data/runlog1-302f049): its sidecar's
    # configuration holds robot.sensor_rate_hz and safety.sensor_period, retired since
    rc = cli(["rerun", str(OLD_LOG), "--json"])
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert rc == 0, captured.err
    assert out["mode"] == "exact" and out["parameters"] == "sidecar" and out["lockstep"]
    assert out["mismatches"] == 0 and out["positions"] == DEMO_TICKS
    assert out["commands"] == 4 * out["ticks"] > 0
    side = sidecar_path(OLD_LOG)
    assert captured.err.splitlines() == [
        f"hilbridge rerun: warning: {side}: recorded by an older hilbridge: "
        "config.controller.trajectory.on_stop = 'catch_up' added: recorded before the "
        "setting existed, and that is what the run did",
        f"hilbridge rerun: warning: {side}: recorded by an older hilbridge: "
        "config.robot.sensor_rate_hz = 100.0 dropped: no longer a setting, "
        "controller.rate_hz = 100 gives the same",
        f"hilbridge rerun: warning: {side}: recorded by an older hilbridge: "
        "config.safety.sensor_period = 0.01 dropped: no longer a setting, "
        "1 / controller.rate_hz = 0.01 gives the same",
    ]


def test_a_retired_value_that_disagrees_is_said_not_ignored(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "run.blf"
    shutil.copy(OLD_LOG, log)
    data = json.loads(sidecar_path(OLD_LOG).read_text())
    data["run"]["config"]["safety"]["sensor_period"] = 0.02
    sidecar_path(log).write_text(json.dumps(data))
    rc = cli(["rerun", str(log)])
    err = capsys.readouterr().err
    assert rc == 0, err  # the recording ran at 100 Hz, as the re-run does (1 / rate_hz)
    assert (
        "config.safety.sensor_period = 0.02 dropped: no longer a setting, and it DISAGREES "
        "with 1 / controller.rate_hz = 0.01, which is used instead"
    ) in err
    # and a rate the recorded frames did not run at does show in the comparison
    data["run"]["config"]["controller"]["rate_hz"] = 50.0
    sidecar_path(log).write_text(json.dumps(data))
    rc = cli(["rerun", str(log)])
    err = capsys.readouterr().err
    assert rc == 1
    assert "config.safety.sensor_period = 0.02 dropped: no longer a setting, 1 / " in err
    assert "config.robot.sensor_rate_hz = 100.0 dropped: no longer a setting, and it " in err
