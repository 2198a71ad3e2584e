"""Controller and virtual robot as separate OS processes on SocketCAN vcan0 (issue 5).

Run where the kernel has vcan, or in the VM: ``hil/with-vcan .venv/bin/python -m pytest -m
vcan``. Most nodes are forked from a forkserver that has imported hilbridge once
(tests/vcan_nodes.py says why), each its own OS process running ``hilbridge.cli.main(argv)``
with the real command line. The can-utils test starts the installed ``hilbridge`` command itself.
Real-time runs use a 20 Hz sensor (the emulated machine keeps up with it; 100 Hz on a host).
Every wait is bounded; a test that fails kills its processes.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
from vcan_nodes import (  # tests/ is on pythonpath; fixtures in tests/vcan/conftest.py
    BUS,
    RATE_HZ,
    RT_SETS,
    Node,
    Nodes,
    can_util,
    start_candump,
    stop_process,
)

pytestmark = pytest.mark.vcan

ROOT = Path(__file__).resolve().parents[2]
DBC = ROOT / "dbc" / "hilbridge.dbc"

# --------------------------------------------------------------------------- bus monitor


class Monitor:
    """Watches vcan0 from the test process: decoded status frames and raw command times."""

    def __init__(self) -> None:
        from hilbridge.codec import Codec

        self.codec = Codec()
        self.bus = can.Bus(interface="socketcan", channel="vcan0")
        self.lock = threading.Lock()
        self.frames: list[tuple[float, Any]] = []  # (kernel timestamp, decoded frame)
        self.command_times: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vcan-monitor", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from hilbridge.codec import ControllerStatusFrame, DriveStatusFrame, HeartbeatFrame

        command_ids = set(self.codec.command_ids.values())
        while not self._stop.is_set():
            msg = self.bus.recv(0.1)
            if msg is None:
                continue
            if msg.arbitration_id in command_ids:
                with self.lock:
                    self.command_times.append(msg.timestamp)
                continue
            item = self.codec.decode(msg)
            if isinstance(item, DriveStatusFrame | ControllerStatusFrame | HeartbeatFrame):
                with self.lock:
                    self.frames.append((msg.timestamp, item))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.bus.shutdown()

    def since(self, t: float, kind: type) -> list[tuple[float, Any]]:
        with self.lock:
            return [(ts, f) for ts, f in self.frames if ts >= t and isinstance(f, kind)]

    def wait_for(
        self, what: str, cond: Callable[[], bool], timeout: float, nodes: list[Node]
    ) -> float:
        """Wait until ``cond()``; fail (with the nodes' stderr) after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not cond():
            for node in nodes:
                assert node.alive(), (
                    f"{node.name} died while waiting for {what}: "
                    + (node.err.read_text(errors="replace")[-2000:])
                )
            assert time.monotonic() < deadline, f"no {what} within {timeout:g} s"
            time.sleep(0.05)
        return time.time()


@pytest.fixture
def monitor() -> Iterator[Monitor]:
    m = Monitor()
    try:
        yield m
    finally:
        m.close()


def state_is(monitor: Monitor, t0: float, state: str) -> Callable[[], bool]:
    from hilbridge.codec import ControllerStatusFrame

    def cond() -> bool:
        frames = monitor.since(t0, ControllerStatusFrame)
        return bool(frames) and frames[-1][1].state.name == state

    return cond


def heartbeat_seen(monitor: Monitor, t0: float, node: int) -> Callable[[], bool]:
    from hilbridge.codec import HeartbeatFrame

    return lambda: any(f.node == node for _, f in monitor.since(t0, HeartbeatFrame))


# --------------------------------------------------------------------------- (a) lockstep


def test_lockstep_processes_track_like_the_in_process_run(
    nodes: Nodes, report: Callable[[str], None]
) -> None:
    """Controller and robot processes on vcan0 in lockstep = the in-process virtual run."""
    duration = 12.0  # s simulated; the metrics window is t >= 10 s
    seeded = ["--noise", "fast", "--sigma", "0.01", "--seed", "7"]
    common = ["--lockstep", "--duration", str(duration), "--json"]
    t0 = time.monotonic()
    # a loaded emulated machine may stall a process for a second: neither node may give up
    controller = nodes.fork("controller", ["controller", *common, "--lockstep-timeout", "30", *BUS])
    robot = nodes.fork("robot", ["robot", *common, *seeded, "--lockstep-timeout", "30", *BUS])
    # the same run on python-can's in-process virtual bus, meanwhile (on the other CPU)
    ref_args = ["demo", *common, *seeded, "--no-plot", "--out", str(nodes.tmp / "demo")]
    reference = nodes.fork("demo", [*ref_args, "-i", "virtual", "-c", f"ref{os.getpid()}"])
    r = robot.result()
    wall = time.monotonic() - t0
    c = controller.result()
    ref = reference.result()

    assert r["periods"] == round(duration * 100) + 1  # default sensor rate 100 Hz
    assert ref["sim_s"] == duration
    assert r["lockstep_timeouts"] == 0 and ref["lockstep_timeouts"] == 0
    assert r["rejected"] == 0 and c["rejected"] == 0 and ref["rejected"] == 0
    assert r["watchdog_trips"] == 0 and c["state"] == "TRACKING"
    assert c["ticks"] == r["periods"]
    for key in ("rms_ss", "max_ss", "rms_meas_ss"):
        assert math.isfinite(r[key])
        assert math.isclose(r[key], ref[key], rel_tol=1e-9, abs_tol=1e-12), (key, r, ref)
    assert r["rms_ss"] < 0.1  # it tracks (paper: converges within a few seconds)
    report(f"forkserver imports (once per session): {getattr(nodes.ctx, 'warmup_s', 0):.1f} s")
    report(
        f"lockstep {duration:g} s over vcan0: rms_ss {r['rms_ss'] * 1e3:.3f} mm "
        f"(in-process {ref['rms_ss'] * 1e3:.3f} mm), {r['frames_tx'] + c['frames_tx']} "
        f"frames, wall {wall:.1f} s (in-process {ref['wall_s']:.1f} s)"
    )


# --------------------------------------------------------------------------- (b) real time


def test_realtime_processes_keep_their_deadlines(
    nodes: Nodes, monitor: Monitor, report: Callable[[str], None]
) -> None:
    """A short real-time run: both nodes keep up; deadline statistics are reported."""
    from hilbridge.codec import NODE_CONTROLLER

    duration = 6.0  # s wall
    t0 = time.time()
    controller = nodes.fork("controller", ["controller", "--realtime", "--json", *RT_SETS, *BUS])
    # the controller is listening (heartbeats in INIT) before the sensor's first frame
    monitor.wait_for(
        "controller heartbeat", heartbeat_seen(monitor, t0, NODE_CONTROLLER), 60, [controller]
    )
    robot = nodes.fork(
        "robot", ["robot", "--realtime", "--duration", str(duration), "--json", *RT_SETS, *BUS]
    )
    r = robot.result()
    controller.signal(signal.SIGTERM)  # clean stop: zero-speed commands, JSON summary
    c = controller.result(timeout=30)

    n = math.floor(duration * RATE_HZ + 1e-9) + 1
    assert r["periods"] == n
    assert r["rejected"] == 0 and c["rejected"] == 0
    assert c["interrupted"] is True
    # the controller tracked, and answered the positions with commands (leniently: how many
    # ticks a loaded emulated machine keeps in time is reported below, not asserted)
    published = n - r["sensor_missed"]
    assert any(tr["to"] == "TRACKING" for tr in c["transitions"])
    assert c["ticks"] >= 0.5 * published
    assert r["commands_rx"] >= 4 * 0.5 * published
    report(
        f"real time {RATE_HZ:g} Hz, {duration:g} s: sensor lateness p50 "
        f"{r.get('deadline_p50_ms', float('nan')):.2f} ms p99 "
        f"{r.get('deadline_p99_ms', float('nan')):.2f} ms, missed {r['sensor_missed']}/{n}, "
        f"deadline overruns {r['deadline_overruns']}; controller tick p50 "
        f"{c['latency_p50_ms']:.2f} ms p99 {c['latency_p99_ms']:.2f} ms, overruns "
        f"{c['overruns']} (budget {c['latency_budget_ms']:.0f} ms); ticks {c['ticks']}, "
        f"late frames {c['late_frames']}; drive watchdog trips {r['watchdog_trips']}"
    )


# --------------------------------------------------------------------------- (c) can-utils


def test_candump_cantools_and_injected_frames(
    nodes: Nodes, monitor: Monitor, tmp_path: Path, report: Callable[[str], None]
) -> None:
    """can-utils see and decode the traffic; cansend's bad frames are rejected and counted."""
    # (nodes as the installed `hilbridge` commands; both start together, ~30 s under TCG)
    from hilbridge.codec import NODE_CONTROLLER, Codec, DriveUnit, PositionFrame, WheelCommandFrame

    cansend = can_util("cansend")
    cantools = Path(sys.executable).with_name("cantools")
    assert cantools.exists(), f"no cantools command next to {sys.executable}"
    codec = Codec()
    pos_id, cmd_id = codec.position_id, codec.command_ids[DriveUnit.FL]
    log = tmp_path / "capture.log"
    dump = start_candump(log)
    try:
        t0 = time.time()
        # the installed commands, as a user runs them (each pays its own startup)
        controller = nodes.command(
            "controller", ["controller", "--realtime", "--json", *RT_SETS, *BUS]
        )
        robot = nodes.command(
            "robot",
            ["robot", "--realtime", "--duration", "6", "--wait-controller", "240", "--json"]
            + RT_SETS
            + BUS,
        )
        monitor.wait_for("TRACKING", state_is(monitor, t0, "TRACKING"), 240, [controller, robot])
        assert heartbeat_seen(monitor, t0, NODE_CONTROLLER)()

        def corrupt(frame: object) -> str:
            data = bytearray(codec.encode(frame).message.data)  # type: ignore[arg-type]
            data[0] ^= 0xFF  # byte 0 is the E2E CRC
            return data.hex().upper()

        injected = {
            "malformed command (DLC 2)": f"{cmd_id:03X}#0102",
            "command with bad CRC": f"{cmd_id:03X}#"
            + corrupt(WheelCommandFrame(DriveUnit.FL, 0.0, 0.0)),
            "position with bad CRC": f"{pos_id:03X}#" + corrupt(PositionFrame(1.0, 1.0)),
            "unknown ID": "6A5#00",
        }
        for frame in injected.values():
            subprocess.run([cansend, "vcan0", frame], check=True, timeout=10)
            time.sleep(0.2)
        r = robot.result()
        controller.signal(signal.SIGTERM)
        c = controller.result(timeout=60)
    finally:
        stop_process(dump)

    # Both nodes see every injected frame (their kernel receive filters pass the project's ID
    # blocks, Codec.can_filters) and reject and count it: the malformed command (dlc), the two
    # bad CRCs and the unknown ID.
    want = {"dlc": 1, "crc": 2, "unknown_id": 1}
    assert r["rejections"] == want, r["rejections"]
    assert c["rejections"] == want, c["rejections"]
    assert c["position_rejected"] == 1
    assert r["periods"] == math.floor(6 * RATE_HZ + 1e-9) + 1
    assert c["state"] == "TRACKING" or c["interrupted"]

    # cantools decodes every captured frame except the injected ones
    lines = [ln for ln in log.read_text().splitlines() if ln.strip() and "7FF#" not in ln]
    decoded = subprocess.run(
        [str(cantools), "decode", "--single-line", str(DBC)],
        input="\n".join(lines) + "\n",
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert decoded.returncode == 0, decoded.stderr
    out = decoded.stdout.splitlines()
    assert len(out) == len(lines)
    bad_frames = set(injected.values())
    undecoded = [
        (raw, dec)
        for raw, dec in zip(lines, out, strict=True)
        if not re.search(r"::\s+\w+\(", dec) and raw.split()[-1] not in bad_frames
    ]
    assert not undecoded, undecoded[:5]
    unknown = [dec for raw, dec in zip(lines, out, strict=True) if raw.endswith(" 6A5#00")]
    assert len(unknown) == 1 and "Unknown frame id" in unknown[0], unknown
    n_frames = len(lines) - len(injected)
    # candump saw every frame both nodes sent (the injected ones aside)
    assert n_frames == r["frames_tx"] + c["frames_tx"], (n_frames, r["frames_tx"], c["frames_tx"])
    ids = [int(ln.split()[-1].split("#")[0], 16) for ln in lines]
    assert sum(ids.count(i) for i in codec.command_ids.values()) - 2 >= r["commands_rx"] > 0
    report(
        f"candump captured {n_frames} frames of a real-time run, cantools decoded all; "
        f"{len(injected)} injected bad frames: robot rejected {r['rejections']}, controller "
        f"{c['rejections']}"
    )


# --------------------------------------------------------------------------- (d) kill -9


def test_killed_controller_stops_the_robot_and_a_new_one_takes_over(
    nodes: Nodes, monitor: Monitor, report: Callable[[str], None]
) -> None:
    """``kill -9`` the controller: all drives at zero within watchdog + ramp; then recover."""
    from hilbridge.codec import NODE_CONTROLLER, ControllerStatusFrame, DriveStatusFrame
    from hilbridge.config import load_config

    config = load_config(None)
    drive = config.drive
    period = 1.0 / RATE_HZ
    robot_s = 120.0  # upper bound: the robot is stopped (SIGTERM) once the successor tracks
    t0 = time.time()
    controller = nodes.fork("controller-A", ["controller", "--realtime", "--json", *RT_SETS, *BUS])
    monitor.wait_for(
        "controller heartbeat", heartbeat_seen(monitor, t0, NODE_CONTROLLER), 60, [controller]
    )
    robot = nodes.fork(
        "robot", ["robot", "--realtime", "--duration", str(robot_s), "--json", *RT_SETS, *BUS]
    )
    monitor.wait_for("TRACKING", state_is(monitor, t0, "TRACKING"), 60, [controller, robot])
    t_track = time.time()
    # let it drive for a while, then kill it without any chance to brake
    monitor.wait_for(
        "moving drives",
        lambda: any(abs(f.speed) > 0.5 for _, f in monitor.since(t_track + 2, DriveStatusFrame)),
        30,
        [controller, robot],
    )
    os.kill(controller.pid, signal.SIGKILL)
    controller.wait(10)
    t_kill = time.time()
    with monitor.lock:
        t_last_cmd = max(monitor.command_times)
    speed_at_kill = max(
        (abs(f.speed) for _, f in monitor.since(t_last_cmd - 3 * period, DriveStatusFrame)),
        default=drive.speed_max,
    )
    # watchdog_periods without a command, then the brake ramp; plus a status period and
    # scheduling slack (the robot keeps sim time = wall time; it is the only busy process)
    bound = drive.watchdog_periods * period + speed_at_kill / drive.brake_decel + 2 * period + 0.5

    def all_stopped() -> bool:
        last: dict[int, DriveStatusFrame] = {}
        for _, f in monitor.since(t_last_cmd, DriveStatusFrame):
            last[int(f.unit)] = f
        return len(last) == 4 and all(abs(f.speed) < 1e-3 and f.watchdog for f in last.values())

    monitor.wait_for("all drives at zero speed", all_stopped, 30, [robot])
    # first status of each unit reporting zero speed after the last command
    first_zero: dict[int, float] = {}
    for ts, f in monitor.since(t_last_cmd, DriveStatusFrame):
        if abs(f.speed) < 1e-3 and int(f.unit) not in first_zero:
            first_zero[int(f.unit)] = ts
    assert len(first_zero) == 4
    stopped_after = max(first_zero.values()) - t_last_cmd
    assert stopped_after <= bound, (stopped_after, bound)

    # a new controller process takes over and the robot tracks again
    t_new = time.time()
    successor = nodes.fork("controller-B", ["controller", "--realtime", "--json", *RT_SETS, *BUS])
    monitor.wait_for("TRACKING again", state_is(monitor, t_new, "TRACKING"), 60, [successor, robot])

    def moving_again() -> bool:
        last: dict[int, DriveStatusFrame] = {}
        for _, f in monitor.since(t_new, DriveStatusFrame):
            last[int(f.unit)] = f
        return len(last) == 4 and all(not f.watchdog and abs(f.speed) > 0.1 for f in last.values())

    monitor.wait_for("drives moving again", moving_again, 30, [successor, robot])

    def converged() -> bool:
        frames = monitor.since(t_new, ControllerStatusFrame)
        return len(frames) >= 5 and all(
            f.state.name == "TRACKING" and f.error < 0.1 for _, f in frames[-5:]
        )

    # the successor's reference starts again at t = 0, wherever the robot stopped
    t_conv = monitor.wait_for("tracking error < 0.1 m", converged, 60, [successor, robot])
    robot.signal(signal.SIGTERM)
    r = robot.result(timeout=60)
    successor.signal(signal.SIGTERM)
    c = successor.result(timeout=30)
    assert r["watchdog_trips"] >= 4
    assert any(tr["to"] == "TRACKING" for tr in c["transitions"])
    # the robot resynchronised on the new controller's E2E counters: at most one stale
    # frame per command ID, nothing else rejected
    assert set(r["rejections"]) <= {"counter_stale"}
    assert r["rejections"].get("counter_stale", 0) <= 4
    report(
        f"kill -9 of the controller: all four drives at zero {stopped_after:.2f} s after its "
        f"last command (bound {bound:.2f} s = watchdog {drive.watchdog_periods:g} periods + "
        f"ramp from {speed_at_kill:.2f} m/s + slack); successor tracking (error < 0.1 m) "
        f"{t_conv - t_new:.1f} s after its start (killed at +{t_kill - t0:.1f} s)"
    )
