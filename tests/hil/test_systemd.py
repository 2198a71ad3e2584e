"""The systemd units in hil/systemd: `systemd-analyze verify` (where installed) and contents."""

from __future__ import annotations

import re
import shutil
import subprocess
from collections import defaultdict
from pathlib import Path

import pytest

from hilbridge.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[2]
UNITS = ROOT / "hil" / "systemd"
SYSTEM_UNITS = next(
    (p for p in (Path("/usr/lib/systemd/system"), Path("/lib/systemd/system")) if p.is_dir()),
    None,
)
INSTANCES = (
    "can-up@can0.service",
    "can-up@vcan0.service",
    "hilbridge-controller@can0.service",
    "hilbridge-robot@vcan0.service",
)

needs_systemd = pytest.mark.skipif(
    shutil.which("systemd-analyze") is None or SYSTEM_UNITS is None,
    reason="systemd-analyze or the system unit directory is not installed",
)


def _parse(path: Path) -> dict[str, dict[str, list[str]]]:
    """A unit file as section -> key -> values (keys may repeat)."""
    out: dict[str, dict[str, list[str]]] = defaultdict(lambda: defaultdict(list))
    section = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        key, _, value = line.partition("=")
        out[section][key.strip()].append(value.strip())
    return out


def _root(tmp_path: Path, units: Path = UNITS) -> Path:
    """A file-system root holding the system's units, ours, and stand-ins for our binaries."""
    assert SYSTEM_UNITS is not None
    root = tmp_path / "root"
    shutil.copytree(SYSTEM_UNITS, root / "usr/lib/systemd/system", symlinks=True)
    shutil.copytree(units, root / "etc/systemd/system")
    for exe in ("opt/hilbridge/venv/bin/hilbridge", "usr/local/bin/can-up"):
        path = root / exe
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("#!/bin/sh\n")
        path.chmod(0o755)
    return root


def _verify(root: Path, unit: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["systemd-analyze", "verify", f"--root={root}", unit],
        capture_output=True,
        text=True,
        timeout=60,
    )


def _our_warnings(res: subprocess.CompletedProcess[str]) -> list[str]:
    # verify exits 0 on "Unknown key ... ignoring": every line about our files is a failure
    names = ("can-up@", "hilbridge-controller@", "hilbridge-robot@", "/etc/systemd/system")
    return [line for line in res.stderr.splitlines() if any(n in line for n in names)]


@needs_systemd
@pytest.mark.parametrize("unit", INSTANCES)
def test_systemd_analyze_verify(tmp_path: Path, unit: str) -> None:
    res = _verify(_root(tmp_path), unit)
    assert res.returncode == 0, res.stderr
    assert _our_warnings(res) == []


@needs_systemd
def test_verify_catches_a_broken_unit(tmp_path: Path) -> None:
    # the check above can fail: a typo in the real-time drop-in is reported
    broken = tmp_path / "units"
    shutil.copytree(UNITS, broken)
    conf = broken / "hilbridge-controller@.service.d" / "realtime.conf"
    conf.write_text(conf.read_text() + "CPUSchedulingPolicy=fast\nWatchdogSecs=1\n")
    res = _verify(_root(tmp_path, broken), "hilbridge-controller@can0.service")
    assert len(_our_warnings(res)) == 2, res.stderr


def test_controller_unit_contract() -> None:
    unit = _parse(UNITS / "hilbridge-controller@.service")
    service = unit["Service"]
    assert service["Type"] == ["notify"]
    assert service["NotifyAccess"] == ["main"]
    watchdog = service["WatchdogSec"][0]
    assert re.fullmatch(r"\d+(\.\d+)?s?", watchdog) and float(watchdog.rstrip("s")) > 0
    assert service["Restart"] == ["always"]
    # SIGINT -> KeyboardInterrupt -> the loop's finally sends brake commands
    assert service["KillSignal"] == ["SIGINT"]
    exec_start = service["ExecStart"][0].split()
    assert exec_start[0].startswith("/") and exec_start[1] == "controller"
    assert "--config" in exec_start
    assert "can-up@%i.service" in unit["Unit"]["Requires"]
    assert "AF_CAN" in service["RestrictAddressFamilies"][0]
    assert "AF_UNIX" in service["RestrictAddressFamilies"][0]  # the notify socket


def test_realtime_drop_in() -> None:
    service = _parse(UNITS / "hilbridge-controller@.service.d" / "realtime.conf")["Service"]
    assert service["CPUSchedulingPolicy"] == ["fifo"]
    assert 1 <= int(service["CPUSchedulingPriority"][0]) <= 99
    assert service["LimitMEMLOCK"] == ["infinity"]
    assert service["CPUAffinity"]


def test_units_run_existing_commands() -> None:
    services = sorted(UNITS.glob("*.service"))
    assert len(services) >= 2, services  # a loop over no unit would check nothing
    for path in services:
        for line in _parse(path)["Service"].get("ExecStart", []):
            words = line.split()
            if words[0].endswith("/hilbridge"):
                assert words[1] in COMMANDS, (path.name, line)
            else:
                assert words[0] == "/usr/local/bin/can-up", (path.name, line)


def test_robot_unit() -> None:
    unit = _parse(UNITS / "hilbridge-robot@.service")
    assert unit["Service"]["Restart"] == ["always"]
    assert unit["Service"]["ExecStart"][0].split()[1] == "robot"
    assert "hilbridge-controller@%i.service" in unit["Unit"]["Before"]


def test_deploy_guide_installs_what_the_units_run() -> None:
    guide = (ROOT / "docs" / "deploy.md").read_text()
    paths = set()
    for path in UNITS.glob("*.service"):
        for line in _parse(path)["Service"].get("ExecStart", []):
            paths.add(line.split()[0])
            paths.update(w for w in line.split() if w.startswith("/etc/"))
    assert paths == {
        "/opt/hilbridge/venv/bin/hilbridge",
        "/usr/local/bin/can-up",
        "/etc/hilbridge/hilbridge.toml",
    }
    for p in paths:
        # the guide creates each: the venv, the installed script, the config file
        assert p in guide or p.rsplit("/bin/", 1)[0] in guide, p
    for unit in ("can-up@.service", "hilbridge-controller@.service", "realtime.conf"):
        assert unit in guide
