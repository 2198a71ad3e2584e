"""ODrive CANSimple (firmware 0.6): the controller's adapter and the emulated twin.

Per axis the adapter sends Clear_Errors, Set_Controller_Mode (traction: VELOCITY_CONTROL with
VEL_RAMP input; steering: POSITION_CONTROL with POS_FILTER) and Set_Axis_State
CLOSED_LOOP_CONTROL, and the axis is ready once its Heartbeat reports CLOSED_LOOP_CONTROL
with no Axis_Error. Then one Set_Input_Vel / Set_Input_Pos per tick, which also feeds the
axis watchdog: firmware 0.5.6 ``Firmware/communication/can/can_simple.cpp`` calls
``axis.watchdog_feed()`` for every message to the axis. Enable the watchdog on a real ODrive
(``axis.config.enable_watchdog = True``, ``axis.config.watchdog_timeout`` = ``consumer_ms``)
with odrivetool (docs/drives.md): it expires with ODRIVE_ERROR_WATCHDOG_TIMER_EXPIRED and
the axis disarms, so a robot whose controller died stops.

Feedback closes the safety loop: an Axis_Error bit, an axis leaving CLOSED_LOOP_CONTROL, or a
heartbeat later than ``heartbeat_loss_ms`` is a :class:`~hilbridge.drives.base.DriveFault`.
ODrive sends no boot-up message: a power-cycled axis is seen as IDLE (left closed loop) and
is not re-armed until :meth:`OdriveDrives.recover`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import can

from hilbridge.codec.odrive import (
    AXIS_STATE_CLOSED_LOOP_CONTROL,
    AXIS_STATE_IDLE,
    CONTROL_MODE_POSITION,
    CONTROL_MODE_VELOCITY,
    INPUT_MODE_POS_FILTER,
    INPUT_MODE_VEL_RAMP,
    ODRIVE_ERROR_DRV_FAULT,
    ODRIVE_ERROR_WATCHDOG_TIMER_EXPIRED,
    OdriveCodec,
    SetpointEncoder,
)
from hilbridge.core.drive import DriveUnitModel
from hilbridge.drives.base import AxisFeedback, Drives, DriveTwin, Send, Traffic, _axis_name
from hilbridge.drives.config import UNITS, AxisConfig, DrivesConfig
from hilbridge.idplan import IdUse, odrive_ids

__all__ = ["OdriveDrives", "OdriveTwin"]

#: the set-point message and signal of each axis kind
_SETPOINT = {"traction": ("Set_Input_Vel", "Input_Vel"), "steering": ("Set_Input_Pos", "Input_Pos")}


@dataclass
class _Axis:
    unit: str
    kind: str
    cfg: AxisConfig
    name: str
    phase: str = "init"  # init -> arming -> ready | stopped | failed
    attempt: int = 0
    since: float = math.nan
    last_hb: float = math.nan
    state: int = 0
    error: int = 0
    value: float = math.nan  # wheel units
    seen_hb: bool = False
    last_sent: float = -math.inf  # the last frame to this axis (it feeds the axis watchdog)
    # Set_Input_Vel / Set_Input_Pos packed with struct (codec.setpoint_encoder); None: encode
    setpoint: SetpointEncoder | None = None


class OdriveDrives(Drives):
    """The controller's ODrive adapter (eight axes, one CANSimple node ID each)."""

    name = "odrive"

    def __init__(self, config: DrivesConfig, send: Send) -> None:
        super().__init__(config, send)
        self.axes = [_Axis(u, k, a, _axis_name(u, k, a.node_id)) for u, k, a in config.axes()]
        self._by_node = {a.cfg.node_id: a for a in self.axes}
        self.codec = OdriveCodec(self._by_node)
        #: the set-points' struct fast path (False: cantools encode, e.g. to compare costs)
        self.fast_setpoints = True
        for a in self.axes:
            command, signal = _SETPOINT[a.kind]
            a.setpoint = self.codec.setpoint_encoder(a.cfg.node_id, command, signal)
        self._stopped = False
        # before the first command: zero speed, steering held where it is (no surprise move)
        self._setpoints: list[tuple[float, float]] = [(0.0, math.nan)] * 4
        self._now = 0.0

    def receive_ids(self) -> frozenset[int]:
        return frozenset(n << 5 | cmd for n in self._by_node for cmd in (0x001, 0x003, 0x009))

    def _send(self, axis: _Axis, command: str, **signals: float) -> None:
        axis.last_sent = self._now
        self.send(self.codec.encode(axis.cfg.node_id, command, **signals))

    def _arm(self, now: float, a: _Axis) -> None:
        velocity = a.kind == "traction"
        self._send(a, "Clear_Errors", Identify=0)
        self._send(
            a,
            "Set_Controller_Mode",
            Control_Mode=CONTROL_MODE_VELOCITY if velocity else CONTROL_MODE_POSITION,
            Input_Mode=INPUT_MODE_VEL_RAMP if velocity else INPUT_MODE_POS_FILTER,
        )
        self._send(a, "Set_Axis_State", Axis_Requested_State=AXIS_STATE_CLOSED_LOOP_CONTROL)
        a.phase, a.since = "arming", now

    def handle(self, msg: can.Message, now: float) -> bool:
        if msg.arbitration_id not in self.codec.frame_ids():
            return False
        f = self.codec.decode(msg)
        if f is None or f.node_id not in self._by_node:
            return True
        a = self._by_node[f.node_id]
        if f.command == "Heartbeat":
            a.last_hb, a.seen_hb = now, True
            a.state, a.error = int(f.signals["Axis_State"]), int(f.signals["Axis_Error"])
            if a.phase == "ready":
                if a.error:
                    self._fail(now, a, "axis_error", f"Axis_Error 0x{a.error:08X}")
                elif a.state != AXIS_STATE_CLOSED_LOOP_CONTROL:
                    self._fail(now, a, "left_enabled", f"Axis_State {a.state} (not closed loop)")
            elif a.phase == "arming" and a.state == AXIS_STATE_CLOSED_LOOP_CONTROL and not a.error:
                a.phase = "ready"
        elif f.command == "Get_Encoder_Estimates":
            s = a.cfg.scaling
            if a.kind == "traction":
                a.value = s.raw_to_speed(f.signals["Vel_Estimate"])
            else:
                a.value = s.raw_to_angle(f.signals["Pos_Estimate"])
        return True

    def _fail(self, now: float, a: _Axis, kind: str, detail: str) -> None:
        a.phase = "failed"
        self._fault(now, a.name, kind, detail)

    def tick(self, now: float) -> None:
        self._now = now
        p = self.config.startup
        # an enabled axis whose watchdog (consumer_ms) nobody fed for half of its timeout
        # (ready before the others, INIT, no set-points yet) gets its set-point again: the
        # watchdog must see the controller alive, as a CiA 402 consumer sees its heartbeat;
        # while the controller commands every tick this sends nothing
        feed = self.config.consumer_time / 2
        for i, a in enumerate(self.axes):
            if a.phase in ("ready", "stopped") and not a.last_sent <= now < a.last_sent + feed:
                self._send_setpoint(a, i // 2)
        for a in self.axes:
            if a.phase == "init":
                self._arm(now, a)
            elif a.phase == "arming" and now - a.since > p.step_timeout * 4:
                if a.attempt < p.retries:
                    a.attempt += 1
                    self._arm(now, a)
                else:
                    why = (
                        f"Axis_Error 0x{a.error:08X}"
                        if a.error
                        else f"Axis_State {a.state}"
                        if a.seen_hb
                        else "no heartbeat"
                    )
                    self._fail(
                        now, a, "startup", f"not in closed loop after {a.attempt + 1} tries: {why}"
                    )
            if (
                a.phase in ("ready", "stopped")
                and math.isfinite(a.last_hb)
                and now - a.last_hb > self.config.heartbeat_loss
            ):
                self._fail(now, a, "heartbeat", f"none for {(now - a.last_hb) * 1e3:.0f} ms")

    def command(
        self, now: float, wheels: Sequence[tuple[float, float]], brake: bool = False
    ) -> None:
        self._now = now
        self._setpoints = list(wheels)
        for i in range(len(UNITS)):
            for a in self.axes[2 * i : 2 * i + 2]:
                if a.phase in ("ready", "stopped"):
                    self._send_setpoint(a, i)

    def _send_setpoint(self, a: _Axis, unit: int) -> None:
        speed, angle = (0.0, math.nan) if self._stopped else self._setpoints[unit]
        s = a.cfg.scaling
        if a.kind == "traction":
            raw = s.speed_to_raw(speed).raw
        else:
            target = angle if math.isfinite(angle) else a.value
            if not math.isfinite(target):
                return
            raw = s.angle_to_raw(target).raw
        encode = a.setpoint
        if encode is not None and self.fast_setpoints:
            # = _send(a, command, **{signal: raw}), eight per tick (test_odrive_fast.py)
            a.last_sent = self._now
            self.send(encode(raw))
        else:
            command, signal = _SETPOINT[a.kind]
            self._send(a, command, **{signal: raw})

    def quick_stop(self, now: float) -> None:
        """Zero velocity along the VEL_RAMP ramp; steering held; kept until :meth:`recover`."""
        self._stopped = True
        for a in self.axes:
            if a.phase == "ready":
                a.phase = "stopped"
        self.command(now, self._setpoints)

    @property
    def ready(self) -> bool:
        return not self._stopped and all(a.phase == "ready" for a in self.axes)

    def feedback(self) -> list[AxisFeedback]:
        return [AxisFeedback(a.name, a.phase == "ready", a.value, a.phase) for a in self.axes]

    def recover(self, now: float) -> None:
        self._stopped = False
        for a in self.axes:
            a.attempt = 0
            a.last_hb = math.nan
            if a.phase in ("failed", "stopped"):
                a.phase = "init"

    def setpoint_ids(self) -> dict[int, tuple[int, str]]:
        out = {}
        for i, a in enumerate(self.axes):
            cmd, name = (
                (0x00D, "Set_Input_Vel") if a.kind == "traction" else (0x00C, "Set_Input_Pos")
            )
            out[a.cfg.node_id << 5 | cmd] = (i // 2, f"Node{a.cfg.node_id}_{name}")
        return out

    def sent_ids(self) -> frozenset[int]:
        return frozenset(
            a.cfg.node_id << 5 | c for a in self.axes for c in (0x007, 0x00B, 0x00C, 0x00D, 0x018)
        )

    def assume_ready(self, now: float) -> None:
        for a in self.axes:
            a.phase, a.last_hb, a.seen_hb = "ready", now, True
            a.state = AXIS_STATE_CLOSED_LOOP_CONTROL

    def id_uses(self) -> list[IdUse]:
        out: list[IdUse] = []
        for a in self.axes:
            out += odrive_ids(a.cfg.node_id, f"{a.unit} {a.kind}")
        return out

    def traffic(self, rate_hz: float) -> list[Traffic]:
        hb = self.config.drive_heartbeat_ms
        out = []
        for a in self.axes:
            n = a.cfg.node_id
            sp = "Set_Input_Vel" if a.kind == "traction" else "Set_Input_Pos"
            out += [
                Traffic(
                    f"Node{n}_{sp}",
                    n << 5 | (0x00D if a.kind == "traction" else 0x00C),
                    8,
                    tick_divider=1,
                ),
                Traffic(f"Node{n}_Get_Encoder_Estimates", n << 5 | 0x009, 8, tick_divider=1),
                Traffic(f"Node{n}_Heartbeat", n << 5 | 0x001, 8, cycle_time_ms=hb),
            ]
        return out


# ---------------------------------------------------------------------------- the twin


@dataclass
class _TwinAxis:
    unit: str
    kind: str
    cfg: AxisConfig
    state: int = AXIS_STATE_IDLE
    error: int = 0
    control_mode: int = 0
    input: float = 0.0  # raw: rev/s (traction) or rev (steering)
    last_msg: float = math.nan
    next_hb: float = 0.0
    silent: bool = False
    pos: float = 0.0  # integrated traction position (rev)
    faults: list[str] = field(default_factory=list)


class OdriveTwin(DriveTwin):
    """Eight emulated ODrive axes over the four drive-unit models.

    The watchdog (``consumer_ms``) is armed in closed loop and fed by any message to the
    axis; on expiry the axis reports ODRIVE_ERROR_WATCHDOG_TIMER_EXPIRED, goes IDLE and its
    wheel ramps down (``DriveParams.brake_decel``). Heartbeats every ``drive_heartbeat_ms``,
    encoder estimates every tick.
    """

    name = "odrive"

    def __init__(self, config: DrivesConfig, send: Send, models: Sequence[DriveUnitModel]) -> None:
        super().__init__(config, send, models)
        self.axes = [_TwinAxis(u, k, a) for u, k, a in config.axes()]
        self._by_node = {a.cfg.node_id: a for a in self.axes}
        self.codec = OdriveCodec(self._by_node)
        self.watchdog_trips = 0
        self._last_tick = -math.inf

    def receive_ids(self) -> frozenset[int]:
        return frozenset(
            n << 5 | cmd
            for n in self._by_node
            for cmd in (0x002, 0x007, 0x00B, 0x00C, 0x00D, 0x016, 0x018)
        )

    def handle(self, msg: can.Message, now: float) -> bool:
        if msg.arbitration_id not in self.codec.frame_ids():
            return False
        f = self.codec.decode(msg)
        if f is None or f.node_id not in self._by_node:
            return True
        a = self._by_node[f.node_id]
        a.last_msg = now  # any message feeds the watchdog (can_simple.cpp)
        sig = f.signals
        if f.command == "Set_Axis_State":
            want = int(sig["Axis_Requested_State"])
            if want == AXIS_STATE_IDLE or (want == AXIS_STATE_CLOSED_LOOP_CONTROL and not a.error):
                a.state = want
            self._heartbeat(a)  # the twin reports a state request at once (no time needed)
        elif f.command == "Clear_Errors":
            a.error = 0
        elif f.command == "Set_Controller_Mode":
            a.control_mode = int(sig["Control_Mode"])
        elif f.command == "Set_Input_Vel" and a.kind == "traction":
            a.input = sig["Input_Vel"]
            self._setpoint_arrived(UNITS.index(a.unit), a.kind)
        elif f.command == "Set_Input_Pos" and a.kind == "steering":
            a.input = sig["Input_Pos"]
            self._setpoint_arrived(UNITS.index(a.unit), a.kind)
        elif f.command == "Estop":
            a.error |= 0x02000000  # ODRIVE_ERROR_ESTOP_REQUESTED
            a.state = AXIS_STATE_IDLE
        return True

    def _heartbeat(self, a: _TwinAxis) -> None:
        if not a.silent:
            self.send(
                self.codec.encode(
                    a.cfg.node_id, "Heartbeat", Axis_Error=a.error, Axis_State=a.state
                )
            )

    def setpoint(self, unit: int) -> tuple[float, float, bool]:
        t, s = self.axes[2 * unit], self.axes[2 * unit + 1]
        m = self.models[unit]
        closed_t = t.state == AXIS_STATE_CLOSED_LOOP_CONTROL
        closed_s = s.state == AXIS_STATE_CLOSED_LOOP_CONTROL
        speed = t.cfg.scaling.raw_to_speed(t.input) if closed_t else 0.0
        angle = s.cfg.scaling.raw_to_angle(s.input) if closed_s else m.angle
        return speed, angle if math.isfinite(angle) else m.angle, closed_t and closed_s

    def _apply(self, now: float) -> None:
        for i, m in enumerate(self.models):
            t, s = self.axes[2 * i], self.axes[2 * i + 1]
            closed = t.state == AXIS_STATE_CLOSED_LOOP_CONTROL
            speed = t.cfg.scaling.raw_to_speed(t.input) if closed else 0.0
            if s.state == AXIS_STATE_CLOSED_LOOP_CONTROL:
                angle = s.cfg.scaling.raw_to_angle(s.input)
            else:
                angle = m.angle
            if not math.isfinite(angle):  # a NaN Set_Input_Pos: held, as setpoint() does
                angle = m.angle
            m.command(
                now, speed, angle, enable=closed and s.state == AXIS_STATE_CLOSED_LOOP_CONTROL
            )

    def tick(self, now: float) -> None:
        timeout = self.config.consumer_time
        if now < self._last_tick:  # the clock restarted (the robot's run after its wait)
            self._last_tick = -math.inf
            for a in self.axes:
                a.next_hb = min(a.next_hb, now)
                a.last_msg = min(a.last_msg, now) if math.isfinite(a.last_msg) else a.last_msg
        for a in self.axes:
            if (
                a.state == AXIS_STATE_CLOSED_LOOP_CONTROL
                and math.isfinite(a.last_msg)
                and now - a.last_msg > timeout
            ):
                a.error |= ODRIVE_ERROR_WATCHDOG_TIMER_EXPIRED
                a.state = AXIS_STATE_IDLE
                self.watchdog_trips += 1
        self._apply(now)
        if now <= self._last_tick:
            return  # time held (a lockstep start-up): feedback once per tick time
        self._last_tick = now
        hb = self.config.drive_heartbeat_ms / 1000.0
        for i, a in enumerate(self.axes):
            if a.silent:
                continue
            m = self.models[i // 2]
            sc = a.cfg.scaling
            if a.kind == "traction":
                vel = sc.speed_to_raw(m.speed).raw
                pos = a.pos
            else:
                vel = 0.0
                pos = sc.angle_to_raw(m.angle).raw
            self.send(
                self.codec.encode(
                    a.cfg.node_id, "Get_Encoder_Estimates", Pos_Estimate=pos, Vel_Estimate=vel
                )
            )
            if now >= a.next_hb:
                a.next_hb = now + hb
                self.send(
                    self.codec.encode(
                        a.cfg.node_id, "Heartbeat", Axis_Error=a.error, Axis_State=a.state
                    )
                )

    def inject(self, fault: str, unit: str, axis: str = "traction", now: float = 0.0) -> None:
        a = self.axes[2 * UNITS.index(unit) + (axis == "steering")]
        a.faults.append(fault)
        if fault in ("axis_error", "fault_bit"):
            a.error |= ODRIVE_ERROR_DRV_FAULT
            a.state = AXIS_STATE_IDLE
        elif fault == "power_cycle":
            a.state, a.error, a.input, a.control_mode = AXIS_STATE_IDLE, 0, 0.0, 0
            a.last_msg = math.nan
        elif fault == "silent":
            a.silent = True
        else:
            raise ValueError(f"inject: ODrive has no fault {fault!r}")
