"""A ``candump -L`` capture of the two nodes as processes re-runs without a sidecar (issue 15).

Controller and robot are separate processes on SocketCAN vcan0 (forked, tests/vcan_nodes.py);
can-utils' ``candump -L vcan0`` records the bus, as anyone capturing a robot's bus would.
``hilbridge rerun`` of that file has only the capture: no sidecar, so it decides the timing
(and, in real time, the sensor rate) from the capture and reconstructs the controller's timer
decisions from it. Real time runs at 20 Hz (what the emulated machine keeps up with).

Run in the VM: ``hil/with-vcan .venv/bin/python -m pytest -q -s -m vcan
tests/vcan/test_rerun_vcan.py``.
"""

from __future__ import annotations

import json
import math
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from vcan_nodes import (  # tests/ is on pythonpath; fixtures in tests/vcan/conftest.py
    BUS,
    NODE_TIMEOUT,
    RATE_HZ,
    RT_SETS,
    Node,
    Nodes,
    start_candump,
    stop_process,
)

pytestmark = pytest.mark.vcan

#: the controller's heartbeat in a candump -L line (it listens before the robot starts)
_HEARTBEAT = "681#"


def _wait_in_log(log: Path, text: str, timeout: float, nodes: list[Node]) -> None:
    deadline = time.monotonic() + timeout
    while text not in log.read_text(errors="replace"):
        for node in nodes:
            assert node.alive(), f"{node.name} died: {node.err.read_text(errors='replace')[-2000:]}"
        assert time.monotonic() < deadline, f"no {text!r} in {log} within {timeout:g} s"
        time.sleep(0.1)


def _rerun(nodes: Nodes, log: Path, *options: str) -> tuple[int, dict[str, Any]]:
    """``hilbridge rerun LOG --json OPTIONS`` as its own process: (exit status, its JSON)."""
    proc = nodes.fork(f"rerun-{log.stem}", ["rerun", str(log), "--json", *options])
    status = proc.wait(NODE_TIMEOUT)
    err = proc.err.read_text(errors="replace")[-3000:]
    assert status in (0, 1), f"rerun exited with {status}; stderr:\n{err}"
    return status, json.loads(proc.out.read_text().strip().splitlines()[-1])


def _figure(out: dict[str, Any]) -> str:
    timing = out.get("timing") or {}
    reasons = "; ".join(f"{n} x {why}" for why, n in out["reasons"].items()) or "none"
    return (
        f"{out['matched']} of {out['recorded']} recorded commands bit-exact "
        f"({out['bit_exact_pct']:.3f} %), {out['mismatches']} mismatches ({reasons}); "
        f"{out['timer_ticks']} timer ticks, {len(out['reconstructed'])} reconstructed; "
        f"timing {timing.get('mode')} ({timing.get('source')}: {timing.get('evidence')})"
    )


def test_realtime_candump_reruns_without_a_sidecar(
    nodes: Nodes, tmp_path: Path, report: Callable[[str], None]
) -> None:
    """Real time, two processes: >= 99.9 % of the captured commands re-run bit for bit."""
    duration = 20.0  # s of the robot's (wall) time: 401 frames at 20 Hz, 1604 commands
    log = tmp_path / "realtime.log"
    dump = start_candump(log)
    try:
        argv = ["controller", "--realtime", "--json", *RT_SETS, *BUS]
        controller = nodes.fork("controller", argv)
        _wait_in_log(log, _HEARTBEAT, 120, [controller])  # listening before the first frame
        robot = nodes.fork(
            "robot",
            ["robot", "--realtime", "--duration", str(duration), "--json", *RT_SETS, *BUS],
        )
        r = robot.result()
        controller.signal(signal.SIGTERM)  # a clean stop: its brake commands are captured too
        c = controller.result(timeout=60)
    finally:
        stop_process(dump)
    assert not log.with_name(log.name + ".json").exists()  # a capture: no sidecar
    n = math.floor(duration * RATE_HZ + 1e-9) + 1
    assert r["periods"] == n
    assert any(tr["to"] == "TRACKING" for tr in c["transitions"])

    status, out = _rerun(nodes, log)
    line = (
        f"real time {RATE_HZ:g} Hz, {duration:g} s, candump -L, rerun without sidecar: "
        f"{_figure(out)}; live run: sensor missed {r['sensor_missed']}, controller ticks "
        f"{c['ticks']}, safe stops {c['safe_stops']}, rejected by the robot {r['rejections']}, "
        f"by the controller {c['rejections']}"
    )
    report(line)
    print(line)
    assert out["timing"]["mode"] == "realtime" and out["timing"]["source"] == "auto", line
    assert out["timing"]["rate_hz"] == pytest.approx(RATE_HZ), line  # the capture's rate
    assert out["recorded"] >= 4 * (n - r["sensor_missed"]) * 0.9, line  # the run's commands
    assert out["bit_exact_pct"] >= 99.9, line
    assert (status == 0) == (out["mismatches"] == 0), line


def test_lockstep_candump_reruns_exactly_with_timing_lockstep(
    nodes: Nodes, tmp_path: Path, report: Callable[[str], None]
) -> None:
    """Lockstep, two processes: every captured command re-runs bit for bit."""
    duration = 6.0  # s simulated at the default 100 Hz
    common = ["--lockstep", "--duration", str(duration), "--json", "--lockstep-timeout", "30"]
    log = tmp_path / "lockstep.log"
    dump = start_candump(log)
    try:
        controller = nodes.fork("controller", ["controller", *common, *BUS])
        robot = nodes.fork(
            "robot",
            ["robot", *common, "--noise", "fast", "--seed", "7", "--wait-controller", "120", *BUS],
        )
        r = robot.result()
        c = controller.result()
    finally:
        stop_process(dump)
    assert r["periods"] == round(duration * 100) + 1 and r["lockstep_timeouts"] == 0
    assert c["ticks"] == r["periods"]

    status, out = _rerun(nodes, log, "--timing", "lockstep")
    line = f"lockstep {duration:g} s, candump -L, rerun --timing lockstep: {_figure(out)}"
    report(line)
    print(line)
    assert out["lockstep"] is True and out["timing"]["source"] == "option", line
    assert out["recorded"] >= 4 * r["periods"], line
    assert out["mismatches"] == 0 and out["matched"] == out["recorded"], line
    assert status == 0, line
