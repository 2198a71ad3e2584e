"""ODrive CANSimple adapter and twin, frame by frame and at the exact time (issue 16).

Protocol facts (firmware 0.6, ``odrive_can`` ``can_simple_messages.hpp``, ``odrive_enums.h``):
ID = node_id << 5 | cmd; Heartbeat 0x001 (Axis_Error u32, Axis_State u8), Estop 0x002,
Get_Error 0x003, Set_Axis_State 0x007 (u32), Get_Encoder_Estimates 0x009 (Pos f32 rev,
Vel f32 rev/s), Set_Controller_Mode 0x00B (Control_Mode u32, Input_Mode u32), Set_Input_Pos
0x00C, Set_Input_Vel 0x00D, Reboot 0x016, Clear_Errors 0x018 (Identify u8: 1 blinks the
LED). AxisState IDLE 1, CLOSED_LOOP_CONTROL 8; ControlMode VELOCITY 2, POSITION 3; InputMode
VEL_RAMP 2, POS_FILTER 3; ODriveError DRV_FAULT 0x20, WATCHDOG_TIMER_EXPIRED 0x01000000,
ESTOP_REQUESTED 0x02000000. Every message to an axis feeds its watchdog (can_simple.cpp).

Times are binary fractions (0.0625 s ...), so a boundary ``>`` vs ``>=`` is tested exactly.
"""

from __future__ import annotations

import math
import struct

import can
import pytest

from hilbridge.core.drive import DriveParams, DriveUnitModel
from hilbridge.drives.base import DriveFault, Traffic
from hilbridge.drives.cia402_states import StartupParams
from hilbridge.drives.config import AxisConfig, DrivesConfig, WheelConfig
from hilbridge.drives.odrive import OdriveDrives, OdriveTwin
from hilbridge.drives.units import AxisScaling

NODES = list(range(0x10, 0x18))  # FL traction, FL steering, FR ..., RR steering
NAMES = [
    f"{u} {k} (node {n})"
    for (u, k), n in zip(
        [(u, k) for u in ("FL", "FR", "RL", "RR") for k in ("traction", "steering")],
        NODES,
        strict=True,
    )
]
IDLE, CLOSED = 1, 8
DRV_FAULT, WATCHDOG, ESTOP = 0x20, 0x01000000, 0x02000000


def _msg(node: int, cmd: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=node << 5 | cmd, data=data, is_extended_id=False)


def _hb(node: int, state: int, error: int = 0) -> can.Message:
    return _msg(node, 0x001, struct.pack("<IBBBB", error, state, 0, 0, 0))


def _est(node: int, pos: float, vel: float) -> can.Message:
    return _msg(node, 0x009, struct.pack("<ff", pos, vel))


def _frames(sent: list[can.Message]) -> list[tuple[int, str]]:
    out = [(m.arbitration_id, bytes(m.data).hex()) for m in sent]
    sent.clear()
    return out


def _f32(x: float) -> str:
    return struct.pack("<f", x).hex()


def _adapter(**cfg: object) -> tuple[OdriveDrives, list[can.Message]]:
    sent: list[can.Message] = []
    return OdriveDrives(DrivesConfig(protocol="odrive", **cfg), sent.append), sent  # type: ignore[arg-type]


def _arm_frames(node: int, traction: bool) -> list[tuple[int, str]]:
    mode = "0200000002000000" if traction else "0300000003000000"
    return [
        (node << 5 | 0x018, "00"),
        (node << 5 | 0x00B, mode),
        (node << 5 | 0x007, "0800000000000000"),
    ]


def _all_ready(d: OdriveDrives, now: float) -> None:
    for n in NODES:
        assert d.handle(_hb(n, CLOSED), now)


