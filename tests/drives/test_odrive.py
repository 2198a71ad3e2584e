"""ODrive CANSimple: the DBC through cantools, start-up of eight axes, faults, the watchdog."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import can
import cantools
import pytest
from drives_harness import Loop

from hilbridge.codec.odrive import DEFAULT_NODE_IDS, OdriveCodec, dbc_text
from hilbridge.core.drive import DriveParams
from hilbridge.drives.config import DrivesConfig
from hilbridge.idplan import IdUse, check

REPO = Path(__file__).resolve().parents[2]
DBC = REPO / "dbc" / "odrive-cansimple.dbc"
WHEELS = ((1.0, 0.3), (1.0, 0.3), (1.0, -0.3), (1.0, -0.3))


def test_checked_in_dbc_is_the_generated_one_and_loads_strictly() -> None:
    assert DBC.read_text() == dbc_text(DEFAULT_NODE_IDS)
    db = cantools.database.load_file(str(DBC), strict=True)
    assert len(db.messages) == 8 * 10
    hb = db.get_message_by_name("Node16_Heartbeat")
    assert hb.frame_id == 16 << 5 | 0x001 == 0x201
    ids = {m.name: m.frame_id for m in db.messages}
    # the command IDs of firmware 0.6 (odrive_can can_simple_messages.hpp)
    for cmd, name in [
        (0x007, "Set_Axis_State"),
        (0x009, "Get_Encoder_Estimates"),
        (0x00B, "Set_Controller_Mode"),
        (0x00C, "Set_Input_Pos"),
        (0x00D, "Set_Input_Vel"),
        (0x018, "Clear_Errors"),
    ]:
        assert ids[f"Node17_{name}"] == 17 << 5 | cmd


def test_frames_by_hand() -> None:
    c = OdriveCodec()
    m = c.encode(0x10, "Set_Input_Vel", Input_Vel=2.5, Input_Torque_FF=-1.0)
    # float32 little-endian: 2.5 = 0x40200000, -1.0 = 0xBF800000
    assert m.arbitration_id == 0x20D and bytes(m.data) == bytes.fromhex("00002040000080bf")
    m = c.encode(0x11, "Set_Input_Pos", Input_Pos=-0.5, Vel_FF=1.0, Torque_FF=-0.002)
    assert bytes(m.data) == bytes.fromhex("000000bfe803feff")
    hb = can.Message(
        arbitration_id=0x221, data=bytes.fromhex("0000000108000000"), is_extended_id=False
    )
    f = c.decode(hb)
    assert f is not None and f.node_id == 17 and f.command == "Heartbeat"
    assert f.signals["Axis_Error"] == 0x01000000 and f.signals["Axis_State"] == 8
    assert c.encode(0x10, "Set_Input_Vel", Input_Vel=math.nan).data[:4] == bytes(4)
    bad = can.Message(arbitration_id=0x221, data=b"\x00", is_extended_id=False)
    assert c.decode(bad) is None and c.rejected == 1
    assert OdriveCodec([3, 40]).frame_ids() >= {3 << 5 | 1, 40 << 5 | 0x00D}


def test_id_plan_with_the_dbc() -> None:
    from hilbridge.codec import Codec
    from hilbridge.drives.odrive import OdriveDrives

    drives = OdriveDrives(DrivesConfig(protocol="odrive"), lambda m: None)
    dbc = [IdUse(m.frame_id, f"DBC {m.name}") for m in Codec().db.messages]
    owner = check(dbc + drives.id_uses())
    assert owner[0x201] == "FL traction (ODrive node 16) Heartbeat"


def test_eight_axes_start_and_follow(make_bus: Callable[[], can.BusABC]) -> None:
    loop = Loop(make_bus, DrivesConfig(protocol="odrive"))
    took = loop.until(lambda: loop.drives.ready, 1.0)
    assert took < 0.2, took
    assert all(a.phase == "ready" for a in loop.drives.axes)
    loop.run(150, WHEELS)
    fb = loop.drives.feedback()
    assert [f.ready for f in fb] == [True] * 8
    assert fb[0].value == pytest.approx(1.0, abs=0.01)  # FL traction m/s, from the twin
    assert fb[1].value == pytest.approx(0.3, abs=0.01) and fb[5].value == pytest.approx(
        -0.3, abs=0.01
    )
    assert [m.speed for m in loop.models] == pytest.approx([1.0] * 4, abs=0.01)
    assert loop.faults == [] and loop.unhandled == 0


@pytest.mark.parametrize(
    ("fault", "kind", "limit_ms"),
    [
        ("axis_error", "axis_error", 50),  # the next heartbeat (50 ms)
        ("power_cycle", "left_enabled", 50),
        ("silent", "heartbeat", 150 + 50 + 10),  # heartbeat_loss_ms after the last one
    ],
)
def test_injected_fault_is_reported(
    make_bus: Callable[[], can.BusABC], fault: str, kind: str, limit_ms: float
) -> None:
    loop = Loop(make_bus, DrivesConfig(protocol="odrive"))
    loop.until(lambda: loop.drives.ready, 1.0)
    loop.run(50, WHEELS)
    loop.twin.inject(fault, "RL", "steering")
    took = loop.until(lambda: bool(loop.faults), 1.0, WHEELS)
    assert took <= limit_ms / 1000 + 1e-9, took
    f = loop.faults[0]
    assert f.kind == kind and f.axis == "RL steering (node 21)"
    assert not loop.drives.ready
    if fault == "power_cycle":
        # not re-armed silently: the axis stays IDLE while the controller runs on
        loop.run(100, WHEELS)
        assert loop.twin.axes[5].state == 1 and not loop.drives.ready
        loop.drives.recover(loop.t)  # explicit recovery re-arms it
        assert loop.until(lambda: loop.drives.ready, 1.0, WHEELS) < 0.2


def test_quick_stop_ramps_every_wheel_down(make_bus: Callable[[], can.BusABC]) -> None:
    loop = Loop(make_bus, DrivesConfig(protocol="odrive"))
    loop.until(lambda: loop.drives.ready, 1.0)
    loop.run(100, WHEELS)
    loop.drives.quick_stop(loop.t)
    took = loop.until(lambda: all(abs(m.speed) < 1e-6 for m in loop.models), 2.0, WHEELS)
    assert took < 1.0
    assert not loop.drives.ready


def test_dead_controller_stops_the_wheels_by_watchdog(make_bus: Callable[[], can.BusABC]) -> None:
    cfg = DrivesConfig(protocol="odrive", consumer_ms=100)
    drive = DriveParams(brake_decel=5.0)
    loop = Loop(make_bus, cfg, drive=drive)
    loop.until(lambda: loop.drives.ready, 1.0)
    loop.run(100, WHEELS)
    loop.killed = True  # kill -9: not one more frame from the controller
    took = loop.until(lambda: all(abs(m.speed) < 1e-6 for m in loop.models), 2.0)
    # watchdog 0.1 s after the last frame (one tick before the kill), then a 1 m/s at
    # 5 m/s^2 = 0.2 s ramp; the twin sees the expiry on its next tick
    assert 0.3 - 0.01 - 1e-9 <= took <= 0.3 + 0.01 + 1e-9, took
    assert loop.twin.watchdog_trips == 8
    assert all(a.error & 0x01000000 for a in loop.twin.axes)


def test_enabled_axes_are_fed_while_nothing_is_commanded(
    make_bus: Callable[[], can.BusABC],
) -> None:
    """INIT: the axes are ready but the controller commands nothing until the first
    position; their watchdogs must not expire meanwhile (a slow start-up: some axes ready
    long before the last one)."""
    cfg = DrivesConfig(protocol="odrive", consumer_ms=100)
    loop = Loop(make_bus, cfg)
    loop.until(lambda: loop.drives.ready, 2.0)
    t0 = loop.t
    while loop.t - t0 < 1.0:  # one second of ticks without a command
        loop._drain(loop.bus_c, loop.drives.handle)
        loop.drives.tick(loop.t)
        loop._drain(loop.bus_r, loop.twin.handle)
        for m in loop.models:
            m.advance(loop.t, loop.dt)
        loop.t = round(loop.t + loop.dt, 9)
        loop.twin.tick(loop.t)
    assert loop.twin.watchdog_trips == 0 and loop.drives.ready
    assert loop.drives.poll_faults() == []
    assert [m.angle for m in loop.models] == pytest.approx([0.0] * 4)  # steering held
