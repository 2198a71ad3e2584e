"""CiA 402 adapter and twin, object by object and frame by frame (issue 16).

CiA 301 facts: COB-IDs NMT 0x000, SYNC 0x080, EMCY 0x080 + n, TPDO1 0x180 + n, RPDO1
0x200 + n, SDO 0x580 + n (server to client) / 0x600 + n, heartbeat 0x700 + n (one byte: 0x00
boot-up, 0x04 stopped, 0x05 operational, 0x7F pre-operational); NMT commands 0x01 start,
0x02 stop, 0x80 enter pre-operational, 0x81 reset node, 0x82 reset communication; consumer
heartbeat 0x1016:n = node ID << 16 | time (ms); EMCY error code 0x0000 = error reset / no
error. CiA 402: 0x6060 modes 1 pp, 3 pv, 6 homing, 8 csp, 9 csv; 0x6007 3 = quick stop.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from pathlib import Path

import can
import pytest
from drives_harness import Loop

from hilbridge.core.drive import DriveParams, DriveUnitModel
from hilbridge.drives.base import Traffic
from hilbridge.drives.cia402 import (
    Cia402Drives,
    Cia402Twin,
    EndpointNetwork,
    default_eds_path,
)
from hilbridge.drives.config import AxisConfig, DrivesConfig, WheelConfig
from hilbridge.idplan import canopen_network_ids, canopen_node_ids

REPO = Path(__file__).resolve().parents[2]
NODES = list(range(1, 9))  # FL traction, FL steering, ..., RR steering
NAMES = [
    f"{u} {k} (node {n})"
    for (u, k), n in zip(
        [(u, k) for u in ("FL", "FR", "RL", "RR") for k in ("traction", "steering")],
        NODES,
        strict=True,
    )
]


def _drives(**cfg: object) -> Cia402Drives:
    d = Cia402Drives(DrivesConfig(protocol="cia402", **cfg), lambda m: None)  # type: ignore[arg-type]
    return d


def _custom() -> DrivesConfig:
    wheel = WheelConfig(AxisConfig(20), AxisConfig(21))
    return DrivesConfig(
        protocol="cia402",
        FR=wheel,
        master_node_id=100,
        master_heartbeat_ms=40,
        drive_heartbeat_ms=30,
        consumer_ms=120,
        heartbeat_loss_ms=90,
    )


CUSTOM_NODES = [1, 2, 20, 21, 5, 6, 7, 8]


def test_ids_of_the_adapter() -> None:
    d = Cia402Drives(_custom(), lambda m: None)
    try:
        n = CUSTOM_NODES
        # EMCY, TPDO1, SDO responses and heartbeats of its nodes; nothing else
        assert d.receive_ids() == {b + i for i in n for b in (0x080, 0x180, 0x580, 0x700)}
        assert d.sent_ids() == {0x000, 0x080, 0x700 + 100} | {
            b + i for i in n for b in (0x200, 0x600)
        }
        assert d.setpoint_ids() == {0x200 + i: (k // 2, f"RPDO1 node {i}") for k, i in enumerate(n)}
        want = canopen_network_ids() + canopen_node_ids(100, "controller")
        for (u, kind), i in zip(
            [(u, k) for u in ("FL", "FR", "RL", "RR") for k in ("traction", "steering")],
            n,
            strict=True,
        ):
            want += canopen_node_ids(i, f"{u} {kind}")
        assert d.id_uses() == want
    finally:
        d.close()


@pytest.mark.parametrize("cyclic", [False, True])
def test_traffic_of_the_plan(cyclic: bool) -> None:
    cfg = _custom()
    from dataclasses import replace

    cfg = replace(cfg, cyclic=cyclic)
    d = Cia402Drives(cfg, lambda m: None)
    try:
        want = [Traffic("NMT heartbeat controller", 0x700 + 100, 1, 40, 0, False)]
        if cyclic:
            want.append(Traffic("SYNC", 0x080, 0, 0, 1, False))
        for k, i in enumerate(CUSTOM_NODES):
            if k % 2 == 1 and not cyclic:  # profile position: the bit 4 pulse, low then high
                want.append(Traffic(f"RPDO1 node {i} (bit 4 low)", 0x200 + i, 6, 0, 1, False))
            want += [
                Traffic(f"RPDO1 node {i}", 0x200 + i, 6, 0, 1, False),
                Traffic(f"TPDO1 node {i}", 0x180 + i, 6, 0, 1, False),
                Traffic(f"heartbeat node {i}", 0x700 + i, 1, 30, 0, False),
            ]
        assert d.traffic(100.0) == want
    finally:
        d.close()


def test_twin_ids() -> None:
    models = [DriveUnitModel(DriveParams(), 0.01) for _ in range(4)]
    twin = Cia402Twin(_custom(), lambda m: None, models)
    assert twin.receive_ids() == {0x000, 0x080, 0x700 + 100} | {
        b + i for i in CUSTOM_NODES for b in (0x200, 0x600)
    }


def test_endpoint_network_frames() -> None:
    sent: list[can.Message] = []
    net = EndpointNetwork(sent.append)
    net.send_message(0x7FF, bytearray(b"\x01\x02"))
    net.send_message(0x800, b"\x03")
    net.send_message(0x701, b"", remote=True)
    got = [(m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_remote_frame) for m in sent]
    assert got == [
        (0x7FF, b"\x01\x02", False, False),
        (0x800, b"\x03", True, False),  # beyond 11 bits: an extended frame
        (0x701, b"", False, True),
    ]
    assert all(type(m.data) is bytearray or isinstance(m.data, bytes | bytearray) for m in sent)
    task = net.send_periodic(0x123, b"\x00", 0.1)  # refused quietly: nothing sent, ever
    task.update(b"\x01")
    task.stop()
    assert len(sent) == 3


def test_default_eds_path(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("HILBRIDGE_EDS", raising=False)
    path = default_eds_path()
    assert path.name == "hilbridge-cia402.eds" and path.exists()
    assert path.read_bytes() == (REPO / "dbc" / "hilbridge-cia402.eds").read_bytes()
    mine = tmp_path / "mine.eds"
    monkeypatch.setenv("HILBRIDGE_EDS", str(mine))
    assert default_eds_path() == mine
    monkeypatch.setenv("HILBRIDGE_EDS", "")
    assert default_eds_path() == path  # empty: not set


# ------------------------------------------------- a running adapter, frames fed by hand


def _running(**cfg: object) -> tuple[Cia402Drives, list[can.Message]]:
    """Eight axes taken as started at t = 1.0 (a re-run's drives: assume_ready)."""
    sent: list[can.Message] = []
    d = Cia402Drives(DrivesConfig(protocol="cia402", **cfg), sent.append)  # type: ignore[arg-type]
    d.assume_ready(1.0)
    return d, sent


def _frame(cob: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=cob, data=data, is_extended_id=False)


def _tpdo(node: int, sw: int, actual: int = 0) -> can.Message:
    return _frame(0x180 + node, struct.pack("<Hi", sw, actual))


def _rpdos(sent: list[can.Message]) -> list[tuple[int, int, int]]:
    out = []
    for m in sent:
        if 0x200 < m.arbitration_id <= 0x27F:
            cw, target = struct.unpack("<Hi", bytes(m.data))
            out.append((m.arbitration_id - 0x200, cw, target))
    sent.clear()
    return out


def test_assume_ready_maps_the_pdos_and_starts_the_watch() -> None:
    d, sent = _running(heartbeat_loss_ms=125)
    try:
        assert d.ready and d.poll_faults() == []
        for ax in d.axes:
            n = ax.cfg.node_id
            assert ax.node.rpdo[1].cob_id == 0x200 + n and ax.node.tpdo[1].cob_id == 0x180 + n
        fb = d.feedback()
        assert [(f.axis, f.ready, f.state) for f in fb] == [
            (n, True, "OPERATION ENABLED") for n in NAMES
        ]
        d.tick(1.125)  # heartbeat_loss_ms after assume_ready: not yet
        assert d.poll_faults() == []
        d.tick(1.125 + 1 / 256)
        assert [(f.t, f.axis, f.kind, f.detail) for f in d.poll_faults()] == [
            (1.125 + 1 / 256, n, "heartbeat", "none for 129 ms") for n in NAMES
        ]
        assert not d.ready and all(not f.ready for f in d.feedback())
        d.tick(1.25)
        assert d.poll_faults() == []  # once
    finally:
        d.close()


def test_heartbeats_emcy_and_bootup_of_a_running_axis() -> None:
    d, sent = _running(heartbeat_loss_ms=125)
    try:
        for n in NODES:
            assert d.handle(_frame(0x700 + n, b"\x05"), 2.0)  # operational
        d.tick(2.125)
        assert d.poll_faults() == []
        # EMCY 0x0000 is "error reset / no error": not a fault
        assert d.handle(_frame(0x081, bytes(8)), 2.125)
        assert d.poll_faults() == []
        d.handle(_frame(0x082, struct.pack("<HB5x", 0x2310, 0x01)), 2.125)
        d.handle(_frame(0x083, struct.pack("<HB5x", 0x0001, 0x00)), 2.125)  # low byte only
        d.handle(_frame(0x703, b"\x00"), 2.125)  # boot-up while running
        d.handle(_frame(0x703, b"\x00"), 2.125)  # (the second: already failed)
        assert [(f.t, f.axis, f.kind, f.detail) for f in d.poll_faults()] == [
            (2.125, NAMES[1], "emcy", "EMCY 0x2310 register 0x01"),
            (2.125, NAMES[2], "power_cycle", "boot-up while running: state lost"),
        ]
        d.tick(2.25 + 1 / 256)  # the others' heartbeats are 254 ms old now
        faults = d.poll_faults()
        assert [f.axis for f in faults] == [NAMES[i] for i in (0, 3, 4, 5, 6, 7)]
        assert {f.detail for f in faults} == {"none for 254 ms"}
    finally:
        d.close()


@pytest.mark.parametrize(
    ("sw", "kind", "detail", "state"),
    [
        (0x0218, "fault_bit", "statusword 0x0218 (FAULT)", "FAULT"),
        (0x021F, "fault_bit", "statusword 0x021F (FAULT)", "FAULT REACTION ACTIVE"),
        (0x0233, "left_enabled", "statusword 0x0233 (SWITCHED ON)", "SWITCHED ON"),
        (0x0217, "left_enabled", "statusword 0x0217 (QUICK STOP ACTIVE)", "QUICK STOP ACTIVE"),
        (0x0240, "left_enabled", "statusword 0x0240 (SWITCH ON DISABLED)", "SWITCH ON DISABLED"),
        (0x0001, "left_enabled", "statusword 0x0001 (?)", "?"),
    ],
)
def test_statusword_of_a_running_axis(sw: int, kind: str, detail: str, state: str) -> None:
    d, sent = _running()
    try:
        d.handle(_tpdo(4, 0x0237, 1234), 1.5)
        assert d.poll_faults() == []
        d.handle(_tpdo(4, sw, 1234), 1.5)
        d.handle(_tpdo(4, sw, 1234), 1.5)
        assert [(f.t, f.axis, f.kind, f.detail) for f in d.poll_faults()] == [
            (1.5, NAMES[3], kind, detail)
        ]
        fb = d.feedback()[3]
        assert (fb.ready, fb.state) == (False, state)
        assert fb.value == d.axes[3].cfg.scaling.raw_to_angle(1234.0) != 0
    finally:
        d.close()


def test_quick_stop_holds_and_its_quick_stop_active_is_no_fault() -> None:
    d, sent = _running(cyclic=False)
    try:
        d.handle(_tpdo(2, 0x0237, 777), 1.5)  # FL steering at 777 counts
        d.handle(_tpdo(1, 0x0237, 999), 1.5)  # traction: a speed, not held
        sent.clear()
        d.quick_stop(1.5)
        assert _rpdos(sent) == [(n, 0x0002, 777 if n == 2 else 0) for n in NODES]
        assert not d.ready
        d.command(1.51, [(1.0, 0.3)] * 4)  # stopped: the quick stop again, not the set-points
        assert _rpdos(sent) == [(n, 0x0002, 777 if n == 2 else 0) for n in NODES]
        for n in NODES:
            d.handle(_tpdo(n, 0x0217), 1.52)  # QUICK STOP ACTIVE: what we asked for
        assert d.poll_faults() == []
        d.handle(_tpdo(3, 0x0233), 1.53)
        assert [f.kind for f in d.poll_faults()] == ["left_enabled"]
        d.quick_stop(1.54)  # a failed axis gets nothing
        assert [n for n, _, _ in _rpdos(sent)] == [1, 2, 4, 5, 6, 7, 8]
    finally:
        d.close()


def test_recover_restarts_only_what_is_not_running() -> None:
    d, sent = _running()
    try:
        d.handle(_tpdo(3, 0x0218), 1.5)  # FR traction failed
        d.poll_faults()
        d.recover(1.6)
        assert [(ax.running, ax.failed, ax.stopped) for ax in d.axes] == [
            (False, False, False) if i == 2 else (True, False, False) for i in range(8)
        ]
        assert [ax.startup.phase.name for ax in d.axes].count("READY") == 7
        assert math.isnan(d.axes[2].last_hb) and d.axes[0].last_hb == 1.0
        d.quick_stop(1.7)
        d.recover(1.8)  # after a quick stop: every axis starts again
        assert all(not ax.running and not ax.stopped for ax in d.axes)
        assert all(math.isnan(ax.last_hb) for ax in d.axes) and not d.ready
        sent.clear()
        d.tick(1.8)  # the start-up's first step: NMT reset communication per node
        nmt = [bytes(m.data) for m in sent if m.arbitration_id == 0x000]
        assert sorted(nmt) == sorted(bytes([0x82, n]) for n in NODES)
    finally:
        d.close()


@pytest.mark.parametrize("cyclic", [False, True])
def test_setpoints_per_axis_and_mode(cyclic: bool) -> None:
    d, sent = _running(cyclic=cyclic)
    try:
        wheels = [(0.5, 0.1), (-0.25, -0.2), (1.0, 0.3), (0.125, -0.4)]
        sent.clear()
        d.command(1.5, wheels)
        syncs = [m.arbitration_id for m in sent if m.arbitration_id == 0x080]
        assert syncs == ([0x080] if cyclic else []) and (sent[-1].arbitration_id == 0x080) == cyclic
        raw = []
        for i, ax in enumerate(d.axes):
            s = ax.cfg.scaling
            speed, angle = wheels[i // 2]
            if ax.kind == "traction":
                raw.append([(ax.cfg.node_id, 0x0F, s.speed_to_raw(speed).raw)])
            elif cyclic:
                raw.append([(ax.cfg.node_id, 0x0F, s.angle_to_raw(angle).raw)])
            else:  # pp: change set immediately, bit 4 low then high for a new target
                t = s.angle_to_raw(angle).raw
                raw.append([(ax.cfg.node_id, 0x2F, t), (ax.cfg.node_id, 0x3F, t)])
        assert _rpdos(sent) == [r for axis in raw for r in axis]
        d.command(1.51, wheels)  # the same targets: pp needs only the high half now
        again = [r for axis in raw for r in (axis[-1:] if not cyclic else axis)]
        assert _rpdos(sent) == again
    finally:
        d.close()


def test_handle_takes_only_its_standard_frames() -> None:
    d, sent = _running()
    try:
        ext = can.Message(arbitration_id=0x701, data=b"\x05", is_extended_id=True)
        err = can.Message(
            arbitration_id=0x701, data=b"\x05", is_extended_id=False, is_error_frame=True
        )
        assert not d.handle(ext, 2.0) and not d.handle(err, 2.0)
        assert not d.handle(_frame(0x709, b"\x05"), 2.0)  # no node 9 here
        assert not d.handle(_frame(0x201, bytes(6)), 2.0)  # our own RPDO: not received
        assert d.axes[0].last_hb == 1.0
        assert d.handle(_frame(0x701, b"\x05"), 2.0) and d.axes[0].last_hb == 2.0
    finally:
        d.close()


# ------------------------------------------- the start-up job, read back from the twin's OD


def _od(node: object, index: int, sub: int = 0, signed: bool = False) -> int:
    return int.from_bytes(node.get_data(index, sub), "little", signed=signed)  # type: ignore[attr-defined]


def _started(make_bus: Callable[[], can.BusABC], cfg: DrivesConfig) -> Loop:
    loop = Loop(make_bus, cfg)
    took = loop.until(lambda: loop.drives.ready, 3.0)
    assert took < 3.0, (loop.faults, [a.startup.error for a in loop.drives.axes])  # type: ignore[attr-defined]
    return loop


@pytest.mark.parametrize("variant", ["profile", "cyclic", "homing"])
def test_the_job_writes_every_object_of_each_axis(
    make_bus: Callable[[], can.BusABC], variant: str
) -> None:
    cfg = DrivesConfig(
        protocol="cia402",
        master_node_id=100,
        master_heartbeat_ms=30,
        drive_heartbeat_ms=40,
        consumer_ms=120,
        heartbeat_loss_ms=90,
        cyclic=variant == "cyclic",
        homing_method=35 if variant == "homing" else 0,
        sdo_timeout=3.0,
    )
    loop = _started(make_bus, cfg)
    for ax, tw in zip(loop.drives.axes, loop.twin.axes, strict=True):  # type: ignore[attr-defined]
        n, node = ax.cfg.node_id, tw.node
        assert _od(node, 0x1017) == 40  # producer heartbeat (ms)
        assert _od(node, 0x1016, 1) == 100 << 16 | 120  # consumer: node 100, 120 ms
        assert _od(node, 0x6007, signed=True) == 3  # lost communication: quick stop
        assert _od(node, 0x605A, signed=True) == 6  # quick-stop ramp, stay in QUICK STOP ACTIVE
        ramps = [_od(node, i) for i in (0x6083, 0x6084, 0x6085)]
        assert ramps == list(cfg.ramps(ax.cfg, ax.kind))
        mode = _od(node, 0x6060, signed=True)
        if ax.kind == "traction":
            assert mode == (9 if variant == "cyclic" else 3)
            assert 0x607D not in node.data_store and 0x6098 not in node.data_store
        else:
            assert mode == {"profile": 1, "cyclic": 8, "homing": 6}[variant]
            s = ax.cfg.scaling
            lo, hi = sorted((s.angle_to_raw(s.angle_min).raw, s.angle_to_raw(s.angle_max).raw))
            assert (_od(node, 0x607D, 1, True), _od(node, 0x607D, 2, True)) == (int(lo), int(hi))
            assert lo < 0 < hi
            if variant == "homing":
                assert _od(node, 0x6098, signed=True) == 35
            else:
                assert 0x6098 not in node.data_store
        assert ax.startup.params.homing == (variant == "homing" and ax.kind == "steering")
        target = "Target velocity" if ax.kind == "traction" else "Target position"
        actual = "Velocity actual value" if ax.kind == "traction" else "Position actual value"
        rpdo, tpdo = node.rpdo[1], node.tpdo[1]  # as the twin read them at NMT start
        assert [v.name for v in rpdo.map] == ["Controlword", target]
        assert [v.name for v in tpdo.map] == ["Statusword", actual]
        assert (rpdo.cob_id, tpdo.cob_id) == (0x200 + n, 0x180 + n)
        assert rpdo.enabled and tpdo.enabled
        cyclic = variant == "cyclic"
        assert (rpdo.trans_type, tpdo.trans_type) == ((1, 1) if cyclic else (0xFF, 0xFF))
        assert (tpdo.event_timer or 0) == (0 if cyclic else 40)
        assert ax.node.sdo.RESPONSE_TIMEOUT == 3.0 and ax.node.sdo.MAX_RETRIES == 3


@pytest.mark.parametrize(
    ("cfg", "detail"),
    [
        ({"vendor_id": 0x1234}, "node {n}: vendor ID 0x00000000, expected 0x00001234"),
        ({"product_code": 0x403}, "node {n}: product code 0x00000402, expected 0x00000403"),
        ({"modes": 0x1A1}, "node 3: mode 3 not in supported modes 0x6502 = 0x000001A1"),
        ({"modes": 0x1FB}, "node 3: mode 3 not in supported modes 0x6502 = 0x000001FB"),
        (
            {"modes": 0x0A5, "cyclic": True},
            "node 3: mode 9 not in supported modes 0x6502 = 0x000000A5",
        ),
    ],
)
def test_the_job_refuses_another_drive(
    make_bus: Callable[[], can.BusABC], cfg: dict[str, int], detail: str
) -> None:
    """Identity 0x1018 (the twin: vendor 0, product 0x402) and supported modes 0x6502
    (bits 0 pp, 2 pv, 5 hm, 7 csp, 8 csv) checked before anything is written."""
    modes = cfg.pop("modes", None)
    loop = Loop(make_bus, DrivesConfig(protocol="cia402", sdo_timeout=3.0, **cfg))  # type: ignore[arg-type]
    if modes is not None:  # FR traction (node 3) supports fewer modes
        loop.twin.tick(0.0)  # power-on: boot-up (the application's values are reset)
        loop.twin.axes[2].node.set_data(0x6502, 0, modes.to_bytes(4, "little"))  # type: ignore[attr-defined]
    loop.until(lambda: bool(loop.faults) and not loop.drives.configuring, 3.0)
    loop.run(20)
    got = [(f.kind, f.axis, f.detail) for f in loop.faults]
    if modes is None:  # every axis is the same (other) drive
        want = [
            ("startup", name, f"{name}: configuration: " + detail.format(n=n))
            for name, n in zip(NAMES, NODES, strict=True)
        ]
        assert sorted(got) == sorted(want)
    else:
        name = "FR traction (node 3)"
        assert got == [("startup", name, f"{name}: configuration: {detail}")]
        assert 0x6060 not in loop.twin.axes[2].node.data_store  # type: ignore[attr-defined]
        assert 0x1017 not in loop.twin.axes[2].node.data_store  # type: ignore[attr-defined]


# ----------------------------------------------------------------- the twin, frame by frame


def _twin(**cfg: object) -> tuple[Cia402Twin, list[can.Message]]:
    sent: list[can.Message] = []
    models = [DriveUnitModel(DriveParams(), 0.01) for _ in range(4)]
    twin = Cia402Twin(DrivesConfig(protocol="cia402", **cfg), sent.append, models)  # type: ignore[arg-type]
    return twin, sent


def _out(sent: list[can.Message], base: int = 0x700) -> list[tuple[int, bytes]]:
    got = [(m.arbitration_id, bytes(m.data)) for m in sent if m.arbitration_id & 0x780 == base]
    sent.clear()
    return got


def _nmt(twin: Cia402Twin, cmd: int, node: int, now: float) -> None:
    assert twin.handle(_frame(0x000, bytes([cmd, node])), now)


def test_twin_nmt_states_and_their_heartbeat() -> None:
    twin, sent = _twin()
    twin.tick(0.0)  # power-on: a boot-up from each
    assert _out(sent) == [(0x700 + n, b"\x00") for n in NODES]
    twin.tick(1.0)  # 0x1017 = 0: no producer heartbeat
    assert _out(sent) == []
    for ax in twin.axes:
        ax.node.set_data(0x1017, 0, (125).to_bytes(2, "little"))
        ax.node.set_data(0x6060, 0, (3).to_bytes(1, "little"))
    twin.tick(1.0)
    assert _out(sent) == [(0x700 + n, b"\x7f") for n in NODES]  # pre-operational
    twin.tick(1.0625)
    assert _out(sent) == []
    _nmt(twin, 0x01, 3, 1.1)  # start node 3 only
    assert [ax.nmt for ax in twin.axes][1:4] == [
        "pre-operational",
        "operational",
        "pre-operational",
    ]
    twin.tick(1.125)
    hb = dict(_out(sent))
    assert hb[0x703] == b"\x05" and hb[0x701] == b"\x7f" and len(hb) == 8
    _nmt(twin, 0x02, 3, 1.2)  # stop
    _nmt(twin, 0x80, 4, 1.2)  # enter pre-operational: it is already
    twin.tick(1.25)
    hb = dict(_out(sent))
    assert hb[0x703] == b"\x04" and hb[0x704] == b"\x7f"
    _nmt(twin, 0x01, 0, 1.3)  # broadcast start
    assert all(ax.nmt == "operational" for ax in twin.axes)
    _nmt(twin, 0x80, 5, 1.3)
    assert twin.axes[4].nmt == "pre-operational" and twin.axes[3].nmt == "operational"
    twin.handle(_frame(0x000, b"\x01"), 1.3)  # one byte: not an NMT command
    sent.clear()
    _nmt(twin, 0x82, 3, 1.4)  # reset communication: boot-up now, 0x1017 back to the EDS
    assert _out(sent) == [(0x703, b"\x00")]
    assert twin.axes[2].nmt == "pre-operational" and 0x6060 in twin.axes[2].node.data_store
    _nmt(twin, 0x81, 4, 1.4)  # reset node: the application's values too
    assert _out(sent) == [(0x704, b"\x00")] and 0x6060 not in twin.axes[3].node.data_store
    twin.tick(1.5)
    hb = dict(_out(sent))
    assert 0x703 not in hb and 0x704 not in hb and hb[0x705] == b"\x7f" and hb[0x706] == b"\x05"
    assert not twin.handle(_frame(0x709, b"\x05"), 1.5)
    ext = can.Message(arbitration_id=0x000, data=b"\x81\x00", is_extended_id=True)
    assert not twin.handle(ext, 1.5) and twin.axes[0].nmt == "operational"


def _enabled_twin(option: int | None) -> tuple[Cia402Twin, list[can.Message]]:
    twin, sent = _twin()
    twin.tick(0.0)
    for i, ax in enumerate(twin.axes):
        master = 0x7F if i != 1 else 0x10  # FL steering watches another master
        ax.node.set_data(0x1016, 1, (master << 16 | 125).to_bytes(4, "little"))
        if option is not None:
            ax.node.set_data(0x6007, 0, option.to_bytes(2, "little", signed=True))
        for cw in (0x06, 0x07, 0x0F):
            ax.dev.controlword(cw)
    sent.clear()
    return twin, sent


@pytest.mark.parametrize(
    ("option", "state"),
    [
        (3, "QUICK STOP ACTIVE"),
        (2, "SWITCH ON DISABLED"),
        (1, "FAULT"),  # fault reaction, ended at once: the wheel stands still
        (None, "FAULT"),  # 0x6007 not written: the EDS default 1 (fault)
        (0, "OPERATION ENABLED"),  # no action (the EMCY still goes out)
    ],
)
def test_twin_consumer_heartbeat_trips_after_its_time(option: int | None, state: str) -> None:
    twin, sent = _enabled_twin(option)
    twin.tick(1.0)  # no controller heartbeat seen yet: nothing to watch
    assert twin.consumer_trips == 0
    assert twin.handle(_frame(0x77F, b"\x05"), 1.0)
    twin.tick(1.125)  # 125 ms: not yet
    assert twin.consumer_trips == 0 and _out(sent, 0x080) == []
    twin.tick(1.125 + 1 / 256)
    tripped = [0] + list(range(2, 8))
    assert twin.consumer_trips == 7
    emcy = struct.pack("<HB5x", 0x8130, 0x01)  # heartbeat error, generic error register bit
    assert _out(sent, 0x080) == [(0x080 + NODES[i], emcy) for i in tripped]
    assert [ax.dev.state.value for ax in twin.axes] == [
        state if i in tripped else "OPERATION ENABLED" for i in range(8)
    ]
    twin.tick(1.25)  # once (no longer OPERATION ENABLED), except with no action
    assert twin.consumer_trips == (14 if option == 0 else 7)


@pytest.mark.parametrize("cyclic", [False, True])
def test_controller_heartbeat_and_sync_periods(cyclic: bool) -> None:
    """The controller's heartbeat 0x700 + master (operational, 0x05) every
    master_heartbeat_ms; cyclic modes: SYNC as often while nothing is commanded, and once
    after each tick's set-points."""
    d, sent = _running(
        master_heartbeat_ms=125, master_node_id=100, cyclic=cyclic, heartbeat_loss_ms=5000
    )
    try:
        sent.clear()

        def ids() -> list[tuple[int, bytes]]:
            got = [(m.arbitration_id, bytes(m.data)) for m in sent]
            sent.clear()
            return got

        sync = [(0x080, b"")] if cyclic else []
        d.tick(2.0)
        assert ids() == [(0x764, b"\x05")] + sync
        d.tick(2.125 - 1 / 512)
        assert ids() == []
        d.tick(2.125)
        assert ids() == [(0x764, b"\x05")] + sync
        d.tick(1.0)  # the clock stepped back: at once
        assert ids() == [(0x764, b"\x05")] + sync
        d.command(1.0, [(0.0, 0.0)] * 4)
        got = ids()
        assert [i for i, _ in got].count(0x080) == (1 if cyclic else 0)
        assert (got[-1][0] == 0x080) == cyclic
        d.tick(1.0 + 1 / 512)
        assert ids() == []
        d.quick_stop(3.0)
        got = ids()
        assert (got[-1] == (0x080, b"")) == cyclic and len(got) == 8 + len(sync)
        d.tick(3.0 + 1 / 512)  # the quick stop's SYNC restarted the SYNC period
        assert ids() == [(0x764, b"\x05")]
        d.tick(3.125)
        assert ids() == sync
    finally:
        d.close()


def test_close_cancels_the_queued_sdo_jobs() -> None:
    """One SDO worker: the other axes' jobs wait in its queue; closing the backend cancels
    them (each would otherwise wait out its SDO timeouts after the node stopped)."""
    d = Cia402Drives(
        DrivesConfig(protocol="cia402", sdo_timeout=2.0, sdo_retries=0), lambda m: None
    )
    d.tick(0.0)  # NMT reset communication
    for n in NODES:
        d.handle(_frame(0x700 + n, b"\x00"), 0.01)  # boot-up
    d.tick(0.01)  # every axis' configuration job submitted
    jobs = [ax.job for ax in d.axes]
    assert all(j is not None for j in jobs) and d.configuring
    d.close()  # and does not wait for the running one (a drive that does not answer)
    assert sum(1 for j in jobs if j.cancelled()) == 7  # type: ignore[union-attr]
    assert not jobs[0].done()  # type: ignore[union-attr]


def test_twin_sdo_faults_and_inject() -> None:
    twin, sent = _twin(sdo_timeout=0.25)
    twin.tick(0.0)
    sent.clear()
    upload = bytes([0x40, 0x18, 0x10, 0x02, 0, 0, 0, 0])  # SDO upload 0x1018:02
    twin.handle(_frame(0x601, upload), 0.0)
    assert [m.arbitration_id for m in sent] == [0x581]  # answered at once
    sent.clear()
    twin.inject("slow_sdo", "FL")
    twin.handle(_frame(0x601, upload), 1.0)
    twin.tick(1.5 - 1 / 512)  # 2 x sdo_timeout later
    assert [m for m in sent if m.arbitration_id == 0x581] == []
    twin.tick(1.5)
    assert [m.arbitration_id for m in sent if m.arbitration_id == 0x581] == [0x581]
    sent.clear()
    twin.inject("no_sdo", "FL", "steering")
    twin.handle(_frame(0x602, upload), 2.0)
    twin.tick(100.0)
    assert [m for m in sent if m.arbitration_id == 0x582] == []
    ax = twin.axes[3]
    for cw in (0x06, 0x07, 0x0F):
        ax.dev.controlword(cw)
    twin.inject("emcy", "FR", "steering")
    assert ax.dev.state.value == "FAULT REACTION ACTIVE" and ax.dev.fault_code == 0x2310
    assert _out(sent, 0x080) == [(0x084, struct.pack("<HB5x", 0x2310, 0x01))]
    twin.inject("fault_bit", "RL")
    assert twin.axes[4].dev.fault_code == 0x5530 and _out(sent, 0x080) == []
    twin.inject("silent", "RR", "steering")
    assert twin.axes[7].silent and not twin.axes[6].silent
    twin.axes[6].node.set_data(0x6060, 0, (3).to_bytes(1, "little"))
    twin.inject("power_cycle", "RR", now=3.0)  # power-on: the application's values are lost
    assert 0x6060 not in twin.axes[6].node.data_store
    assert _out(sent) == [(0x707, b"\x00")] and twin.axes[6].next_hb == 3.0
    with pytest.raises(ValueError, match="inject: CiA 402 has no fault 'axis_error'"):
        twin.inject("axis_error", "FL")


def test_twin_rpdos_profile_position_edge_and_tpdo_answers(
    make_bus: Callable[[], can.BusABC],
) -> None:
    """pp (CiA 402): a new target is taken on the rising edge of controlword bit 4 only;
    pv takes every RPDO's target; an event-driven TPDO answers each RPDO and the event timer
    (drive_heartbeat_ms) repeats it while nothing comes."""
    loop = _started(make_bus, DrivesConfig(protocol="cia402", drive_heartbeat_ms=40))
    twin = loop.twin
    assert isinstance(twin, Cia402Twin)
    sent: list[can.Message] = []
    twin.network._send_frame = sent.append  # type: ignore[attr-defined]
    twin.take_setpoints()
    fl_s, fl_t = twin.axes[1], twin.axes[0]
    t = loop.t

    def rpdo(node: int, cw: int, target: int) -> None:
        twin.handle(_frame(0x200 + node, struct.pack("<Hi", cw, target)), t)

    before = fl_s.target
    rpdo(2, 0x2F, 1000)  # bit 4 low: not taken, and the wheel's command is not complete
    assert fl_s.target == before and twin.take_setpoints() == []
    rpdo(2, 0x3F, 1000)  # rising edge
    rpdo(1, 0x0F, 500)  # traction: every RPDO
    assert (fl_s.target, fl_t.target) == (1000, 500) and twin.take_setpoints() == [0]
    rpdo(2, 0x3F, 2000)  # bit 4 still high: no edge, no new target
    assert fl_s.target == 1000
    rpdo(2, 0x2F, 2000)
    rpdo(2, 0x3F, 2000)
    assert fl_s.target == 2000
    tpdos = [m for m in sent if m.arbitration_id in (0x181, 0x182)]
    assert len(tpdos) == 6  # one answer per RPDO
    sw, actual = struct.unpack("<Hi", bytes(tpdos[-1].data))
    assert sw & 0x6F == 0x27  # OPERATION ENABLED
    sent.clear()
    t0 = fl_s.last_tpdo
    twin.tick(t0 + 0.04 - 1 / 1024)
    assert [m for m in sent if m.arbitration_id == 0x182] == []
    twin.tick(t0 + 0.04)
    assert [m.arbitration_id for m in sent if m.arbitration_id == 0x182] == [0x182]
    twin.handle(_frame(0x000, bytes([0x80, 2])), t0)  # pre-operational: PDOs ignored
    sent.clear()
    rpdo(2, 0x2F, 3000)
    rpdo(2, 0x3F, 3000)
    assert fl_s.target == 2000 and sent == []


def test_twin_sdo_reads_the_live_objects() -> None:
    """0x6041 statusword, 0x603F error code, 0x606C velocity / 0x6064 position actual value
    by SDO: the emulated drive's live values, not the EDS defaults."""
    twin, sent = _twin()
    twin.tick(0.0)
    m = twin.models[0]
    m.speed, m.angle = 0.5, 0.25
    ax_t, ax_s = twin.axes[0], twin.axes[1]
    for cw in (0x06, 0x07, 0x0F):
        ax_t.dev.controlword(cw)
    ax_s.dev.fault(0x5530)

    def upload(node: int, index: int, sub: int = 0) -> int:
        sent.clear()
        req = bytes([0x40, index & 0xFF, index >> 8, sub, 0, 0, 0, 0])
        twin.handle(_frame(0x600 + node, req), 0.0)
        (resp,) = [m for m in sent if m.arbitration_id == 0x580 + node]
        data = bytes(resp.data)
        assert data[0] & 0xE0 == 0x40 and data[0] & 0x02, data.hex()  # expedited upload
        size = 4 - ((data[0] >> 2) & 0x3) if data[0] & 0x01 else 4
        return int.from_bytes(data[4 : 4 + size], "little", signed=index in (0x606C, 0x6064))

    assert upload(1, 0x6041) & 0x6F == 0x27 and upload(1, 0x6041) == ax_t.dev.statusword
    assert upload(2, 0x6041) == ax_s.dev.statusword and upload(2, 0x603F) == 0x5530
    s_t, s_s = ax_t.cfg.scaling, ax_s.cfg.scaling
    assert upload(1, 0x606C) == int(s_t.speed_to_raw(0.5).raw) != 0
    assert upload(2, 0x6064) == int(s_s.angle_to_raw(0.25).raw) != 0
    assert upload(1, 0x6064) == 0 and upload(2, 0x606C) == 0  # not that axis' quantity


def test_startup_frames_of_each_axis_hold_the_steering_where_it_is(
    make_bus: Callable[[], can.BusABC],
) -> None:
    """NMT reset communication, (SDO job), NMT start, then shutdown 0x06, switch on 0x07,
    enable operation 0x0F; a steering axis' target in those RPDOs is its actual position
    (it does not move while enabling), a traction axis' is 0."""
    loop = Loop(make_bus, DrivesConfig(protocol="cia402", sdo_timeout=3.0))
    for i, m in enumerate(loop.models):
        m.angle = 0.1 * (i + 1)
    sent: list[tuple[float, can.Message]] = []
    net = loop.drives.network  # type: ignore[attr-defined]
    forward = net._send_frame
    net._send_frame = lambda m: (sent.append((loop.t, m)), forward(m))
    assert loop.until(lambda: loop.drives.ready, 3.0) < 3.0, loop.faults
    last = max(t for t, _ in sent)  # the tick that saw READY, and its first set-points
    sent = [(t, m) for t, m in sent if t < last]
    for i, ax in enumerate(loop.drives.axes):  # type: ignore[attr-defined]
        n = ax.cfg.node_id
        nmt = [bytes(m.data) for _, m in sent if m.arbitration_id == 0 and m.data[1] == n]
        assert nmt == [bytes([0x82, n]), bytes([0x01, n])]
        cws = [
            struct.unpack("<Hi", bytes(m.data)) for _, m in sent if m.arbitration_id == 0x200 + n
        ]
        s = ax.cfg.scaling
        hold = 0 if ax.kind == "traction" else int(s.angle_to_raw(0.1 * (i // 2 + 1)).raw)
        assert hold != 0 or ax.kind == "traction"
        assert cws == [(0x06, hold), (0x07, hold), (0x0F, hold)], ax.name
    hb = [t for t, m in sent if m.arbitration_id == 0x77F]
    assert hb[:2] == [0.0, 0.05] and all(
        bytes(m.data) == b"\x05" for _, m in sent if m.arbitration_id == 0x77F
    )


def test_twin_setpoint_per_wheel_and_state() -> None:
    """What the robot commands its wheel models with: the targets of enabled axes (a
    disabled traction axis gives no speed, a disabled steering axis holds its angle, as does
    a non-finite target); enabled only with both axes in OPERATION ENABLED."""
    twin, _ = _twin()
    twin.tick(0.0)
    for i, ax in enumerate(twin.axes):
        ax.target = 1000.0 * (i + 1) * (-1) ** i
        twin.models[i // 2].angle = 0.05 * (i // 2 + 1)
        if i not in (2, 5):  # FR traction and RL steering stay disabled
            for cw in (0x06, 0x07, 0x0F):
                ax.dev.controlword(cw)
    twin.axes[7].target = math.nan
    got = [twin.setpoint(u) for u in range(4)]
    t = [twin.axes[2 * u].cfg.scaling for u in range(4)]
    s = [twin.axes[2 * u + 1].cfg.scaling for u in range(4)]
    assert got == [
        (t[0].raw_to_speed(1000.0), s[0].raw_to_angle(-2000.0), True),
        (0.0, s[1].raw_to_angle(-4000.0), False),
        (t[2].raw_to_speed(5000.0), twin.models[2].angle, False),
        (t[3].raw_to_speed(7000.0), twin.models[3].angle, True),
    ]
    assert all(v != 0 for v in (got[0][0], got[0][1], got[1][1], got[2][0]))
