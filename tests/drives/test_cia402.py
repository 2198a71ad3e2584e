"""CiA 402 over canopen: interop with canopen's RemoteNode, start-up of eight axes, faults."""

from __future__ import annotations

import math
import struct
import threading
from collections.abc import Callable

import can
import canopen
import pytest
from drives_harness import Loop

from hilbridge.core.drive import DriveParams, DriveUnitModel
from hilbridge.drives.cia402 import Cia402Twin, default_eds_path
from hilbridge.drives.config import AxisConfig, DrivesConfig, WheelConfig
from hilbridge.drives.units import AxisScaling

WHEELS = ((1.0, 0.3), (1.0, 0.3), (1.0, -0.3), (1.0, -0.3))


def test_eds_loads_with_the_objects_the_issue_names() -> None:
    od = canopen.import_od(str(default_eds_path()), node_id=3)
    for index in (
        0x1016,
        0x1017,
        0x1018,
        0x1400,
        0x1600,
        0x1800,
        0x1A00,
        0x6007,
        0x6040,
        0x6041,
        0x605A,
        0x6060,
        0x6083,
        0x6084,
        0x6085,
        0x607A,
        0x607D,
        0x6098,
        0x60FF,
        0x6502,
    ):
        assert index in od, hex(index)
    assert od[0x1400][1].default == 0x203 and od[0x1800][1].default == 0x183
    assert od[0x6502].default & 0x1A5 == 0x1A5  # pp, pv, homing, csp, csv


def test_canopen_remote_node_reads_identity_and_statusword(
    make_bus: Callable[[], can.BusABC],
) -> None:
    """A client this project did not write: canopen's own RemoteNode, by SDO."""
    bus_twin, bus_client = make_bus(), make_bus()
    cfg = DrivesConfig(protocol="cia402")
    models = [DriveUnitModel(DriveParams(), 0.01) for _ in range(4)]
    twin = Cia402Twin(cfg, bus_twin.send, models)
    twin.tick(0.0)  # power-on: boot-up
    stop = threading.Event()

    def serve() -> None:  # the twin's loop: its endpoint's frames into handle()
        while not stop.is_set():
            msg = bus_twin.recv(0.01)
            if msg is not None:
                twin.handle(msg, 0.0)

    server = threading.Thread(target=serve, daemon=True)
    server.start()
    network = canopen.Network(bus_client)  # canopen's own client: given the bus
    notifier = can.Notifier(bus_client, [canopen.network.MessageListener(network)], 0.01)
    try:
        node = network.add_node(3, str(default_eds_path()))
        assert node.sdo[0x1018][2].raw == 0x402  # product code
        assert node.sdo[0x1018][1].raw == 0  # vendor
        assert node.sdo[0x6041].raw == 0x0040  # SWITCH ON DISABLED after boot
        assert node.sdo[0x1008].raw == "hilbridge-cia402"
        node.sdo[0x6060].raw = 3
        assert node.sdo[0x6060].raw == 3
        with pytest.raises(canopen.SdoAbortedError) as info:
            node.sdo[0x6041].raw = 1  # read-only
        assert info.value.code == 0x06010002
    finally:
        notifier.stop()
        stop.set()
        server.join(2)


def test_eight_axes_start_and_follow(make_bus: Callable[[], can.BusABC]) -> None:
    loop = Loop(make_bus, DrivesConfig(protocol="cia402"))
    took = loop.until(lambda: loop.drives.ready, 2.0)
    assert took < 0.5, (took, [a.startup.error for a in loop.drives.axes], loop.faults)
    assert all(ax.dev.enabled for ax in loop.twin.axes)
    loop.run(150, WHEELS)
    fb = loop.drives.feedback()
    assert all(f.ready and f.state == "OPERATION ENABLED" for f in fb)
    assert fb[0].value == pytest.approx(1.0, abs=0.02)
    assert fb[1].value == pytest.approx(0.3, abs=0.01)
    assert [m.speed for m in loop.models] == pytest.approx([1.0] * 4, abs=0.02)
    assert [m.angle for m in loop.models] == pytest.approx([0.3, 0.3, -0.3, -0.3], abs=0.002)
    # what the job wrote, read back from the twin's object dictionary
    node = loop.twin.axes[0].node
    assert int.from_bytes(node.get_data(0x1016, 1), "little") == (0x7F << 16) | 150
    assert int.from_bytes(node.get_data(0x6007, 0), "little") == 3
    assert loop.faults == [] and loop.unhandled == 0


