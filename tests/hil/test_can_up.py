"""hil/can-up against a fake ``ip`` (this host has no CAN), plus shellcheck where installed."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CAN_UP = ROOT / "hil" / "can-up"
FAKE_IP = Path(__file__).with_name("fake_ip.py")


@dataclass
class Rig:
    tmp: Path
    env: dict[str, str]

    def state(self) -> dict[str, dict[str, object]]:
        path = self.tmp / "state.json"
        return json.loads(path.read_text()) if path.exists() else {}

    def set_state(self, state: dict[str, dict[str, object]]) -> None:
        (self.tmp / "state.json").write_text(json.dumps(state))

    def log(self) -> list[str]:
        path = self.tmp / "ip.log"
        return path.read_text().splitlines() if path.exists() else []

    def changes(self) -> list[str]:
        """The invocations that change something (not ``show``)."""
        return [line for line in self.log() if " show " not in f" {line} "]

    def run(self, *args: str) -> subprocess.CompletedProcess[str]:
        (self.tmp / "ip.log").unlink(missing_ok=True)
        return subprocess.run(
            ["sh", str(CAN_UP), *args],
            env=self.env,
            capture_output=True,
            text=True,
            timeout=30,
        )


def _exe(path: Path, text: str) -> None:
    path.write_text(text)
    path.chmod(path.stat().st_mode | stat.S_IXUSR)


@pytest.fixture
def rig(tmp_path: Path) -> Rig:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _exe(bin_dir / "ip", f'#!/bin/sh\nexec "{sys.executable}" -I -S "{FAKE_IP}" "$@"\n')
    _exe(bin_dir / "id", '#!/bin/sh\necho "${FAKE_UID:-0}"\n')  # pretend to be root
    _exe(bin_dir / "modprobe", f'#!/bin/sh\necho "modprobe $*" >> "{tmp_path}/ip.log"\n')
    env = {
        "PATH": f"{bin_dir}:{os.environ.get('PATH', '/usr/bin:/bin')}",
        "FAKE_IP_STATE": str(tmp_path / "state.json"),
        "FAKE_IP_LOG": str(tmp_path / "ip.log"),
        "LC_ALL": "C",
    }
    return Rig(tmp_path, env)


def _can0(**kw: object) -> dict[str, dict[str, object]]:
    link = {"type": "can", "up": False, "qlen": 10, "bitrate": 125000, "restart_ms": 0}
    link["sample_point"] = "0.875"
    link.update(kw)
    return {"can0": link}


def test_configures_a_down_interface(rig: Rig) -> None:
    rig.set_state(_can0())
    res = rig.run("can0")
    assert res.returncode == 0, res.stderr
    assert "can0 up: bitrate 500000, restart-ms 100, txqueuelen 1000" in res.stdout
    assert rig.changes() == [
        "link set dev can0 type can bitrate 500000 restart-ms 100",
        "link set dev can0 txqueuelen 1000",
        "link set dev can0 up",
    ]
    link = rig.state()["can0"]
    assert (link["up"], link["bitrate"], link["restart_ms"], link["qlen"]) == (
        True,
        500000,
        100,
        1000,
    )


def test_idempotent_when_already_configured(rig: Rig) -> None:
    rig.set_state(_can0())
    assert rig.run("can0").returncode == 0
    res = rig.run("can0")
    assert res.returncode == 0, res.stderr
    assert "already up" in res.stdout
    assert rig.changes() == []


def test_reconfigures_an_up_interface_with_other_settings(rig: Rig) -> None:
    rig.set_state(_can0(up=True, bitrate=500000, restart_ms=100, qlen=1000))
    res = rig.run("--bitrate", "250000", "can0")
    assert res.returncode == 0, res.stderr
    assert rig.changes() == [
        "link set dev can0 down",  # bit timing only changes while down
        "link set dev can0 type can bitrate 250000 restart-ms 100",
        "link set dev can0 txqueuelen 1000",
        "link set dev can0 up",
    ]
    assert rig.state()["can0"]["bitrate"] == 250000


@pytest.mark.slow
def test_fd_and_back(rig: Rig) -> None:
    rig.set_state(_can0())
    assert rig.run("-d", "2000000", "can0").returncode == 0
    assert rig.changes()[0].endswith("dbitrate 2000000 fd on")
    assert rig.run("-d", "2000000", "can0").stdout.endswith("txqueuelen 1000\n")
    assert rig.changes() == []
    assert rig.run("can0").returncode == 0
    assert rig.changes()[1].endswith("restart-ms 100 fd off")


def test_missing_interface_explains_the_overlay(rig: Rig) -> None:
    res = rig.run("can0")
    assert res.returncode == 1
    assert "no interface can0" in res.stderr and "dtoverlay=mcp2515" in res.stderr


def test_driver_refusal_is_reported(rig: Rig) -> None:
    rig.set_state(_can0())
    res = rig.run("--bitrate", "300000", "can0")  # 8 MHz / 300 kbit/s is not whole
    assert res.returncode == 1
    assert "driver refused" in res.stderr
    assert not rig.state()["can0"]["up"]


def test_vcan_is_created_once(rig: Rig) -> None:
    res = rig.run("--vcan")
    assert res.returncode == 0, res.stderr
    changes = rig.changes()
    assert "link add dev vcan0 type vcan" in changes
    assert changes[-1] == "link set dev vcan0 up"
    if not Path("/sys/module/vcan").is_dir():
        assert changes[0] == "modprobe vcan"
    assert rig.state()["vcan0"]["up"] is True
    res = rig.run("--vcan")
    assert res.returncode == 0 and rig.changes() == []
    res = rig.run("--down", "vcan0")
    assert res.returncode == 0 and rig.changes() == ["link delete dev vcan0"]
    assert rig.state() == {}


def test_vcan_name_implies_vcan_mode(rig: Rig) -> None:
    res = rig.run("vcan1")
    assert res.returncode == 0, res.stderr
    assert "link add dev vcan1 type vcan" in rig.changes()


def test_vcan_type_under_another_name_is_refused(rig: Rig) -> None:
    rig.set_state({"bench0": {"type": "vcan", "up": True, "qlen": 1000}})
    res = rig.run("bench0")
    assert res.returncode == 1 and "--vcan" in res.stderr
    assert rig.run("--vcan", "bench0").returncode == 0
    assert rig.changes() == []


def test_down_real_can(rig: Rig) -> None:
    rig.set_state(_can0(up=True))
    assert rig.run("--down").returncode == 0
    assert rig.changes() == ["link set dev can0 down"]
    assert rig.run("--down", "can9").returncode == 0  # nothing to do


def test_dry_run_changes_nothing(rig: Rig) -> None:
    rig.set_state(_can0())
    res = rig.run("--dry-run", "can0")
    assert res.returncode == 0
    assert "ip link set dev can0 type can bitrate 500000 restart-ms 100" in res.stdout
    assert rig.changes() == [] and rig.state() == _can0()


def test_needs_root(rig: Rig) -> None:
    rig.set_state(_can0())
    rig.env["FAKE_UID"] = "1000"
    res = rig.run("can0")
    assert res.returncode == 1 and "needs root" in res.stderr
    assert rig.changes() == []


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["-b", "fast"], "bitrate must be"),
        (["-b", "2000000"], "bitrate must be"),
        (["-q", "0"], "txqueuelen"),
        (["-r", "-5"], "restart-ms must be"),
        (["-r"], "needs a value"),
        (["-s", "87.5"], "sample-point"),
        (["-d", "1000"], "dbitrate"),
        (["can0", "can1"], "more than one interface"),
        (["can0;reboot"], "bad interface name"),
        (["--frobnicate"], "unknown option"),
    ],
)
def test_usage_errors(rig: Rig, args: list[str], words: str) -> None:
    res = rig.run(*args)
    assert res.returncode == 2
    assert words in res.stderr
    assert rig.log() == []  # nothing was touched


@pytest.mark.skipif(shutil.which("shellcheck") is None, reason="shellcheck not installed")
def test_shellcheck() -> None:
    res = subprocess.run(
        ["shellcheck", "--shell=sh", str(CAN_UP)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stdout + res.stderr


def test_is_executable() -> None:
    assert os.access(CAN_UP, os.X_OK)
    assert CAN_UP.read_text().startswith("#!/bin/sh\n")


@pytest.mark.vcan
@pytest.mark.skipif(os.geteuid() != 0, reason="creating a vcan interface needs root")
def test_real_vcan_up_idempotent_down() -> None:
    """On a kernel with vcan (hil/with-vcan): the real `ip`, not the fake."""
    iface = "vcan7"

    def can_up(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["sh", str(CAN_UP), *args], capture_output=True, text=True, timeout=60
        )

    def show() -> str:
        return subprocess.run(
            ["ip", "-details", "link", "show", "dev", iface], capture_output=True, text=True
        ).stdout

    try:
        res = can_up("--txqueuelen", "500", iface)
        assert res.returncode == 0, res.stderr
        first = show()
        assert ",UP" in first and "qlen 500" in first and "vcan" in first
        res = can_up("--txqueuelen", "500", iface)
        assert res.returncode == 0, res.stderr
        assert show() == first  # nothing changed
        res = can_up("--down", iface)
        assert res.returncode == 0, res.stderr
        assert not Path(f"/sys/class/net/{iface}").exists()
    finally:
        subprocess.run(["ip", "link", "delete", "dev", iface], capture_output=True)


def test_interface_names_up_to_15_characters(rig: Rig) -> None:
    # Linux takes 15 characters (IFNAMSIZ 16 with the NUL); one more is a usage error
    res = rig.run("vcan" + "x" * 11)
    assert res.returncode == 0, res.stderr
    res = rig.run("vcan" + "x" * 12)
    assert res.returncode == 2 and "bad interface name" in res.stderr


@pytest.mark.parametrize("value", ["0.8x", "0.", "0.8.7"])
def test_sample_point_must_be_digits(rig: Rig, value: str) -> None:
    rig.set_state(_can0())
    res = rig.run("-s", value)
    assert res.returncode == 2 and "sample-point" in res.stderr
    assert rig.log() == []
