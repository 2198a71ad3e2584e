"""Replay onto real SocketCAN, captured by can-utils' ``candump -L``, then re-run exactly.

Needs vcan0 (run through ``hil/with-vcan pytest -m vcan tests/vcan/test_logs_vcan.py``)
and can-utils.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import can
import pytest
from logs_fixtures import record_demo

from hilbridge.cli import main as cli
from hilbridge.logs import read_log, read_sidecar
from hilbridge.rerun import rerun, setup_from_sidecar
from hilbridge.transport import open_bus

CHANNEL = "vcan0"
MARKER = 0x7FF  # not in the DBC: the controller view ignores it


@pytest.mark.vcan
def test_candump_capture_of_a_replay_reruns_exactly(tmp_path: Path) -> None:
    candump = shutil.which("candump")
    if candump is None:
        pytest.fail("candump not found: install the Debian package can-utils")
    log = tmp_path / "run.log"
    record_demo(log, seconds=1.0)
    recorded = read_log(log).messages
    capture = tmp_path / "capture.log"
    bus = open_bus(interface="socketcan", channel=CHANNEL)
    with capture.open("w") as out:
        dump = subprocess.Popen([candump, "-L", CHANNEL], stdout=out, stderr=subprocess.PIPE)
    try:
        # candump has no ready signal: send markers until one shows in its log
        deadline = time.monotonic() + 20.0
        while f"{MARKER:03X}#" not in capture.read_text():
            assert time.monotonic() < deadline, "candump captured nothing within 20 s"
            bus.send(can.Message(arbitration_id=MARKER, is_extended_id=False, data=b""))
            time.sleep(0.1)
        rc = cli(["replay", str(log), "--fast", "--quiet", "-i", "socketcan", "-c", CHANNEL])
        assert rc == 0
        deadline = time.monotonic() + 30.0
        while capture.read_text().count("\n") < len(recorded):
            assert time.monotonic() < deadline, "candump missed frames"
            time.sleep(0.1)
        time.sleep(0.2)
    finally:
        bus.shutdown()
        dump.terminate()
        try:
            dump.wait(timeout=10)
        except subprocess.TimeoutExpired:
            dump.kill()
            dump.wait()
        assert dump.stderr is not None
        dump.stderr.close()
    captured = read_log(capture)
    assert captured.sidecar is None
    frames = [m for m in captured.messages if m.arbitration_id != MARKER]
    assert [(m.arbitration_id, bytes(m.data)) for m in frames] == [
        (m.arbitration_id, bytes(m.data)) for m in recorded
    ]
    # a capture from another tool has no sidecar: the original run's gives the configuration
    # and the lockstep time base (the capture's timestamps are the replay's, not the run's)
    side = read_sidecar(log)
    res = rerun(captured.messages, setup_from_sidecar(side), sidecar=side)
    assert res.mismatches == 0 and res.ticks == 101