@pytest.mark.parametrize("speed_unit", ["auto", "rpm"])
def test_controller_and_twin_agree_on_the_velocity_unit(
    make_bus: Callable[[], can.BusABC], speed_unit: str
) -> None:
    """The RPDO's 0x60FF, the twin's wheel command, the TPDO's 0x606C and the ramps: one unit.

    Default (auto) is counts/s (1 m/s = 65189.86 counts/s with gear 10, radius 0.1 m, 4096
    counts); rpm (954.93 rpm per m/s) is the option for drives that take rpm.
    """
    trac = AxisScaling(gear_ratio=10.0, wheel_radius=0.1, speed_unit=speed_unit)  # type: ignore[arg-type]
    wheel = WheelConfig(traction=AxisConfig(0, trac))
    # (SDO timeout generous for a loaded machine: the SDO job's timeouts are wall-clock)
    cfg = DrivesConfig(
        protocol="cia402", FL=wheel, FR=wheel, RL=wheel, RR=wheel, sdo_timeout=3.0, sdo_retries=3
    )
    loop = Loop(make_bus, cfg)
    assert loop.until(lambda: loop.drives.ready, 2.0) < 2.0, loop.faults
    v = 1.2345
    loop.run(150, [(v, 0.1)] * 4)
    per_ms = 10.0 / (2 * math.pi * 0.1) * (60.0 if speed_unit == "rpm" else 4096.0)
    raw = round(v * per_ms)  # 80477 counts/s or 1179 rpm
    assert raw == (1179 if speed_unit == "rpm" else 80477)
    for i, t in enumerate(loop.twin.axes[0::2]):
        assert t.target == raw  # what the controller's RPDO carried
        speed, _, enabled = loop.twin.setpoint(i)
        assert enabled and speed == pytest.approx(raw / per_ms, rel=1e-12)  # the twin's reading
    assert [m.speed for m in loop.models] == pytest.approx([raw / per_ms] * 4, abs=1e-6)
    # the controller reads the twin's 0x606C back in the same unit (within one raw step)
    fb = loop.drives.feedback()[0::2]
    assert [f.value for f in fb] == pytest.approx([raw / per_ms] * 4, abs=1.0 / per_ms)
    # the ramps the controller wrote, in the twin's object dictionary: 6 / 6 / 10 m/s^2
    node = loop.twin.axes[0].node
    ramps = [int.from_bytes(node.get_data(i, 0), "little") for i in (0x6083, 0x6084, 0x6085)]
    assert ramps == [round(6 * per_ms), round(6 * per_ms), round(10 * per_ms)]
    steer = [int.from_bytes(loop.twin.axes[1].node.get_data(0x6085, 0), "little")]
    assert steer == [round(10 * 50 * 4096 / (2 * math.pi))]  # 10 rad/s^2 in counts/s^2


@pytest.mark.parametrize(
    ("fault", "kind"),
    [
        ("emcy", "emcy"),
        ("fault_bit", "fault_bit"),
        ("power_cycle", "power_cycle"),
        ("silent", "heartbeat"),
    ],
)
def test_injected_fault_is_reported(
    make_bus: Callable[[], can.BusABC], fault: str, kind: str
) -> None:
    loop = Loop(make_bus, DrivesConfig(protocol="cia402"))
    loop.until(lambda: loop.drives.ready, 2.0)
    loop.run(30, WHEELS)
    loop.twin.inject(fault, "FR", "traction", loop.t)
    took = loop.until(lambda: bool(loop.faults), 1.0, WHEELS)
    limit = 0.15 + 0.05 + 0.02 if fault == "silent" else 0.02
    assert took <= limit + 1e-9, (took, loop.faults)
    assert loop.faults[0].kind == kind and loop.faults[0].axis == "FR traction (node 3)"
    assert not loop.drives.ready
    if fault == "power_cycle":
        loop.run(100, WHEELS)  # not re-enabled silently
        assert loop.twin.axes[2].dev.state.value == "SWITCH ON DISABLED"
        loop.drives.recover(loop.t)
        assert loop.until(lambda: loop.drives.ready, 2.0, WHEELS) < 0.5


def test_sdo_timeout_is_one_error_naming_node_and_object(
    make_bus: Callable[[], can.BusABC],
) -> None:
    # (timeouts generous for a loaded machine: only the silent node may time out)
    loop = Loop(make_bus, DrivesConfig(protocol="cia402", sdo_timeout=0.5, sdo_retries=1))
    loop.twin.inject("no_sdo", "RR", "steering")
    loop.until(lambda: bool(loop.faults), 5.0)
    assert [(f.kind, f.axis) for f in loop.faults] == [("startup", "RR steering (node 8)")]
    assert "node 8: No SDO response received reading 0x1018:01" in loop.faults[0].detail


