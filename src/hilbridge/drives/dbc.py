"""The ``dbc`` protocol: hilbridge's own frames (``WheelCmd_*`` out, ``DriveStatus_*`` back).

Our own drive units (the virtual robot's, or firmware written to dbc/hilbridge.dbc) take one
``WheelCmd`` frame per wheel and tick, speed and angle in wheel units with the E2E CRC and
counter, and report a ``DriveStatus`` frame every ``HilTickDivider`` ticks. They have no
start-up to run: a unit follows the first command it receives, and its own watchdog stops
the wheel when the commands stop (``core/drive.py``). So :class:`DbcDrives` is always
ready until a fault, needs no service between set-points, and sends exactly the four
command frames of a tick: those of the node's codec (its DBC, its E2E counters), through
the codec's wheel command fast path (``Codec.encode_wheel``, tested against the generic
path in tests/codec/test_codec_fast_paths.py).

Feedback and faults
-------------------
The ``DriveStatus`` frames are decoded by the node's codec (the node's counters, its
real-time time base) and shown to the backend with :meth:`DbcDrives.observe`: they are the
axes' :meth:`~DbcDrives.feedback`, and they raise a
:class:`~hilbridge.drives.base.DriveFault` (the controller then goes to SAFE_STOP, latched
until an explicit, rate-limited recovery, and quick-stops every wheel):

* ``fault_bit``: a status with ``Fault`` set and ``Watchdog`` clear, at once, in any state
  (our units set ``Fault`` together with ``Watchdog`` for a watchdog trip: that one is the
  watchdog's, below);
* ``watchdog``: a status with ``Watchdog`` set while the controller drives the wheels (its
  last command had no brake: TRACKING, or DEGRADED coasting), from a wheel that has
  *acknowledged* the controller's commands: it reported ``Watchdog`` clear after this
  backend's first command. The start-up rule: a robot whose units tripped their watchdogs
  before this controller started (a restarted controller, a robot left powered) reports
  ``Watchdog`` set until the first commands arrive, and some statuses sent before they
  arrived are received after the controller began tracking; those do not count. Nor does a
  trip while the controller brakes (SAFE_STOP, INIT, exit): the wheels are being stopped
  anyway, and a bus that was off (whose commands could not be sent) must not latch a drive
  fault on top of its own SAFE_STOP;
* ``heartbeat``: while the controller drives the wheels, a wheel whose last status is
  older than :attr:`DbcDrives.status_timeout` = ``drives.heartbeat_loss_ms``, at least
  3 status periods (``HilTickDivider`` sensor periods each). Checked at every tick
  (:meth:`~DbcDrives.tick`, which the node calls after each tick's commands with the tick's
  own time: its position frame's event time, so a node that stalled with statuses in its
  queue does not judge them late), counted from the first status of any wheel (a node
  that never received a status, e.g. a bench without drive units, is not timed out).

Every fault is raised once per wheel until :meth:`DbcDrives.recover`; a fault still present
then faults again (never a silent re-enable: a wheel that acknowledged once stays armed). The
checks run in :meth:`~DbcDrives.observe` and :meth:`~DbcDrives.tick`, both called on the
received frames and the ticks, so a re-run of a capture makes the same decisions.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence

import can

from hilbridge.busload import message_period
from hilbridge.codec import Codec, DriveStatusFrame, DriveUnit, WheelCommandFrame
from hilbridge.core.drive import DriveUnitModel
from hilbridge.core.params import ControllerParams
from hilbridge.drives.base import AxisFeedback, Drives, DriveTwin, Send, Traffic
from hilbridge.drives.config import UNITS, DrivesConfig
from hilbridge.idplan import IdUse

__all__ = ["DRIVE_MESSAGES", "DbcDrives", "DbcTwin"]

#: name prefixes of the DBC messages that are this backend's (the plan's drive frames)
DRIVE_MESSAGES = ("WheelCmd_", "DriveStatus_")
#: the status timeout is at least this many status periods (one late status is no loss)
MIN_STATUS_PERIODS = 3


def _status_every(codec: Codec, period: float | None) -> tuple[float, int]:
    """(sensor period s, status every N sensor periods, at least 1) of our drive units on
    ``codec``: ``HilTickDivider``, else ``GenMsgCycleTime`` in periods, else 2."""
    if period is None:
        period = 1.0 / ControllerParams().rate_hz
    info = next(m for m in codec.message_info() if m.name == "DriveStatus_FL")
    p = message_period(info, 1.0 / period)
    return period, max(1, round(p / period)) if p is not None else 2


def _state(frame: DriveStatusFrame | None) -> str:
    if frame is None:
        return "no status"
    if frame.fault:
        return "fault"
    if frame.watchdog:
        return "watchdog"
    return "enabled" if frame.enabled else "disabled"


class DbcDrives(Drives):
    """Our own drive units on the node's DBC: four ``WheelCmd`` frames per tick.

    Parameters
    ----------
    config : DrivesConfig
        ``protocol = "dbc"``; the node IDs and scaling of the other protocols are not used
        (our frames carry wheel units). ``heartbeat_loss_ms``: the status timeout.
    send : callable
        Sends one ``can.Message`` through the node's endpoint.
    codec : Codec, optional
        The node's codec (default: a new one on the default DBC): the frames, and the E2E
        counters, of the node.
    saturated : collections.Counter, optional
        The node's count of saturated signals (``Endpoint.saturated``), by signal name.
    period : float, optional
        The node's sensor period (s; default: the default rate's): a status comes every
        ``HilTickDivider`` periods.
    """

    name = "dbc"
    startup = False
    service_interval = math.inf

    def __init__(
        self,
        config: DrivesConfig,
        send: Send,
        codec: Codec | None = None,
        saturated: Counter[str] | None = None,
        period: float | None = None,
    ) -> None:
        super().__init__(config, send)
        self.codec = codec if codec is not None else Codec()
        self.saturated: Counter[str] = saturated if saturated is not None else Counter()
        self._encode = self.codec.encode_wheel
        self._status: list[DriveStatusFrame | None] = [None] * len(UNITS)
        self._angles = [0.0] * len(UNITS)  # last commanded (quick stop holds them)
        period, n = _status_every(self.codec, period)
        #: a wheel's status older than this (s) while driving is a lost drive unit
        self.status_timeout = max(config.heartbeat_loss, MIN_STATUS_PERIODS * n * period)
        self._seen = [-math.inf] * len(UNITS)  # time of each wheel's last status
        self._first: float | None = None  # time of the first status of any wheel
        self._commanded = False  # this backend has sent a command
        self._driving = False  # its last command had no brake
        self._acked = [False] * len(UNITS)  # Watchdog clear seen after the first command
        self._faulted = [False] * len(UNITS)  # a fault raised, until recover()

    @classmethod
    def for_node(
        cls,
        config: DrivesConfig,
        send: Send,
        codec: Codec,
        saturated: Counter[str] | None = None,
        period: float | None = None,
    ) -> Drives:
        return cls(config, send, codec, saturated, period)

    def receive_ids(self) -> frozenset[int]:
        # DriveStatus frames are the node's codec's to decode (see observe)
        return frozenset()

    def handle(self, msg: can.Message, now: float) -> bool:
        return False

    def observe(self, frame: object, now: float) -> None:
        """A ``DriveStatus`` frame received at ``now`` (s): feedback, and its faults (see
        the module docstring)."""
        if not isinstance(frame, DriveStatusFrame):
            return
        u = int(frame.unit)
        self._status[u] = frame
        self._seen[u] = now
        if self._first is None:
            self._first = now
        if frame.watchdog:
            if self._driving and self._acked[u] and not self._faulted[u]:
                self._raise(now, u, "watchdog", "Watchdog set while driving: commands lost")
        elif frame.fault:
            if not self._faulted[u]:
                self._raise(now, u, "fault_bit", "Fault set")
        elif self._commanded:
            self._acked[u] = True

    def _raise(self, now: float, unit: int, kind: str, detail: str) -> None:
        self._faulted[unit] = True
        self._fault(now, f"{UNITS[unit]} drive unit", kind, f"DriveStatus_{UNITS[unit]} {detail}")

    def _check_lost(self, now: float) -> None:
        first = self._first
        if first is None:
            return
        limit = self.status_timeout
        for u, seen in enumerate(self._seen):
            age = now - (seen if seen > first else first)
            if age > limit * (1.0 + 1e-9) and not self._faulted[u]:
                self._raise(now, u, "heartbeat", f"missing for {age * 1e3:.0f} ms")

    def tick(self, now: float) -> None:
        """At the controller's tick (``now``: its safety time, after its commands): while
        driving, a wheel whose status is older than :attr:`status_timeout` is lost."""
        if self._driving and self._first is not None:
            self._check_lost(now)  # the units must be alive to be driven

    def command(
        self, now: float, wheels: Sequence[tuple[float, float]], brake: bool = False
    ) -> None:
        # four per tick: Endpoint.send's bookkeeping inlined over the codec's fast path
        encode, send, saturated, angles = self._encode, self.send, self.saturated, self._angles
        for unit, (speed, angle) in enumerate(wheels):
            msg, sat = encode(unit, speed, angle, True, brake)
            if sat:
                saturated.update(sat)
            send(msg)
            angles[unit] = angle
        self._commanded = True
        self._driving = not brake

    def quick_stop(self, now: float) -> None:
        """Zero speed with the brake flag, steering held at the last commanded angles."""
        self.command(now, [(0.0, a) for a in self._angles], brake=True)

    @property
    def ready(self) -> bool:
        """No fault raised since the last :meth:`recover` (no start-up to wait for)."""
        return not any(self._faulted)

    def feedback(self) -> list[AxisFeedback]:
        out = []
        for unit, frame in zip(UNITS, self._status, strict=True):
            ok = frame is not None and frame.enabled and not frame.fault
            state = _state(frame)
            speed = frame.speed if frame is not None else math.nan
            angle = frame.angle if frame is not None else math.nan
            out.append(AxisFeedback(f"{unit} traction", ok, speed, state))
            out.append(AxisFeedback(f"{unit} steering", ok, angle, state))
        return out

    def recover(self, now: float) -> None:
        """Clear the raised faults (nothing to restart): a fault still present is raised
        again at the wheel's next status, or command. A wheel that has acknowledged the
        commands once stays so: its watchdog still set after a recovery is a trip."""
        self._faulted = [False] * len(UNITS)

    def setpoint_ids(self) -> dict[int, tuple[int, str]]:
        return {fid: (int(u), f"WheelCmd_{u.name}") for u, fid in self.codec.command_ids.items()}

    def sent_ids(self) -> frozenset[int]:
        return frozenset(self.codec.command_ids.values())

    def assume_ready(self, now: float) -> None:
        """Always ready."""

    def id_uses(self) -> list[IdUse]:
        return [
            IdUse(m.frame_id, f"DBC {m.name}")
            for m in self.codec.message_info()
            if m.name.startswith(DRIVE_MESSAGES)
        ]

    def traffic(self, rate_hz: float) -> list[Traffic]:
        return [
            Traffic(m.name, m.frame_id, m.dlc, m.cycle_time_ms, m.tick_divider, m.extended)
            for m in self.codec.message_info()
            if m.name.startswith(DRIVE_MESSAGES)
        ]


_UNITS = tuple(DriveUnit)
#: the faults :meth:`DbcTwin.inject` emulates
TWIN_FAULTS = ("fault_bit", "silent")


class DbcTwin(DriveTwin):
    """The virtual robot's drive units on our own frames, in front of the drive models.

    Each unit takes its ``WheelCmd`` frame (decoded by the robot node's codec: its E2E
    receivers and rejection counts) as its whole command, and reports a ``DriveStatus``
    frame (the model's state) every ``HilTickDivider`` sensor periods: at the ticks whose
    sensor index ``k = now / period`` is a multiple of it, as the robot node did before the
    twin. Nothing to bring up (:attr:`startup` False): it follows the first command.

    Faults (:meth:`inject`): ``"fault_bit"``: the unit reports ``Fault`` and stops (its
    wheel ramps to zero, commands ignored) until the robot restarts; ``"silent"``: its
    statuses stop (the unit still drives).

    Parameters
    ----------
    config : DrivesConfig
        ``protocol = "dbc"`` (nothing else is used).
    send : callable
        Sends one ``can.Message`` through the robot's endpoint.
    models : sequence of 4 DriveUnitModel
        The drive dynamics of FL, FR, RL, RR.
    codec : Codec, optional
        The robot node's codec (default: a new one).
    saturated : collections.Counter, optional
        The node's count of saturated signals.
    period : float, optional
        The robot's sensor period (s; default: the default rate's).
    """

    name = "dbc"
    startup = False

    def __init__(
        self,
        config: DrivesConfig,
        send: Send,
        models: Sequence[DriveUnitModel],
        codec: Codec | None = None,
        saturated: Counter[str] | None = None,
        period: float | None = None,
    ) -> None:
        super().__init__(config, send, models)
        self.codec = codec if codec is not None else Codec()
        self.saturated: Counter[str] = saturated if saturated is not None else Counter()
        self.period, self.status_every = _status_every(self.codec, period)
        self._ids = {fid: int(u) for u, fid in self.codec.command_ids.items()}
        self._setpoints: list[tuple[float, float, bool]] = [(0.0, 0.0, False)] * len(_UNITS)
        self.faulted = [False] * len(_UNITS)
        self.silent = [False] * len(_UNITS)

    @classmethod
    def for_node(
        cls,
        config: DrivesConfig,
        send: Send,
        models: Sequence[DriveUnitModel],
        codec: Codec,
        saturated: Counter[str] | None = None,
        period: float | None = None,
    ) -> DriveTwin:
        return cls(config, send, models, codec, saturated, period)

    def receive_ids(self) -> frozenset[int]:
        return frozenset(self._ids)

    def handle(self, msg: can.Message, now: float) -> bool:
        unit = self._ids.get(msg.arbitration_id)
        if unit is None:
            return False
        cmd = self.codec.decode(msg)  # a rejection is counted by the codec, and ignored
        if isinstance(cmd, WheelCommandFrame) and not self.faulted[unit]:
            # a brake command ramps the wheel to zero like a disabled unit (core/drive.py)
            self._setpoints[unit] = (cmd.speed, cmd.angle, cmd.enable and not cmd.brake)
            self._setpoint_arrived(unit, "traction")
            self._setpoint_arrived(unit, "steering")
        return True

    def setpoint(self, unit: int) -> tuple[float, float, bool]:
        return self._setpoints[unit]

    def tick(self, now: float) -> None:
        """At sensor instant ``now`` (s): the statuses due (``k`` a multiple of
        ``HilTickDivider``)."""
        if round(now / self.period) % self.status_every:
            return
        encode, send, saturated = self.codec.encode, self.send, self.saturated
        for unit, model in zip(_UNITS, self.models, strict=True):
            if self.silent[unit]:
                continue
            st = model.state
            fault = st.fault or self.faulted[unit]
            enc = encode(
                DriveStatusFrame(
                    unit, st.speed, st.angle, st.enabled and not fault, st.watchdog, st.limit, fault
                )
            )
            if enc.saturated:
                saturated.update(enc.saturated)
            send(enc.message)

    def inject(self, fault: str, unit: str, axis: str = "traction", now: float = 0.0) -> None:
        """``"fault_bit"`` or ``"silent"`` on drive unit ``unit`` (both axes: one unit)."""
        u = UNITS.index(unit)
        if fault == "fault_bit":
            self.faulted[u] = True
            model = self.models[u]
            model.command(now, 0.0, model.cmd_angle, enable=False)  # stops: ramp, angle held
        elif fault == "silent":
            self.silent[u] = True
        else:
            raise ValueError(
                f"inject: our drive units emulate {', '.join(TWIN_FAULTS)}, not {fault!r}"
            )
