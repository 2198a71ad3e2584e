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
from pathlib import Path

import can
import pytest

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