def test_dead_controller_stops_every_wheel(make_bus: Callable[[], can.BusABC]) -> None:
    loop = Loop(make_bus, DrivesConfig(protocol="cia402", consumer_ms=100))
    loop.until(lambda: loop.drives.ready, 2.0)
    loop.run(100, WHEELS)
    loop.killed = True
    took = loop.until(lambda: all(abs(m.speed) < 1e-9 for m in loop.models), 2.0)
    # consumer 0.1 s after the last controller heartbeat (sent every 50 ms), then 1 m/s
    # at brake_decel 5 m/s^2 = 0.2 s
    assert 0.2 <= took <= 0.1 + 0.05 + 0.2 + 0.02, took
    assert loop.twin.consumer_trips == 8
    assert all(ax.dev.state.value == "QUICK STOP ACTIVE" for ax in loop.twin.axes)


def test_cyclic_modes_follow_on_sync(make_bus: Callable[[], can.BusABC]) -> None:
    """csv 9 / csp 8 with synchronous PDOs: set-points take effect at the controller's SYNC."""
    cfg = DrivesConfig(protocol="cia402", cyclic=True)
    loop = Loop(make_bus, cfg)
    tap = loop.bus_r  # the twin's bus also sees the controller's frames
    took = loop.until(lambda: loop.drives.ready, 2.0)
    assert took < 0.5, (took, [a.startup.error for a in loop.drives.axes], loop.faults)
    for ax in loop.twin.axes:
        mode = int.from_bytes(ax.node.get_data(0x6060, 0), "little", signed=True)
        assert mode == (9 if ax.kind == "traction" else 8)
        assert ax.node.rpdo[1].trans_type == 1 and ax.node.tpdo[1].trans_type == 1
    loop.run(150, WHEELS)
    assert [m.speed for m in loop.models] == pytest.approx([1.0] * 4, abs=0.02)
    assert [m.angle for m in loop.models] == pytest.approx([0.3, 0.3, -0.3, -0.3], abs=0.002)
    assert loop.faults == [] and loop.unhandled == 0
    # by hand: an RPDO alone changes nothing and is not answered; the SYNC applies it
    while tap.recv(0) is not None:
        pass
    fl = loop.twin.axes[0]
    before = fl.target
    rpdo = can.Message(
        arbitration_id=0x201, data=struct.pack("<Hi", 0x0F, 123), is_extended_id=False
    )
    loop.bus_c.send(rpdo)
    loop._drain(loop.bus_r, loop.twin.handle)
    assert fl.target == before
    sent: list[can.Message] = []
    loop.twin.network._send_frame = sent.append  # the twin's endpoint
    loop.bus_c.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))
    loop._drain(loop.bus_r, loop.twin.handle)
    assert fl.target == 123
    assert sorted(m.arbitration_id for m in sent) == [0x181 + i for i in range(8)]  # one TPDO each


def test_cyclic_controller_sends_sync_after_each_tick(make_bus: Callable[[], can.BusABC]) -> None:
    loop = Loop(make_bus, DrivesConfig(protocol="cia402", cyclic=True))
    loop.until(lambda: loop.drives.ready, 2.0)
    frames: list[can.Message] = []
    loop.drives.network._send_frame = frames.append  # the adapter's endpoint
    loop.drives.command(loop.t, WHEELS)
    ids = [m.arbitration_id for m in frames]
    assert ids == [0x201 + i for i in range(8)] + [0x080]  # csp: no bit-4 pulse, then SYNC
    assert frames[-1].dlc == 0
    # the profile modes send no SYNC at all
    loop2 = Loop(make_bus, DrivesConfig(protocol="cia402"))
    loop2.until(lambda: loop2.drives.ready, 2.0)
    frames2: list[can.Message] = []
    loop2.drives.network._send_frame = frames2.append
    loop2.drives.command(loop2.t, WHEELS)
    loop2.drives.tick(loop2.t + 1.0)
    assert 0x080 not in [m.arbitration_id for m in frames2]


def test_pp_wheel_command_is_complete_with_the_new_angle(
    make_bus: Callable[[], can.BusABC],
) -> None:
    """As the robot does: after each frame, the wheels whose command is complete are taken;
    in profile position that is after bit 4 high, with the tick's new angle (not after the
    low half of the pulse, with the previous one)."""
    loop = Loop(make_bus, DrivesConfig(protocol="cia402"))
    loop.until(lambda: loop.drives.ready, 2.0)
    loop.run(5, WHEELS)
    loop.twin.take_setpoints()
    new = ((1.0, 0.2), (1.0, 0.2), (1.0, -0.2), (1.0, -0.2))
    loop.drives.command(loop.t, new)
    taken = {}
    while (msg := loop.bus_r.recv(0)) is not None:
        loop.twin.handle(msg, loop.t)
        for unit in loop.twin.take_setpoints():
            taken[unit] = loop.twin.setpoint(unit)
    assert sorted(taken) == [0, 1, 2, 3]
    for unit, (speed, angle, enabled) in taken.items():
        assert enabled and speed == pytest.approx(1.0, abs=2e-3)
        assert angle == pytest.approx(new[unit][1], abs=1e-4), unit