def _setpoint_frames(d: OdriveDrives, wheels: list[tuple[float, float]]) -> list[tuple[int, str]]:
    """What the axes must receive for ``wheels`` (m/s, rad) through their scaling."""
    out = []
    for i, a in enumerate(d.axes):
        speed, angle = wheels[i // 2]
        if a.kind == "traction":
            out.append(
                (
                    a.cfg.node_id << 5 | 0x00D,
                    _f32(a.cfg.scaling.speed_to_raw(speed).raw) + "00000000",
                )
            )
        else:
            raw = a.cfg.scaling.angle_to_raw(angle).raw
            out.append((a.cfg.node_id << 5 | 0x00C, _f32(raw) + "00000000"))
    return out


# ------------------------------------------------------------------ the controller's adapter


def test_ids_the_adapter_listens_to_sends_and_plans() -> None:
    wheel = WheelConfig(AxisConfig(3), AxisConfig(40))
    cfg = DrivesConfig(protocol="odrive", FR=wheel, drive_heartbeat_ms=20)
    d = OdriveDrives(cfg, lambda m: None)
    nodes = [0x10, 0x11, 3, 40, 0x14, 0x15, 0x16, 0x17]
    assert d.receive_ids() == {n << 5 | c for n in nodes for c in (0x001, 0x003, 0x009)}
    assert d.sent_ids() == {n << 5 | c for n in nodes for c in (0x007, 0x00B, 0x00C, 0x00D, 0x018)}
    want = {}
    for i, n in enumerate(nodes):
        cmd, name = (0x00D, "Set_Input_Vel") if i % 2 == 0 else (0x00C, "Set_Input_Pos")
        want[n << 5 | cmd] = (i // 2, f"Node{n}_{name}")
    assert d.setpoint_ids() == want
    traffic = []
    for i, n in enumerate(nodes):
        sp, cmd = ("Set_Input_Vel", 0x00D) if i % 2 == 0 else ("Set_Input_Pos", 0x00C)
        traffic += [
            Traffic(f"Node{n}_{sp}", n << 5 | cmd, 8, 0, 1, False),
            Traffic(f"Node{n}_Get_Encoder_Estimates", n << 5 | 0x009, 8, 0, 1, False),
            Traffic(f"Node{n}_Heartbeat", n << 5 | 0x001, 8, 20, 0, False),
        ]
    assert d.traffic(100.0) == traffic
    assert [u.user for u in d.id_uses() if u.can_id == 40 << 5 | 0x00C] == [
        "FR steering (ODrive node 40) Set_Input_Pos"
    ]


def test_first_tick_arms_every_axis_and_nothing_else() -> None:
    d, sent = _adapter()
    assert [a.phase for a in d.axes] == ["init"] * 8
    d.tick(0.0)
    want = []
    for i, n in enumerate(NODES):
        want += _arm_frames(n, traction=i % 2 == 0)  # Identify 0: no LED blink
    assert _frames(sent) == want
    assert [a.phase for a in d.axes] == ["arming"] * 8 and not d.ready
    d.tick(0.0625)  # arming: no re-arm before the timeout, no set-points, no feed
    d.command(0.0625, [(1.0, 0.2)] * 4)
    assert _frames(sent) == [] and d.poll_faults() == []


def test_an_axis_is_ready_only_on_a_closed_loop_heartbeat_without_error() -> None:
    d, sent = _adapter()
    d.handle(_hb(0x10, CLOSED), 0.0)  # before the adapter armed it: not ready
    assert d.axes[0].phase == "init"
    d.tick(0.0)
    d.handle(_hb(0x10, IDLE), 0.01)  # the state request not yet executed
    d.handle(_hb(0x11, CLOSED, DRV_FAULT), 0.01)  # closed loop but an error
    assert [a.phase for a in d.axes[:2]] == ["arming", "arming"]
    d.handle(_hb(0x10, CLOSED), 0.02)
    d.handle(_hb(0x11, CLOSED), 0.02)
    assert [a.phase for a in d.axes[:2]] == ["ready", "ready"] and not d.ready
    for n in NODES[2:]:
        d.handle(_hb(n, CLOSED), 0.03)
    assert d.ready and d.poll_faults() == []


@pytest.mark.parametrize(
    ("state", "error", "kind", "detail"),
    [
        (CLOSED, DRV_FAULT, "axis_error", "Axis_Error 0x00000020"),
        (IDLE, WATCHDOG, "axis_error", "Axis_Error 0x01000000"),  # the error first
        (IDLE, 0, "left_enabled", "Axis_State 1 (not closed loop)"),
        (3, 0, "left_enabled", "Axis_State 3 (not closed loop)"),
    ],
)
def test_a_ready_axis_fails_at_its_heartbeat(
    state: int, error: int, kind: str, detail: str
) -> None:
    d, sent = _adapter()
    d.tick(0.0)
    _all_ready(d, 0.0625)
    d.handle(_hb(0x15, state, error), 0.125)
    assert d.poll_faults() == [DriveFault(0.125, NAMES[5], kind, detail)]
    assert d.axes[5].phase == "failed" and not d.ready
    fb = d.feedback()[5]
    assert (fb.axis, fb.ready, fb.state) == (NAMES[5], False, "failed")
    # a failed axis is not re-armed silently: a good heartbeat leaves it failed, no fault twice
    d.handle(_hb(0x15, CLOSED), 0.1875)
    d.handle(_hb(0x15, state, error), 0.1875)
    d.tick(0.1875)
    assert d.axes[5].phase == "failed" and d.poll_faults() == []


@pytest.mark.parametrize(
    ("retries", "heartbeat", "why"),
    [
        (2, None, "no heartbeat"),
        (2, (IDLE, 0), "Axis_State 1"),
        (0, (IDLE, 0), "Axis_State 1"),
        (1, (CLOSED, DRV_FAULT), "Axis_Error 0x00000020"),
    ],
)
def test_startup_retries_after_four_step_timeouts_then_fails(
    retries: int, heartbeat: tuple[int, int] | None, why: str
) -> None:
    d, sent = _adapter(startup=StartupParams(step_timeout=0.25, retries=retries))
    d.tick(0.0)
    _frames(sent)
    if heartbeat is not None:
        for n in NODES:
            d.handle(_hb(n, *heartbeat), 0.0625)
    since = 0.0
    for attempt in range(retries):
        d.tick(since + 1.0)  # exactly 4 x step_timeout: not yet
        assert _frames(sent) == [] and d.poll_faults() == []
        since += 1.0 + 1 / 64
        d.tick(since)
        want = []
        for i, n in enumerate(NODES):
            want += _arm_frames(n, traction=i % 2 == 0)
        assert _frames(sent) == want, attempt
        assert [a.attempt for a in d.axes] == [attempt + 1] * 8
    d.tick(since + 1.0)
    assert d.poll_faults() == [] and [a.phase for a in d.axes] == ["arming"] * 8
    t = since + 1.0 + 1 / 64
    d.tick(t)
    detail = f"not in closed loop after {retries + 1} tries: {why}"
    assert d.poll_faults() == [DriveFault(t, name, "startup", detail) for name in NAMES]
    assert _frames(sent) == [] and [a.phase for a in d.axes] == ["failed"] * 8
    d.tick(t + 10.0)  # failed stays failed, silently
    assert d.poll_faults() == [] and _frames(sent) == []


def test_heartbeat_loss_is_reported_after_heartbeat_loss_ms_exactly() -> None:
    d, sent = _adapter(heartbeat_loss_ms=125)
    d.tick(0.0)
    _all_ready(d, 0.5)
    for n in NODES[2:]:
        d.handle(_hb(n, CLOSED), 0.625)
    d.quick_stop(0.5)  # stopped axes are watched too
    d.handle(_hb(0x10, CLOSED), 0.5)
    d.tick(0.625)  # 125 ms: not late yet
    assert d.poll_faults() == []
    d.tick(0.5 + 0.125 + 1 / 256)
    want = [DriveFault(0.5 + 0.125 + 1 / 256, n, "heartbeat", "none for 129 ms") for n in NAMES[:2]]
    assert d.poll_faults() == want
    assert [a.phase for a in d.axes] == ["failed"] * 2 + ["stopped"] * 6
    d.tick(0.75)
    assert d.poll_faults() == []  # reported once
    d.tick(1.5)  # the others' last heartbeat: 0.625
    assert d.poll_faults() == [
        DriveFault(1.5, n, "heartbeat", "none for 875 ms") for n in NAMES[2:]
    ]


def test_an_unfed_axis_gets_its_setpoint_at_half_the_watchdog_time() -> None:
    """consumer_ms = 125: a ready axis that nothing reached for 62.5 ms gets its set-point
    again (traction: the last speed, 0 before any command; steering: the last angle, or held
    at its estimate before any command)."""
    d, sent = _adapter(consumer_ms=125, heartbeat_loss_ms=1000)
    d.tick(0.0)  # arming: every axis last reached at 0
    _frames(sent)
    _all_ready(d, 0.03125)
    for i, n in enumerate(NODES):
        d.handle(_est(n, 0.25 * i, 0.0), 0.03125)
    d.tick(0.0625 - 1 / 1024)
    assert _frames(sent) == []
    d.tick(0.0625)
    hold = []
    for i, a in enumerate(d.axes):
        if a.kind == "traction":
            hold.append((a.cfg.node_id << 5 | 0x00D, _f32(0.0) + "00000000"))
        else:
            hold.append((a.cfg.node_id << 5 | 0x00C, _f32(0.25 * i) + "00000000"))
    assert _frames(sent) == hold
    wheels = [(0.5, 0.1), (-0.25, -0.2), (1.0, 0.3), (0.125, -0.4)]
    d.command(0.25, wheels)
    want = _setpoint_frames(d, wheels)
    assert _frames(sent) == want
    d.tick(0.25)  # the same time as the commands: nothing again
    d.tick(0.3125 - 1 / 1024)
    assert _frames(sent) == []
    d.tick(0.3125)
    assert _frames(sent) == want  # each wheel's own set-points
    d.quick_stop(0.375)
    stop = [(f[0], _f32(0.0) + "00000000") if i % 2 == 0 else hold[i] for i, f in enumerate(want)]
    assert _frames(sent) == stop  # zero speed, steering held at its estimate
    d.command(0.40625, wheels)  # stopped: commands do not move it
    assert _frames(sent) == stop
    d.tick(0.46875)
    assert _frames(sent) == stop  # the stopped axes are fed as well
    assert [a.last_sent for a in d.axes] == [0.46875] * 8


def test_feedback_is_the_estimates_in_wheel_units() -> None:
    traction = AxisScaling(gear_ratio=8.0, direction=-1)
    steering = AxisScaling(gear_ratio=4.0, offset=0.125)
    wheel = WheelConfig(AxisConfig(0, traction), AxisConfig(0, steering))
    d = OdriveDrives(DrivesConfig(protocol="odrive", RL=wheel), lambda m: None)
    assert [(f.axis, f.ready, f.state) for f in d.feedback()] == [(n, False, "init") for n in NAMES]
    assert all(math.isnan(f.value) for f in d.feedback())
    d.tick(0.0)
    _all_ready(d, 0.0625)
    d.handle(_est(0x14, 1.5, -2.0), 0.0625)
    d.handle(_est(0x15, 0.75, 3.0), 0.0625)
    fb = d.feedback()
    traction, steering = d.axes[4].cfg.scaling, d.axes[5].cfg.scaling  # units resolved: rev
    assert (
        fb[4].value == traction.raw_to_speed(-2.0) == pytest.approx(2.0 * 2 * math.pi * 0.1 / 8.0)
    )
    assert fb[5].value == steering.raw_to_angle(0.75) != 0
    assert [(f.axis, f.ready, f.state) for f in fb] == [(n, True, "ready") for n in NAMES]


def test_handle_takes_only_odrive_frames_of_its_nodes() -> None:
    d, sent = _adapter()
    d.tick(0.0)
    assert not d.handle(_msg(0x08, 0x001, bytes(8)), 0.0)  # 0x101: not an ODrive axis here
    assert not d.handle(can.Message(arbitration_id=0x110, data=bytes(8), is_extended_id=False), 0.0)
    assert d.handle(_msg(0x10, 0x001, b"\x00"), 0.0)  # ours, malformed: counted, dropped
    assert d.codec.rejected == 1 and d.axes[0].phase == "arming"
    assert d.handle(_msg(0x10, 0x003, bytes(8)), 0.0)  # Get_Error: ours, nothing to do
    assert d.poll_faults() == []


def test_assume_ready_is_a_closed_loop_heartbeat_at_now() -> None:
    """A re-run's drives: as if every axis had reported closed loop at ``now``, later
    events and fault texts included."""
    cfg = DrivesConfig(protocol="odrive", startup=StartupParams(step_timeout=0.25, retries=0))
    runs = []
    for assume in (True, False):
        sent: list[can.Message] = []
        d = OdriveDrives(cfg, sent.append)
        if assume:
            d.assume_ready(0.5)
        else:
            d.tick(0.0)
            _all_ready(d, 0.5)
        assert d.ready
        d.tick(0.5 + 0.15 + 1 / 64)  # heartbeat lost
        d.recover(0.75)
        d.tick(0.75)  # re-armed
        d.tick(1.75 + 1 / 64)  # start-up timeout
        runs.append([(f.t, f.axis, f.kind, f.detail) for f in d.poll_faults()])
    assert runs[0] == runs[1]
    assert runs[0][-1][3] == "not in closed loop after 1 tries: Axis_State 8"


def test_recover_rearms_failed_and_stopped_axes_with_fresh_retries() -> None:
    d, sent = _adapter(startup=StartupParams(step_timeout=0.25, retries=1))
    d.tick(0.0)
    _all_ready(d, 0.0625)
    d.handle(_hb(0x12, IDLE), 0.125)  # FR traction left closed loop
    assert len(d.poll_faults()) == 1
    d.quick_stop(0.125)
    assert [a.phase for a in d.axes] == ["stopped"] * 2 + ["failed"] + ["stopped"] * 5
    _frames(sent)
    d.recover(0.25)
    assert [a.phase for a in d.axes] == ["init"] * 8 and not d.ready
    d.tick(0.25)
    want = []
    for i, n in enumerate(NODES):
        want += _arm_frames(n, traction=i % 2 == 0)
    assert _frames(sent) == want
    # fresh retries: one re-arm after 1 s, the failure only after the second second
    d.tick(1.25 + 1 / 64)
    assert len(_frames(sent)) == 24 and d.poll_faults() == []
    d.tick(2.25 + 1 / 32)
    faults = d.poll_faults()
    assert len(faults) == 8
    assert faults[2].detail == "not in closed loop after 2 tries: Axis_State 1"
    assert faults[0].detail == "not in closed loop after 2 tries: Axis_State 8"
    # recovered axes follow again, without the quick stop
    d.recover(3.0)
    d.tick(3.0)
    _all_ready(d, 3.0625)
    _frames(sent)
    wheels = [(0.5, 0.1), (-0.25, -0.2), (1.0, 0.3), (0.125, -0.4)]
    d.command(3.0625, wheels)
    assert d.ready and _frames(sent) == _setpoint_frames(d, wheels)


def test_recover_of_running_axes_keeps_them_running() -> None:
    d, sent = _adapter()
    d.tick(0.0)
    _all_ready(d, 0.0625)
    d.recover(0.125)  # nothing failed or stopped: they stay ready
    d.tick(0.125)
    assert d.ready and d.poll_faults() == []


# ------------------------------------------------------------------------------- the twin


def _twin(**cfg: object) -> tuple[OdriveTwin, list[can.Message], list[DriveUnitModel]]:
    sent: list[can.Message] = []
    models = [DriveUnitModel(DriveParams(), 0.01) for _ in range(4)]
    twin = OdriveTwin(DrivesConfig(protocol="odrive", **cfg), sent.append, models)  # type: ignore[arg-type]
    return twin, sent, models


def _state_req(node: int, state: int) -> can.Message:
    return _msg(node, 0x007, struct.pack("<II", state, 0))


def test_twin_ids() -> None:
    twin, _, _ = _twin()
    cmds = (0x002, 0x007, 0x00B, 0x00C, 0x00D, 0x016, 0x018)
    assert twin.receive_ids() == {n << 5 | c for n in NODES for c in cmds}


def test_twin_axis_state_requests_and_their_heartbeat() -> None:
    twin, sent, _ = _twin()
    a = twin.axes[0]
    assert twin.handle(_state_req(0x10, CLOSED), 0.0)
    assert a.state == CLOSED and _frames(sent) == [(0x201, _hb(0x10, CLOSED).data.hex())]
    twin.handle(_state_req(0x10, 3), 0.0)  # FULL_CALIBRATION_SEQUENCE: not emulated, ignored
    assert a.state == CLOSED and _frames(sent) == [(0x201, "0000000008000000")]
    twin.handle(_state_req(0x10, IDLE), 0.0)
    assert a.state == IDLE and _frames(sent) == [(0x201, "0000000001000000")]
    twin.inject("axis_error", "FL")
    twin.handle(_state_req(0x10, CLOSED), 0.0)  # refused while the error stands
    assert a.state == IDLE and _frames(sent) == [(0x201, "2000000001000000")]
    twin.handle(_msg(0x10, 0x018, b"\x00"), 0.0)  # Clear_Errors
    assert a.error == 0 and _frames(sent) == []
    twin.handle(_state_req(0x10, CLOSED), 0.0)
    assert a.state == CLOSED and _frames(sent) == [(0x201, "0000000008000000")]
    twin.handle(_msg(0x10, 0x00B, struct.pack("<II", 2, 2)), 0.0)
    assert a.control_mode == 2
    twin.inject("silent", "FL")
    twin.handle(_state_req(0x10, IDLE), 0.0)
    assert a.state == IDLE and _frames(sent) == []  # a silent axis does not answer
    assert not twin.handle(_msg(0x08, 0x007, bytes(8)), 0.0)  # not an axis of the twin
    assert twin.handle(_msg(0x11, 0x007, b"\x08"), 0.0)  # ours, malformed: dropped
    assert twin.codec.rejected == 1 and twin.axes[1].state == IDLE


def test_twin_setpoints_reach_only_their_kind_and_estop() -> None:
    twin, sent, models = _twin()
    for n in NODES[:2]:
        twin.handle(_state_req(n, CLOSED), 0.0)
    _frames(sent)
    vel = _msg(0x10, 0x00D, struct.pack("<ff", 2.0, 0.0))
    pos = _msg(0x11, 0x00C, struct.pack("<fhh", 0.125, 0, 0))
    twin.handle(_msg(0x11, 0x00D, struct.pack("<ff", 3.0, 0.0)), 0.0)  # velocity to steering
    twin.handle(_msg(0x10, 0x00C, struct.pack("<fhh", 0.5, 0, 0)), 0.0)  # position to traction
    assert [twin.axes[0].input, twin.axes[1].input] == [0.0, 0.0]
    assert twin.take_setpoints() == [] and twin.axes[0].error == 0
    twin.handle(vel, 0.0)
    assert twin.take_setpoints() == []  # half a wheel
    twin.handle(pos, 0.0)
    assert twin.take_setpoints() == [0] and twin.axes[0].input == 2.0
    t, s = twin.axes[0].cfg.scaling, twin.axes[1].cfg.scaling
    assert twin.setpoint(0) == (t.raw_to_speed(2.0), s.raw_to_angle(0.125), True)
    assert _frames(sent) == [] and all(a.error == 0 for a in twin.axes)
    twin.inject("axis_error", "FL", "steering")
    twin.handle(_msg(0x11, 0x002, b""), 0.25)  # Estop: its error bit beside the others
    assert twin.axes[1].error == DRV_FAULT | ESTOP and twin.axes[1].state == IDLE
    twin.axes[0].error = WATCHDOG
    twin.handle(_msg(0x10, 0x002, b""), 0.25)
    assert twin.axes[0].error == WATCHDOG | ESTOP and twin.axes[0].state == IDLE
    assert twin.setpoint(0) == (0.0, models[0].angle, False)


def test_twin_setpoint_per_wheel_and_axis_state() -> None:
    twin, _, models = _twin()
    raws = [(0.5, 0.0625), (-1.0, -0.125), (1.5, 0.1875), (2.0, -0.25)]
    for u, (v, p) in enumerate(raws):
        twin.handle(_msg(NODES[2 * u], 0x00D, struct.pack("<ff", v, 0.0)), 0.0)
        twin.handle(_msg(NODES[2 * u + 1], 0x00C, struct.pack("<fhh", p, 0, 0)), 0.0)
        models[u].angle = 0.01 * (u + 1)
    for u in (0, 1, 2):
        twin.handle(_state_req(NODES[2 * u], CLOSED), 0.0)
    for u in (0, 1, 3):
        twin.handle(_state_req(NODES[2 * u + 1], CLOSED), 0.0)
    got = [twin.setpoint(u) for u in range(4)]
    t = [twin.axes[2 * u].cfg.scaling for u in range(4)]
    s = [twin.axes[2 * u + 1].cfg.scaling for u in range(4)]
    assert got == [
        (t[0].raw_to_speed(0.5), s[0].raw_to_angle(0.0625), True),
        (t[1].raw_to_speed(-1.0), s[1].raw_to_angle(-0.125), True),
        (t[2].raw_to_speed(1.5), 0.03, False),  # steering idle: held where it is
        (0.0, s[3].raw_to_angle(-0.25), False),  # traction idle: no speed
    ]
    twin.tick(0.0)  # the models are commanded alike
    cmds = [(m.cmd_speed, m.cmd_angle, m.enable) for m in models]
    assert cmds == [(sp, pytest.approx(an), en) for sp, an, en in got]


def test_twin_watchdog_trips_after_consumer_ms_exactly() -> None:
    twin, sent, models = _twin(consumer_ms=125)
    for n in NODES:
        twin.handle(_state_req(n, CLOSED), 0.5)
    twin.handle(_state_req(0x17, IDLE), 0.5)  # an idle axis has no watchdog
    twin.axes[1].error = DRV_FAULT  # an error already there stays
    twin.tick(0.625)
    assert twin.watchdog_trips == 0 and all(a.state == CLOSED for a in twin.axes[:7])
    twin.handle(_msg(0x10, 0x018, b"\x00"), 0.5625)  # any message feeds it
    twin.tick(0.625 + 1 / 512)
    assert twin.watchdog_trips == 6
    assert [a.state for a in twin.axes] == [CLOSED] + [IDLE] * 7
    assert [a.error for a in twin.axes] == [0, DRV_FAULT | WATCHDOG] + [WATCHDOG] * 5 + [0]
    assert not any(m.enable for m in models)
    fresh, _, _ = _twin(consumer_ms=125)
    fresh.axes[0].state = CLOSED  # closed loop but never reached by a message: not armed
    fresh.tick(10.0)
    assert fresh.watchdog_trips == 0


def test_twin_feedback_frames_each_tick_and_heartbeats_on_their_period() -> None:
    twin, sent, models = _twin(drive_heartbeat_ms=125, heartbeat_loss_ms=250, consumer_ms=250)
    for m, v in zip(models, (0.5, -0.25, 1.0, 0.0), strict=True):
        m.speed, m.angle = v, v / 2
    twin.inject("silent", "FR", "steering")
    twin.axes[2].error = WATCHDOG

    def estimates() -> list[tuple[int, str]]:
        out = []
        for i, a in enumerate(twin.axes):
            if a.silent:
                continue
            m, sc = models[i // 2], a.cfg.scaling
            if a.kind == "traction":
                data = struct.pack("<ff", 0.0, sc.speed_to_raw(m.speed).raw)
            else:
                data = struct.pack("<ff", sc.angle_to_raw(m.angle).raw, 0.0)
            out.append((a.cfg.node_id << 5 | 0x009, data.hex()))
        return out

    def heartbeats() -> list[tuple[int, str]]:
        return [
            (a.cfg.node_id << 5 | 0x001, _hb(a.cfg.node_id, a.state, a.error).data.hex())
            for a in twin.axes
            if not a.silent
        ]

    def by_id(frames: list[tuple[int, str]]) -> list[tuple[int, str]]:
        return sorted(frames)

    twin.tick(0.0)
    assert by_id(_frames(sent)) == by_id(estimates() + heartbeats())
    twin.tick(0.0)  # time held: nothing more
    assert _frames(sent) == []
    twin.tick(0.0625)
    assert by_id(_frames(sent)) == by_id(estimates())
    twin.tick(0.125)  # 125 ms: the next heartbeat
    assert by_id(_frames(sent)) == by_id(estimates() + heartbeats())
    twin.tick(0.2499)
    assert by_id(_frames(sent)) == by_id(estimates())
    twin.tick(0.25)
    assert by_id(_frames(sent)) == by_id(estimates() + heartbeats())


def test_twin_clock_restart_restarts_heartbeats_and_watchdog() -> None:
    """The robot's run restarts the clock at 0 after its wait: heartbeats and the watchdog
    count from the restart, not from the old clock's times."""
    twin, sent, _ = _twin(consumer_ms=125)
    for n in NODES:
        twin.handle(_state_req(n, CLOSED), 5.0)
    twin.inject("power_cycle", "RR", "steering")
    twin.tick(5.0)
    _frames(sent)
    twin.tick(0.0)  # restart
    frames = _frames(sent)
    assert sum(1 for fid, _ in frames if fid & 0x1F == 0x001) == 8  # heartbeats at once
    twin.tick(0.125)
    assert twin.watchdog_trips == 0
    twin.tick(0.125 + 1 / 512)
    assert twin.watchdog_trips == 7  # not the power-cycled (idle) axis


def test_twin_inject() -> None:
    twin, _, _ = _twin()
    for n in NODES:
        twin.handle(_state_req(n, CLOSED), 0.0)
    twin.axes[0].error = WATCHDOG
    twin.inject("fault_bit", "FL")
    twin.inject("axis_error", "FR", "steering")
    assert (twin.axes[0].state, twin.axes[0].error) == (IDLE, WATCHDOG | DRV_FAULT)
    assert (twin.axes[3].state, twin.axes[3].error) == (IDLE, DRV_FAULT)
    a = twin.axes[4]
    twin.handle(_msg(0x14, 0x00B, struct.pack("<II", 2, 2)), 0.0)
    twin.handle(_msg(0x14, 0x00D, struct.pack("<ff", 2.0, 0.0)), 0.0)
    a.error = DRV_FAULT
    twin.inject("power_cycle", "RL")
    assert (a.state, a.error, a.input, a.control_mode) == (IDLE, 0, 0.0, 0)
    assert math.isnan(a.last_msg)
    twin.handle(_state_req(0x14, CLOSED), 1.0)  # re-armed: no old set-point survives
    assert twin.setpoint(2)[0] == 0.0
    with pytest.raises(ValueError, match="inject: ODrive has no fault 'emcy'"):
        twin.inject("emcy", "RR")


def test_twin_holds_the_angle_on_a_non_finite_position_setpoint() -> None:
    """A Set_Input_Pos whose float is NaN (a bad frame; the controller never sends one) must
    not reach the wheel model as a NaN angle: the steering holds where it is."""
    twin, _, models = _twin()
    for n in NODES[:2]:
        twin.handle(_state_req(n, CLOSED), 0.0)
    models[0].angle = 0.2
    twin.handle(_msg(0x11, 0x00C, struct.pack("<fhh", math.nan, 0, 0)), 0.0)
    assert twin.setpoint(0) == (0.0, 0.2, True)
    twin.tick(0.0)
    assert models[0].cmd_angle == pytest.approx(0.2) and models[0].invalid_commands == 0
