"""``hilbridge controller``: no plotting imports, clean exit on SIGTERM, bus errors."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import pytest

from hilbridge.cli import main
from hilbridge.commands import controller as ctlcmd
from hilbridge.commands.controller import apply_timing
from hilbridge.config import (
    TimingParams,
)


@pytest.mark.slow
def test_controller_process_imports_no_matplotlib() -> None:
    code = (
        "import sys, hilbridge.cli, hilbridge.commands.controller, hilbridge.nodes.controller;"
        "import hilbridge.nodes.endpoint, hilbridge.transport, hilbridge.timing;"
        "hilbridge.cli.build_parser();"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'tqdm')];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


@pytest.mark.slow
def test_controller_exits_cleanly_on_sigterm_with_json(channel: str, tmp_path: Path) -> None:
    # wait for sd_notify READY=1 (sent once the signal handlers are in place), then SIGTERM
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    path = str(tmp_path / "notify")
    notify.bind(path)
    notify.settimeout(60.0)
    proc = subprocess.Popen(
        [sys.executable, "-m", "hilbridge", "controller", "-i", "virtual", "-c", channel, "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "NOTIFY_SOCKET": path},
    )
    try:
        messages = b""
        while b"READY=1" not in messages:
            messages += notify.recv(4096) + b"\n"
        time.sleep(0.3)  # a few INIT heartbeats (every 0.1 s)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        notify.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    summary = json.loads(out)
    assert summary["node"] == "controller" and summary["state"] == "INIT"
    assert summary["interrupted"] is True
    assert summary["frames_tx"] >= 2  # INIT heartbeat + status


def test_bus_open_error_names_the_bus_once(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["controller", "-i", "socketcan", "-c", "no-such-can-if", "--duration", "0.1"])
    assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].count("cannot open") == 1, err
    assert "socketcan:no-such-can-if" in err[0]


@pytest.fixture
def child() -> Any:
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    yield proc
    proc.kill()
    proc.wait()


def test_apply_timing_affinity_on_a_child(child: subprocess.Popen[bytes]) -> None:
    cpu = min(os.sched_getaffinity(0))
    assert apply_timing(TimingParams(cpu_affinity=(cpu,)), pid=child.pid) == [
        f"cpu_affinity=[{cpu}]"
    ]
    assert os.sched_getaffinity(child.pid) == {cpu}


def test_apply_timing_fails_soft(child: subprocess.Popen[bytes]) -> None:
    with pytest.warns(RuntimeWarning, match="timing.cpu_affinity: not applied"):
        assert apply_timing(TimingParams(cpu_affinity=(4095,)), pid=child.pid) == []
    # SCHED_FIFO on a child (never on the test process: the machine is shared)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        applied = apply_timing(TimingParams(sched_fifo=1), pid=child.pid)
    if applied == ["sched_fifo=1"]:  # privileged (CAP_SYS_NICE): it really took effect
        assert os.sched_getscheduler(child.pid) == os.SCHED_FIFO
        assert not caught
    else:
        assert applied == []
        assert any("CPUSchedulingPolicy" in str(w.message) for w in caught)


def test_mlock_failure_is_a_warning(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse() -> None:
        raise OSError(12, "Cannot allocate memory")

    monkeypatch.setattr(ctlcmd, "_mlockall", refuse)
    with pytest.warns(RuntimeWarning, match="LimitMEMLOCK=infinity"):
        assert apply_timing(TimingParams(mlock=True)) == []


def test_no_timing_does_nothing() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert apply_timing(TimingParams()) == []


def test_apply_timing_huge_cpu_number_fails_soft() -> None:
    with pytest.warns(RuntimeWarning, match="timing.cpu_affinity: not applied"):
        assert apply_timing(TimingParams(cpu_affinity=(2**70,)), pid=0) == []


@pytest.mark.parametrize("protocol", ["odrive", "dbc"])
def test_sigusr1_asks_a_running_controller_for_a_drive_recovery(
    channel: str, capsys: pytest.CaptureFixture[str], protocol: str
) -> None:
    """Issue 12: recovery after a drive fault is explicit; for a running process, SIGUSR1.
    (No drives on the bus: nothing to recover, so the request is refused and counted.)"""
    import threading

    def noop(signum: int, frame: object) -> None:  # the default action would kill pytest
        pass

    def ask() -> None:  # once the command has installed its handler (after its start-up)
        deadline = time.monotonic() + 20
        while signal.getsignal(signal.SIGUSR1) is noop and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGUSR1)

    before = signal.signal(signal.SIGUSR1, noop)
    try:
        asker = threading.Thread(target=ask)
        asker.start()
        argv = ["controller", "--realtime", "--drives", protocol, "--duration", "1.0", "--json"]
        assert main([*argv, "-i", "virtual", "-c", channel]) == 0
        asker.join()
        assert signal.getsignal(signal.SIGUSR1) is noop  # the command restored it
    finally:
        signal.signal(signal.SIGUSR1, before)
    out = json.loads(capsys.readouterr().out)
    assert out["drives"]["recoveries_refused"] == 1 and out["drives"]["recoveries"] == 0
