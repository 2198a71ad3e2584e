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


# --------------------------------------------------------------------------- hardening
# `systemd-analyze security --offline=yes`: the controller unit's exposure, systemd's own
# figure, for the unit as docs/deploy.md installs it (the real-time drop-in included). It
# was 5.3 before hardening; issue 17 asks for <= 2.0 with the CAN interface still reachable.
# That the hardened unit still runs (READY, watchdog, SCHED_FIFO 40 from the drop-in, mlock)
# is shown on the emulated arm64 board (tests/arm64/).

EXPOSURE_LIMIT = 2.0


def _exposure(root: Path, unit: str = "hilbridge-controller@can0.service") -> tuple[float, str]:
    """systemd's overall exposure figure for ``unit`` under ``root``, and its whole table."""
    res = subprocess.run(
        ["systemd-analyze", "security", "--offline=yes", f"--root={root}", "--no-pager", unit],
        capture_output=True,
        text=True,
        timeout=120,
    )
    m = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", res.stdout)
    assert m, f"no exposure figure in systemd-analyze's output:\n{res.stdout}\n{res.stderr}"
    return float(m.group(1)), res.stdout


@needs_systemd
def test_controller_exposure_at_most_2(tmp_path: Path) -> None:
    value, table = _exposure(_root(tmp_path))
    print(f"\nsystemd-analyze security --offline=yes: controller exposure {value}")
    assert value <= EXPOSURE_LIMIT, table


@needs_systemd
def test_exposure_check_can_fail(tmp_path: Path) -> None:
    # the same unit without its capability, system-call and user restrictions scores worse
    # than the limit: the figure read above is the unit's, not a constant
    units = tmp_path / "units"
    shutil.copytree(UNITS, units)
    path = units / "hilbridge-controller@.service"
    dropped = ("CapabilityBoundingSet=", "SystemCallFilter=", "PrivateUsers=")
    lines = path.read_text().splitlines(keepends=True)
    path.write_text("".join(line for line in lines if not line.startswith(dropped)))
    value, _ = _exposure(_root(tmp_path, units))
    assert value > EXPOSURE_LIMIT


def test_hardening_keeps_can_reachable() -> None:
    service = _parse(UNITS / "hilbridge-controller@.service")["Service"]
    assert "PrivateNetwork" not in service  # the CAN interface is in the host's namespace
    families = " ".join(service["RestrictAddressFamilies"]).split()
    assert {"AF_CAN", "AF_UNIX"} <= set(families)  # CAN raw socket, the notify socket
    assert not any(f.startswith("~") for f in families)  # an allow list
    # no capability at all: the drop-in's scheduling is applied by systemd, not the program
    assert service["CapabilityBoundingSet"] == [""]


def _syscalls(*names: str) -> set[str]:
    """The system calls of filter ``names`` (groups like @system-service expanded)."""
    out: set[str] = set()
    for name in names:
        if not name.startswith("@"):
            out.add(name)
            continue
        res = subprocess.run(
            ["systemd-analyze", "syscall-filter", "--no-pager", name],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        )
        # "@group", "    # comment", then one call or @subgroup a line
        for line in res.stdout.splitlines()[1:]:
            word = line.strip()
            if word.startswith("@"):
                out |= _syscalls(word)
            elif re.fullmatch(r"[a-z0-9_]+", word):
                out.add(word)
    return out


@needs_systemd
def test_system_call_filter_keeps_what_the_controller_uses() -> None:
    service = _parse(UNITS / "hilbridge-controller@.service")["Service"]
    allowed: set[str] = set()
    denied: set[str] = set()
    for entry in service["SystemCallFilter"]:
        if entry.startswith("~"):
            denied |= _syscalls(*entry[1:].split())
        else:
            allowed |= _syscalls(*entry.split())
    usable = allowed - denied
    # mlockall ([timing] mlock with the drop-in's LimitMEMLOCK), sockets, the notify socket
    for call in ("mlockall", "socket", "bind", "sendmsg", "recvmsg", "sendto", "ppoll"):
        assert call in usable, call
    # raising its own priority or affinity is the drop-in's job (systemd, before exec)
    for call in ("sched_setscheduler", "sched_setaffinity", "setrlimit"):
        assert call not in usable, call
