"""``hilbridge rerun`` of a run with real-drive protocols: the set-point frames re-run exactly."""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from hilbridge.cli import main as cli
from hilbridge.codec import default_dbc_path
from hilbridge.commands.common import open_run_log
from hilbridge.config import Config
from hilbridge.core.safety import SafetyParams
from hilbridge.drives.config import DrivesConfig
from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.robot import RobotNode
from hilbridge.sdnotify import SystemdNotifier


def record(make_bus: Callable[[], can.BusABC], path: Path, protocol: str, seconds: float) -> None:
    """A lockstep run logged by the robot's endpoint (it sees every frame once)."""
    drives = DrivesConfig(protocol=protocol)
    config = Config(drives=drives)
    log = open_run_log(
        str(path),
        {"command": "demo", "mode": "lockstep", "duration": seconds, "config": config},
        default_dbc_path(),
    )
    controller = ControllerNode(
        make_bus(),
        safety=SafetyParams(),
        lockstep=True,
        lockstep_timeout=60.0,
        notifier=SystemdNotifier(None),
        drives=drives,
    )
    robot = RobotNode(
        make_bus(),
        lockstep=True,
        lockstep_timeout=60.0,
        wait_for_controller=60.0,
        listeners=[log],
        drives=drives,
    )
    stop = threading.Event()
    worker = threading.Thread(target=controller.run, args=(stop,), daemon=True)
    worker.start()
    try:
        robot.run(threading.Event(), duration=seconds)
    finally:
        stop.set()
        worker.join(30)
        while robot.endpoint.recv_message(0.05) is not None:  # the controller's last frames
            pass
        log.close()
        assert controller.drives is not None
        controller.drives.close()


@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["cia402", "odrive"])
def test_rerun_reproduces_the_setpoints_and_finds_a_flipped_bit(
    make_bus: Callable[[], can.BusABC],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    protocol: str,
) -> None:
    path = tmp_path / "run.log"
    record(make_bus, path, protocol, 3.0)
    rc = cli(["rerun", str(path), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["mismatches"] == 0, out["first_mismatch"]
    # 301 position ticks and the exit group (zero speed, brake_on_exit)
    assert out["positions"] == 301 and out["ticks"] == 302 and out["exit_brake"]
    # eight set-points per tick (CiA 402 pp steering: + a bit 4 pulse when the target moves)
    assert out["commands"] == 8 * 302 if protocol == "odrive" else out["commands"] > 8 * 302
    # flip one bit of the 100th FR traction set-point: found, and named
    sp_id = "203" if protocol == "cia402" else f"{0x12 << 5 | 0x00D:03X}"
    lines = path.read_text().splitlines(keepends=True)
    hits = [i for i, ln in enumerate(lines) if f" {sp_id}#" in ln]
    i = hits[len(hits) // 2]
    head, payload = lines[i].rsplit("#", 1)
    data, *rest = payload.split()
    raw = bytearray(bytes.fromhex(data))
    raw[3] ^= 0x01
    lines[i] = f"{head}#{raw.hex().upper()} {' '.join(rest)}\n"
    path.write_text("".join(lines))
    rc = cli(["rerun", str(path), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and out["mismatches"] == 1
    name = "RPDO1 node 3" if protocol == "cia402" else "Node18_Set_Input_Vel"
    assert out["first_mismatch"]["name"] == name
