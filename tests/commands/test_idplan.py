"""``hilbridge idplan`` and the plan check at config load."""

from __future__ import annotations

import json

import pytest

from hilbridge.busload import bus_load
from hilbridge.cli import main as cli
from hilbridge.codec import Codec
from hilbridge.drives.config import DrivesConfig
from hilbridge.drives.plan import plan_messages


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = cli(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


@pytest.mark.parametrize("protocol", ["dbc", "cia402", "odrive"])
def test_plans_have_no_overlap_and_a_load(
    capsys: pytest.CaptureFixture[str], protocol: str
) -> None:
    rc, out, _ = _run(capsys, "idplan", "--drives", protocol, "--json", "--ids")
    assert rc == 0
    s = json.loads(out)
    assert 0 < s["load_1M"] < s["load_500k"] < 1
    assert s["load_500k"] == pytest.approx(2 * s["load_1M"])
    ids = s["ids"]
    if protocol == "cia402":
        assert ids["0x201"] == "FL traction (CANopen node 1) RPDO1"
        assert ids["0x77F"] == "controller (CANopen node 127) heartbeat"
        assert "0x101" not in ids  # WheelCmd is not sent with real drives
    if protocol == "odrive":
        assert ids["0x20D"] == "FL traction (ODrive node 16) Set_Input_Vel"
    assert ids["0x110"] == "DBC Position"
    assert s["bitrate"] == 500_000 and s["load"] == s["load_500k"]  # bus.bitrate by default


def test_the_bus_bit_rate_comes_from_b_or_the_config(capsys: pytest.CaptureFixture[str]) -> None:
    """python-can's -b like every command working at a bit rate (issue 13)."""
    rc, out, _ = _run(capsys, "idplan", "--json", "-b", "250000")
    s = json.loads(out)
    assert rc == 0 and s["bitrate"] == 250_000
    assert s["load"] == pytest.approx(2 * s["load_500k"])
    rc, out, _ = _run(capsys, "idplan", "--json", "--set", "bus.bitrate=1000000")
    s = json.loads(out)
    assert rc == 0 and s["bitrate"] == 1_000_000 and s["load"] == s["load_1M"]


def test_load_figures_by_hand() -> None:
    # CiA 402 at 100 Hz: per axis RPDO1 + TPDO1 (6 bytes: 34 + 48 + 13 + (81 // 4) = 115 bits
    # worst case each) every
    # tick and a 1-byte heartbeat (65 bits) every 50 ms; the controller's heartbeat too
    cfg = DrivesConfig(protocol="cia402")
    codec = Codec()
    msgs = plan_messages(cfg, codec, 100.0)
    # (+ the bit 4 pulse of the four pp steering axes: one more RPDO1 each per tick)
    drives_bps = 8 * (2 * 115 * 100 + 65 * 20) + 4 * 115 * 100 + 65 * 20
    dbc_bps = sum(
        r.bits_per_s
        for r in bus_load(
            [m for m in codec.message_info() if not m.name.startswith(("WheelCmd", "DriveStatus"))]
        ).messages
    )
    assert bus_load(msgs).bits_per_s == pytest.approx(drives_bps + dbc_bps)


def test_overlap_refused_naming_both_users(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = _run(
        capsys, "idplan", "--drives", "odrive", "--set", "drives.FL.traction.node_id=8"
    )
    assert rc == 1
    assert "0x110 is used by both DBC Position and FL traction (ODrive node 8)" in err
    rc, _, err = _run(capsys, "idplan", "--drives", "cia402", "--set", "drives.master_node_id=3")
    assert (
        rc == 1 and "controller (CANopen node 3)" in err and "FR traction (CANopen node 3)" in err
    )


def test_config_load_refuses_an_overlapping_plan(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = _run(
        capsys,
        "demo",
        "--lockstep",
        "--drives",
        "odrive",
        "--duration",
        "1",
        "--no-plot",
        "--set",
        "drives.RR.steering.node_id=52",
        "--interface",
        "virtual",
    )
    assert rc != 0
    assert "0x681 is used by both DBC Heartbeat_Controller and RR steering (ODrive node 52)" in err
