"""``hilbridge controller``: no plotting imports, clean exit on SIGTERM, bus errors."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hilbridge.cli import main


def test_controller_process_imports_no_matplotlib() -> None:
    code = (
        "import sys, hilbridge.cli, hilbridge.commands.controller, hilbridge.nodes.controller;"
        "import hilbridge.nodes.endpoint, hilbridge.transport, hilbridge.timing;"
        "hilbridge.cli.build_parser();"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('matplotlib', 'tqdm')];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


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
