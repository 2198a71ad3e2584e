"""The controller node: a small event loop around :class:`hilbridge.core.pipeline.ControllerCore`.

Per position frame: decode (codec) -> sensor time ``t`` (design.md "Controller time base")
-> safety monitor -> one core call (``step`` / ``coast`` / ``stop``) -> four wheel command
frames. No numerics here. Between frames a timer keeps the wheels commanded: when the sensor
is late the monitor degrades (coast on the model), then stops (zero speed, brake) until
``recover_frames`` valid frames arrive.

Time bases (design.md "Controller time base")
----------------------------------------------
* ``t`` given to the core is always the sensor's time, ``k / params.rate_hz``, where ``k``
  counts sensor periods since the first accepted position frame (0 there). In lockstep
  ``k`` advances by ``1 + lost`` per accepted frame (the E2E counter step). In real time
  the counter step is unwrapped with the time between the frames' receive timestamps
  (:func:`hilbridge.timing.sensor_periods`): however many frames the sensor missed (the
  counter wraps after 16), ``k`` stays the sensor's own sample index. A sensor back from a
  silence has not counted it: :class:`hilbridge.timing.SensorSchedule` moves ``k`` on by the
  whole periods its frames then keep arriving late (from the second frame after it).
* ``now`` given to the safety monitor is sensor time in lockstep (so a lockstep run is
  deterministic however slowly the machine runs); a sensor that falls silent is then
  detected by a wall-clock timeout (``lockstep_timeout``), after which the monitor is told
  that time has run out. In real time it is the *event time*: a received frame's bus
  timestamp (``msg.timestamp``, set by the kernel or the bus on reception, so a controller
  that was paused still sees when each frame arrived), mapped onto the node's clock; and
  for a timer tick, its deadline. The timer is due ``1 + jitter_tolerance`` periods after
  the last position frame, then every period; a frame whose event time is at or after the
  deadline is handled after that tick, whenever the node reads it. Every decision is thus
  a function of the frames' timestamps, and a re-run of a capture makes the same ones.

Latency is measured per tick from the position frame's reception to the last command
frame's send (``time.perf_counter``), against a budget; overruns are logged (rate limited)
and reported in the status frame and the summary.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import can

from hilbridge.codec import (
    COUNTER_MODULO,
    NODE_CONTROLLER,
    POSITION_QUALITY_INVALID,
    Codec,
    ControllerStatusFrame,
    HeartbeatFrame,
    PositionFrame,
    Rejection,
)
from hilbridge.core.params import ControllerParams, ParameterError
from hilbridge.core.pipeline import ControllerCore, TickOutput, WheelSetpoint
from hilbridge.core.safety import (
    Action,
    ControllerState,
    Plausibility,
    SafetyMonitor,
    SafetyParams,
)
from hilbridge.drives.base import Drives, open_drives
from hilbridge.drives.config import DrivesConfig
from hilbridge.nodes.endpoint import Endpoint, Listener, send_every
from hilbridge.nodes.history import History, HistoryView
from hilbridge.sdnotify import SystemdNotifier
from hilbridge.timing import LatencyStats, QuietGc, SensorSchedule, sensor_periods

__all__ = ["ControllerNode", "ControllerTick"]

log = logging.getLogger(__name__)

#: Heartbeat period (s) while no position frame has been received yet (INIT).
_INIT_HEARTBEAT = 0.1
#: Real time: how fast (s per s) the estimated reading lag may grow between frames: more
#: than a wall clock slewed by NTP (at most 500 ppm) drifts against the monotonic clock.
_LAG_CREEP = 1e-3
#: Real time: the timer wakes this long (s) after its deadline, so that a frame that arrived
#: before the deadline is in the receive queue (and handled first) when the tick is made.
_TIMER_MARGIN = 2e-4


@dataclass(frozen=True)
class ControllerTick:
    """One recorded controller tick (for plots and metrics of in-process runs)."""

    t: float
    state: int
    action: str
    out: TickOutput
    x_meas: float
    y_meas: float


#: Columns of the controller's tick history (one row per tick, :attr:`ControllerNode.history`).
TICK_COLUMNS = (
    "t",
    "state",
    "action",  # index in _ACTIONS
    "v",
    "omega",
    *(f"speed_{w}" for w in ("fl", "fr", "rl", "rr")),
    *(f"angle_{w}" for w in ("fl", "fr", "rl", "rr")),
    "x_f",
    "y_f",
    "p3_hat",
    "p4_hat",
    "e_x",
    "e_y",
    "saturated",
    "x_meas",
    "y_meas",
    "t_ref",
)
_ACTIONS = (Action.TRACK, Action.COAST, Action.STOP)
_ACTION_CODE = {a: float(i) for i, a in enumerate(_ACTIONS)}
#: Default rows of history (``record=True``): 60 s of ticks, two per sensor period at most
#: (a position tick and a timer tick).
DEFAULT_HISTORY_S = 60.0


def _tick_from_row(row: Any) -> ControllerTick:
    """The :class:`ControllerTick` of one history row."""
    v = row.tolist()
    wheels = tuple(WheelSetpoint(v[5 + i], v[9 + i]) for i in range(4))
    out = TickOutput(
        t=v[0],
        v=v[3],
        omega=v[4],
        wheels=wheels,  # type: ignore[arg-type]
        x_f=v[13],
        y_f=v[14],
        p3_hat=v[15],
        p4_hat=v[16],
        e_x=v[17],
        e_y=v[18],
        saturated=bool(v[19]),
        t_ref=v[22],
    )
    return ControllerTick(v[0], int(v[1]), _ACTIONS[int(v[2])].value, out, v[20], v[21])


class ControllerNode:
    """Controller event loop on one bus.

    Parameters
    ----------
    bus : can.BusABC
        The bus (not owned: the caller shuts it down). The node does not reopen a failed
        bus: a :class:`hilbridge.transport.ReopeningBus` (what ``hilbridge controller``
        opens) does, while the node is in SAFE_STOP.
    params : ControllerParams
        Core parameters; ``params.rate_hz`` is the sensor rate of the time base.
    safety : SafetyParams, optional
        Safety thresholds (their sensor period is ``1 / params.rate_hz``).
    codec : Codec, optional
        This node's codec (default: a new one on the default DBC).
    listeners : iterable of callables
        Called with every message sent and received (e.g. a RunLog).
    lockstep : bool
        Safety time base = sensor time (see module docstring).
    lockstep_timeout : float
        Wall-clock silence (s) after which a lockstep controller treats the sensor as lost.
    budget : float, optional
        Tick latency budget (s); default half a sensor period.
    overrun_warnings : bool, optional
        Log a (rate-limited) warning for a tick over ``budget``; default: in real time only
        (lockstep and a simulated ``clock`` have no deadlines to miss). Overruns are
        counted either way.
    record : bool or int
        Keep a history of the ticks (:attr:`history`, read as records in :attr:`ticks`): a
        preallocated numeric buffer of ``record`` rows (True: ``DEFAULT_HISTORY_S`` worth);
        the oldest rows are overwritten when it is full. Recording allocates nothing per
        tick.
    brake_on_exit : bool
        Send zero-speed brake commands when the loop ends (False emulates a crash).
    notifier : optional
        A :class:`hilbridge.sdnotify.SystemdNotifier`; default ``SystemdNotifier.from_env()``.
    clock : callable
        Monotonic wall clock (s).
    rx_filters : bool, optional
        Set the bus's receive filters to the IDs the controller consumes
        (:meth:`hilbridge.codec.Codec.can_filters`); default: on SocketCAN only, where the
        kernel then drops every other frame (a babbler's flood).
    drives : DrivesConfig, optional
        The drives (:mod:`hilbridge.drives`; default ``DrivesConfig()``, protocol
        ``"dbc"``: our own ``WheelCmd`` frames): wheel set-points go through the
        protocol's backend (:attr:`drives`, from the registry), its frames are dispatched
        to it before the codec, its feedback closes the safety loop (a drive fault ->
        SAFE_STOP and a quick stop of every axis), and a backend with a start-up
        (``cia402``, ``odrive``) is serviced every ``service_interval`` and must have all
        axes ready before the controller tracks.
    timestamps : bool, optional
        Real time: the event time of a received frame is its bus timestamp (see the module
        docstring); False: the node's ``clock`` when the frame is read. Default: True
        with the default ``clock`` (the bus stamps wall time), False with another one (a
        driver that polls the node on a simulated clock, or that sets the clock to each
        frame's timestamp, as the re-run does).
    quiet_gc : hilbridge.timing.QuietGc, optional
        Garbage collection kept out of the ticks: its quiet point is called after each
        tick's frames have been sent (the owner of the process starts and stops it).
    """

    def __init__(
        self,
        bus: can.BusABC,
        params: ControllerParams | None = None,
        safety: SafetyParams | None = None,
        *,
        codec: Codec | None = None,
        listeners: Iterable[Listener] = (),
        lockstep: bool = False,
        lockstep_timeout: float = 0.5,
        budget: float | None = None,
        overrun_warnings: bool | None = None,
        record: bool | int = False,
        brake_on_exit: bool = True,
        notifier: Any = None,
        clock: Callable[[], float] = time.monotonic,
        rx_filters: bool | None = None,
        drives: DrivesConfig | None = None,
        timestamps: bool | None = None,
        quiet_gc: QuietGc | None = None,
    ) -> None:
        self.params = params if params is not None else ControllerParams()
        self.period = 1.0 / self.params.rate_hz
        self.safety_params = safety if safety is not None else SafetyParams()
        self.codec = codec if codec is not None else Codec()
        self.endpoint = Endpoint(
            bus, self.codec, listeners, name="controller", on_fault=self._on_transport_fault
        )
        self.rx_filters = rx_filters
        #: the drives' backend: the node's only way to the wheels
        self.drives: Drives = open_drives(
            drives if drives is not None else DrivesConfig(),
            self.endpoint.send_message,
            self.codec,
            self.endpoint.saturated,
            self.period,
        )
        self._drives_serviced = -math.inf  # wall time of the last _service_drives (real time)
        # inf: not serviced by the loop, but after a tick or a frame that left work for it
        self._drive_every = self.drives.service_interval
        self._serve_on_tick = self._drive_every == math.inf
        self._recovery_asked = False  # request_drive_recovery: for the next drive service
        self._drive_ids = self.drives.receive_ids()
        self._command = self.drives.command
        self.endpoint.apply_receive_filters("controller", rx_filters, self._drive_ids)
        self.core = ControllerCore(self.params)
        self.safety = SafetyMonitor(self.safety_params, self.period)
        if self.drives.startup:
            self.safety.require_drives()
        self.drive_frames = 0
        self.plausibility = Plausibility(self.safety_params, self.period)
        self.lockstep = lockstep
        self.lockstep_timeout = lockstep_timeout
        warn = not lockstep if overrun_warnings is None else overrun_warnings
        self.stats = LatencyStats(
            budget if budget is not None else 0.5 * self.period, log=log if warn else None
        )
        #: |inter-arrival time - expected| of position frames (real time: sensor jitter)
        self.arrival = LatencyStats(0.5 * self.period)
        self._last_arrival: float | None = None
        self.record = bool(record)
        default_rows = round(2 * DEFAULT_HISTORY_S / self.period)
        rows = default_rows if isinstance(record, bool) else record
        #: the tick history (None unless ``record``); :attr:`ticks` reads it as records
        self.history = History(TICK_COLUMNS, rows) if record else None
        self.ticks: Sequence[ControllerTick] = (
            HistoryView(self.history, _tick_from_row) if self.history is not None else ()
        )
        self.brake_on_exit = brake_on_exit
        self.notifier = notifier if notifier is not None else SystemdNotifier.from_env()
        self.clock = clock
        self._stop: threading.Event | None = None

        #: why :meth:`run` ended ("duration", "max_ticks", "stop"); None while running
        self.stopped_by: str | None = None
        self.k: int | None = None  # sensor periods since the first accepted position
        self.k_core = -1  # last sensor index given to the core
        self.last_out: TickOutput | None = None
        self.late_frames = 0  # arrived after their period had been coasted over
        self.invalid_fixes = 0  # position frames with quality "no fix"
        self.position_rejected = 0
        self.other_frames = 0
        self.timer_ticks = 0
        self._now_ls = 0.0  # lockstep safety clock (sensor time)
        self._last_rx_wall = clock()
        self._next_timer = self._last_rx_wall  # first INIT heartbeat at once (node clock)
        # real-time event times (see the module docstring)
        self.timestamps = (clock is time.monotonic) if timestamps is None else timestamps
        self.quiet_gc = quiet_gc
        self._offset0: float | None = None  # bus timestamp - node clock, at the first frame
        # node clock at reading - event time: its least recent value, allowed to creep up
        # (_LAG_CREEP) so that a bus clock that drifts against the node's (NTP slewing the
        # wall clock) cannot make the timer fire before frames that arrived in time
        self._lag = math.inf
        self._lag_at = 0.0  # node clock of the last lag update
        self._deadline: float | None = None  # next timer tick (event time); None: no position yet
        self._last_counter = 0  # E2E counter of the last accepted position frame
        self._last_event: float | None = None  # event time of the last accepted position frame
        #: real time: the sensor's schedule (periods a silent sensor did not count)
        self.schedule = SensorSchedule(self.period)
        self._last_pos_wall = self._last_rx_wall
        self._n_ticks = 0
        self._hb_alive = 0
        self._status_every = send_every(self.codec, "ControllerStatus", self.period, 2)
        self._hb_every = send_every(
            self.codec, "Heartbeat_Controller", self.period, round(0.1 / self.period)
        )
        self._last_kick = -math.inf
        self._prev_state = self.safety.state
        # a tick is due once the next position is jitter_tolerance of a period late (plus
        # 1 ppm: the monitor then counts that period as missing whatever the rounding)
        self._timer_after = (1.0 + self.safety_params.jitter_tolerance) * self.period
        self._timer_after_rt = self._timer_after * (1.0 + 1e-6)

    # ------------------------------------------------------------------ helpers
    def _now(self) -> float:
        if self.lockstep:
            return self._now_ls
        return self._to_event(self.clock())

    def _to_event(self, t: float) -> float:
        """The event time (see the module docstring) of node clock time ``t``."""
        return t - self._lag if self._lag != math.inf else t

    def _event_time(self, msg: can.Message, now: float) -> float:
        """Event time of ``msg`` read at node clock ``now``: its bus timestamp, mapped."""
        ts = msg.timestamp
        if not self.timestamps or not ts or not math.isfinite(ts):
            return self._to_event(now)
        if self._offset0 is None:
            self._offset0 = ts - now
        event = ts - self._offset0
        lag = now - event
        if self._lag == math.inf:
            self._lag = lag
        else:
            self._lag = min(lag, self._lag + _LAG_CREEP * max(now - self._lag_at, 0.0))
        self._lag_at = now
        return event

    @property
    def next_timer(self) -> float:
        """Node clock time (s) at which the timer tick is due (while no frame arrives)."""
        if self.lockstep and self.k is not None:
            return self._last_rx_wall + self.lockstep_timeout
        if self._deadline is not None and not self.lockstep:
            lag = self._lag if self._lag != math.inf else 0.0
            return self._deadline + lag + _TIMER_MARGIN
        return self._next_timer

    def _drives_now(self) -> float:
        """The drives' clock: the safety clock, except that in lockstep it stands at 0
        until the first position frame (the INIT timer must not age the start-up)."""
        if self.lockstep and self.k is None:
            return 0.0
        return self._now()

    def _on_transport_fault(self, reason: str, exc: BaseException) -> None:
        self.safety.on_transport_fault(self._now(), reason)
        if reason in ("interface_down", "bus_off"):
            # frames missed while the bus is down are not counted as lost: the plausibility
            # check's last position tells nothing about the first one after the outage
            self.plausibility.reset()

    @property
    def reopens(self) -> int:
        """How often the bus was reopened after a failure (its ``reopens``; 0 for other buses)."""
        return int(getattr(self.endpoint.bus, "reopens", 0))

    @property
    def state(self) -> ControllerState:
        """Current safety state."""
        return self.safety.state

    # ------------------------------------------------------------------ ticks
    def _send_commands(self, out: TickOutput, action: Action, at: float | None = None) -> None:
        """The tick's set-points through the backend; ``at``: the tick's safety time (the
        event time of its position frame, or its deadline; default: now)."""
        # every protocol, ours included, through the backend: plain (speed, angle) pairs
        w0, w1, w2, w3 = out.wheels
        self._command(
            self._drives_now(),
            (
                (w0.speed, w0.angle),
                (w1.speed, w1.angle),
                (w2.speed, w2.angle),
                (w3.speed, w3.angle),
            ),
            action is Action.STOP,
        )
        if self._serve_on_tick:
            # a backend the loop does not service: ticked at the tick's own time (frames
            # that waited while the node stalled are not late), then its faults and the
            # recovery (asked, or due by policy)
            self.drives.tick(self._drives_now() if at is None else at)
            if self._recovery_asked or self.drives.faults_pending or self.safety.drive_latched:
                self._service_drives()

    def _service_drives(self) -> None:
        """Drive start-up and timeouts; their faults and readiness into the safety table."""
        drives = self.drives
        now = self._drives_now()
        if self._recovery_asked:
            self._recovery_asked = False
            self.recover_drives()
        drives.tick(now)
        faults = drives.poll_faults()
        for f in faults:
            self.safety.on_drive_fault(now, str(f))
        if faults:
            drives.quick_stop(now)  # every other axis stops along its ramp
        self.safety.on_drives(now, drives.ready)
        if self.safety.params.drive_recovery == "auto" and self.safety.recovery_due(now):
            self.recover_drives()

    def assume_drives_ready(self) -> None:
        """Replay (``hilbridge rerun``): the recorded run's drives started; take them as ready."""
        if self.drives.startup:
            self.drives.assume_ready(self._drives_now())
            self.safety.on_drives(self._drives_now(), True)

    def request_drive_recovery(self) -> None:
        """Ask for :meth:`recover_drives` at the loop's next drive service.

        Safe from a signal handler or another thread (it only sets a flag): the
        ``hilbridge controller`` command calls it on SIGUSR1. The request is granted or
        refused (and counted) by the same rate limit.
        """
        self._recovery_asked = True

    def recover_drives(self) -> bool:
        """Explicit recovery after a drive fault (rate limited by the safety table).

        Returns True if granted: the drives restart their start-up; the controller tracks
        again once they are ready and ``recover_frames`` valid positions have arrived.
        """
        now = self._drives_now()
        if not self.safety.request_recovery(now):
            return False
        self.drives.recover(now)
        log.warning("controller: drive recovery requested at %.3f s", now)
        return True

    def _run_core(self, k: int, action: Action, x: float, y: float) -> TickOutput:
        t = k * self.period
        if action is Action.TRACK:
            out = self.core.step(t, x, y)
        elif action is Action.COAST:
            out = self.core.coast(t)
        else:
            out = self.core.stop(t)
        self.k_core = max(self.k_core, k)
        self.last_out = out
        hist = self.history
        if hist is not None:
            w = out.wheels
            hist.put(
                hist.row_slot(),
                (
                    t,
                    int(self.safety.state),
                    _ACTION_CODE[action],
                    out.v,
                    out.omega,
                    w[0].speed,
                    w[1].speed,
                    w[2].speed,
                    w[3].speed,
                    w[0].angle,
                    w[1].angle,
                    w[2].angle,
                    w[3].angle,
                    out.x_f,
                    out.y_f,
                    out.p3_hat,
                    out.p4_hat,
                    out.e_x,
                    out.e_y,
                    out.saturated,
                    x,
                    y,
                    out.t_ref,
                ),
            )
        return out

    def _after_tick(
        self, out: TickOutput, action: Action, t_rx: float | None = None, at: float | None = None
    ) -> None:
        self._send_commands(out, action, at)
        if t_rx is not None:
            # latency: position frame received -> last command frame sent
            self.stats.record(time.perf_counter() - t_rx)
        self._n_ticks += 1
        state = self.safety.state
        if state != self._prev_state or self._n_ticks % self._status_every == 0:
            self._send_status(out)
        if self._n_ticks % self._hb_every == 0:
            self._send_heartbeat()
        self._prev_state = state
        if self.quiet_gc is not None:
            self.quiet_gc.quiet_point()  # the tick is done: idle until the next frame

    def _send_status(self, out: TickOutput | None) -> None:
        stats = self.stats
        if out is None:
            error, p3, p4 = 0.0, 0.0, 1.0
        else:
            error, p3, p4 = math.hypot(out.e_x, out.e_y), out.p3_hat, out.p4_hat
        status = ControllerStatusFrame(
            self.safety.state, error, p3, p4, stats.last * 1e3, stats.overruns
        )
        self.endpoint.send(status)

    def _send_heartbeat(self) -> None:
        self._hb_alive = (self._hb_alive + 1) % 256
        self.endpoint.send(HeartbeatFrame(NODE_CONTROLLER, int(self.safety.state), self._hb_alive))

    def on_position(self, frame: PositionFrame, t_rx: float, event: float | None = None) -> None:
        """Handle one accepted position frame received at ``t_rx`` (perf_counter s).

        ``event``: its event time (real time; default: now on the node's clock).
        """
        if self.lockstep:
            step = 1 + frame.lost
            k = 0 if self.k is None else self.k + step
            now = self._now_ls = k * self.period
        else:
            now = self._now() if event is None else event
            elapsed = now - self._last_event if self._last_event is not None else math.nan
            step = sensor_periods(
                (frame.counter - self._last_counter) % COUNTER_MODULO,
                elapsed,
                self.period,
                COUNTER_MODULO,
            )
            self._last_counter = frame.counter
            self._last_event = now
            k = 0 if self.k is None else self.k + step
            # a sensor back from a silence has not counted it: its schedule says how long
            k = self.schedule.index(k, now, self.k, COUNTER_MODULO)
            if self.k is not None:
                step = k - self.k
            if self._last_arrival is not None:
                self.arrival.record(abs(t_rx - self._last_arrival - step * self.period))
            self._last_arrival = t_rx
        lost = step - 1
        self.k = k
        safety = self.safety
        x, y = frame.x, frame.y
        valid = frame.quality != POSITION_QUALITY_INVALID
        if not valid:
            self.invalid_fixes += 1
            safety.on_position(now, ok=False)
        else:
            last = self.last_out
            why = self.plausibility.check(x, y, lost, last.v if last is not None else 0.0)
            if why is not None:
                safety.on_implausible(now, why)
            else:
                safety.on_position(now, True)
        action = safety.action
        if action is Action.TRACK and not valid:
            action = Action.COAST
        if k <= self.k_core and action is not Action.STOP:
            # its period was already coasted over by the timer: too late to use
            self.late_frames += 1
            return
        out = self._run_core(k, action, x, y)
        self._after_tick(out, action, t_rx, now)

    def on_bad_position(self, rejection: Rejection, event: float | None = None) -> None:
        """A frame on the position ID that the codec rejected (CRC, counter, range ...)."""
        self.position_rejected += 1
        if self.lockstep:
            self._now_ls += self.period  # one sensor period per position frame in lockstep
        self.safety.on_position(self._now() if event is None else event, ok=False)

    def on_timer(self, at: float | None = None, *, skip: int | None = None) -> None:
        """No frame for a while: degrade / stop and keep the wheels commanded.

        In real time the tick's time is its deadline: the next one due, or, for a node that
        slept through several deadlines, the last one more than half a period before event
        time ``at`` (default: now on the node's clock): one tick, not a burst. (The half
        period is slack for a re-run, which knows only when the tick's commands were sent.)
        ``skip``: the tick is that many deadlines after the next one, whatever ``at`` (a
        re-run reconstructing the recorded ticks).
        """
        if self.lockstep:
            # the sensor fell silent for lockstep_timeout of wall time: out of time
            self._now_ls += (self.safety_params.stale_periods + 1) * self.period
            now = self._now_ls
        elif self._deadline is not None:
            now = self._deadline
            if skip is not None:
                now += max(skip, 0) * self.period
            else:
                behind = (self._now() if at is None else at) - now
                if behind >= 1.5 * self.period:
                    now += math.floor(behind / self.period - 0.5) * self.period
            self._deadline = now + self.period
        else:
            now = self._now()
        self.safety.on_tick(now)
        self.timer_ticks += 1
        if self.k is None:
            # nothing received yet (INIT): advertise ourselves (a lockstep robot waits for
            # this heartbeat before its first frame; with drives, once they are ready),
            # command nothing
            if not self.drives.ready:
                return
            self._send_heartbeat()
            self._send_status(None)
            return
        action = self.safety.action
        if action is Action.TRACK:
            action = Action.COAST
        k_virtual = self.k_core + 1 if action is Action.COAST else self.k_core
        out = self._run_core(k_virtual, action, math.nan, math.nan)
        self._after_tick(out, action, at=now)

    def _kick_watchdog(self) -> None:
        """Feed systemd's watchdog: the loop is alive and its bus works.

        Called on every loop iteration (:meth:`poll`), in every state: a controller in
        INIT (no sensor yet) or SAFE_STOP (commanding zero speed) is healthy and must not be
        restarted. Not fed while the bus is failed (the last receive or send failed): a
        hung loop or a dead bus makes systemd restart the service.
        """
        interval = getattr(self.notifier, "watchdog_interval", None)
        if interval is None:
            return
        endpoint = self.endpoint
        if endpoint.down or endpoint.send_failed:
            return
        now = self.clock()
        if now - self._last_kick >= 0.5 * interval:
            self.notifier.watchdog()
            self._last_kick = now

    # ------------------------------------------------------------------ loop
    def _timeout(self) -> float:
        return max(0.0, self.next_timer - self.clock())

    def poll(self, timeout: float | None = None) -> bool:
        """Process at most one incoming message, or run the timer tick if it is due.

        Waits at most ``timeout`` s (None: until the timer is due). Returns True if a
        message was processed.
        """
        due = self._timeout()
        wait = due if timeout is None else min(timeout, due)
        every = self._drive_every
        if every != math.inf:
            # real time: at most every service_interval (a drive frame with a fault at
            # once, in handle); lockstep: every time, so the drives' steps depend on
            # frames only
            now, last = self.clock(), self._drives_serviced
            if self.lockstep or not last <= now < last + every:
                self._drives_serviced = now
                self._service_drives()
            wait = min(wait, max(0.0, self._drives_serviced + every - now))
        elif self._recovery_asked:
            self._service_drives()  # (asked from outside the loop: also with no tick)
        msg = self.endpoint.recv_message(wait)
        if self.endpoint.down:
            # the bus failed (the monitor is in SAFE_STOP): do not spin on it; reopening is
            # the bus's own job (transport.ReopeningBus)
            if self._stop is not None:
                self._stop.wait(min(wait, self.period))
            else:
                time.sleep(min(wait, self.period))
            return False
        if msg is None and not self.lockstep and self._deadline is not None:
            msg = self.endpoint.recv_message(0.0)  # (one that came in as the wait ended)
        if msg is None:
            stopping = self._stop is not None and self._stop.is_set()
            if self._timeout() <= 0.0 and not stopping:  # (the run is ending: no fault)
                self.on_timer()
                now = self.clock()
                # INIT: a heartbeat every 0.1 s; later, after the first late tick, one
                # timer tick per sensor period (real time: on_timer set the deadline)
                step = _INIT_HEARTBEAT if self.k is None else self.period
                self._next_timer = max(self._next_timer + step, now)
                self._last_rx_wall = now
            self._kick_watchdog()
            return False
        self.handle(msg, time.perf_counter(), timer_first=None)
        self._kick_watchdog()
        return True

    def handle(
        self, msg: can.Message, t_rx: float | None = None, *, timer_first: bool | None = False
    ) -> None:
        """Handle one received message: what :meth:`poll` does once it has received one.

        Decodes it and acts on it (a position frame makes a tick and its commands; a bad
        position frame, an error frame or another frame is counted). For an offline re-run
        or a caller that owns the receive loop.

        Parameters
        ----------
        msg : can.Message
            The received message.
        t_rx : float, optional
            When it was received (``time.perf_counter`` s, for the latency statistics);
            default: now.
        timer_first : bool or None
            Real time: whether the timer's tick comes before this frame. False (default):
            no tick (the caller makes the timer's decisions). None (what :meth:`poll` and
            the re-run do): a tick first if the frame's event time is at or after the
            timer's deadline (it was due before the frame arrived). True: a tick first.
        """
        if t_rx is None:
            t_rx = time.perf_counter()
        if msg.arbitration_id in self._drive_ids:
            # a drive's frame: to its backend, never to the codec
            self.drive_frames += 1
            self.drives.handle(msg, self._drives_now())
            if self.lockstep or self.drives.faults_pending:
                self._service_drives()
            return
        now = self._last_rx_wall = self.clock()
        event: float | None = None
        if not self.lockstep:
            event = self._event_time(msg, now)
            if timer_first is None:
                timer_first = self._deadline is not None and event >= self._deadline
            if timer_first and self._deadline is not None:
                # the timer was due before this frame arrived: its tick comes first
                self.on_timer(event)
        item = self.codec.decode(msg)
        if isinstance(item, PositionFrame):
            self.on_position(item, t_rx, event)
            self._last_pos_wall = now
            # a tick is due once the next frame is jitter_tolerance of a period late
            self._next_timer = now + self._timer_after
            if event is not None:
                self._deadline = event + self._timer_after_rt
        elif isinstance(item, Rejection):
            if item.arbitration_id == self.codec.position_id:
                self.on_bad_position(item, event)
            elif item.reason == "error_frame":
                self.safety.on_transport_fault(
                    self._now() if event is None else event, "error_frame"
                )
        else:
            self.other_frames += 1
            self.drives.observe(item, self._drives_now() if event is None else event)
            if self.drives.faults_pending:
                self._service_drives()  # at once: SAFE_STOP, and the quick stop

    def run(
        self,
        stop: threading.Event | None = None,
        duration: float | None = None,
        max_ticks: int | None = None,
    ) -> dict[str, Any]:
        """Run until ``stop`` is set, ``duration`` has passed, or ``max_ticks`` positions.

        ``duration`` is wall time in real time. In lockstep it is sensor time, and the
        loop also ends when no position frame has arrived for ``duration`` of wall time
        (a robot that finished or never came cannot keep the controller forever).

        Returns
        -------
        dict
            :meth:`summary`, whose ``stopped_by`` says why the loop ended: ``"duration"``,
            ``"max_ticks"`` or ``"stop"`` (the event was set: by the caller, or a signal
            handler; a command then says which signal). A normal end is not a fault: the
            state is what it was at the last tick.

        Raises
        ------
        ParameterError
            ``duration`` is NaN (the loop would never end).
        """
        if duration is not None and math.isnan(duration):
            raise ParameterError("duration", f"must be a number of seconds or None, got {duration}")
        self.stopped_by = None
        stop = stop if stop is not None else threading.Event()
        self._stop = stop
        self.notifier.ready()
        self.notifier.status("waiting for position frames")
        t_end = None if duration is None else self.clock() + duration
        self._last_pos_wall = self.clock()
        try:
            while not stop.is_set():
                if duration is not None:
                    if self.lockstep:
                        if self.k is not None and self.k * self.period >= duration:
                            self.stopped_by = "duration"
                            break
                        if self.clock() - self._last_pos_wall >= duration:
                            self.stopped_by = "duration"
                            break
                    elif t_end is not None and self.clock() >= t_end:
                        self.stopped_by = "duration"
                        break
                if max_ticks is not None and self.k is not None and self.k + 1 >= max_ticks:
                    self.stopped_by = "max_ticks"
                    break
                # wake at least every 0.1 s to see the stop event
                self.poll(timeout=0.1)
            else:
                self.stopped_by = "stop"
        finally:
            self.notifier.stopping()
            if self.brake_on_exit:
                self.exit_commands()
        return self.summary()

    def exit_commands(self) -> None:
        """Send what the node sends when its loop ends (``brake_on_exit``).

        Zero speed with brake, steering held at the last angles (``core.stop`` at the last
        sensor time), then a status frame. Nothing before the first position frame.
        """
        if self.k is None:
            return
        self._send_commands(self.core.stop(self.k_core * self.period), Action.STOP)
        self._send_status(self.last_out)

    def summary(self) -> dict[str, Any]:
        """Counters and timing statistics (the JSON of ``hilbridge controller``)."""
        s = self.stats.summary()
        out: dict[str, Any] = {
            "node": "controller",
            "controller": self.params.controller,
            "state": self.safety.state.name,
            "stopped_by": self.stopped_by,
            "ticks": self.core.ticks,
            "coasts": self.core.coasts,
            "stops": self.core.stops,
            "sensor_time_s": (self.k or 0) * self.period,
            "position_rejected": self.position_rejected,
            "invalid_fixes": self.invalid_fixes,
            "late_frames": self.late_frames,
            "reopens": self.reopens,
            "safe_stops": sum(
                1 for tr in self.safety.transitions if tr.to_state is ControllerState.SAFE_STOP
            ),
            "transitions": [
                {"t": tr.t, "from": tr.from_state.name, "to": tr.to_state.name, "reason": tr.reason}
                for tr in self.safety.transitions[-50:]
            ],
        }
        out["drives"] = {
            "protocol": self.drives.name,
            "ready": self.drives.ready,
            "frames_rx": self.drive_frames,
            "faults": [str(f) for f in self.drives.fault_log[-50:]],
            "fault_counts": dict(self.safety.drive_faults),
            "recoveries": self.safety.recoveries,
            "recoveries_refused": self.safety.recoveries_refused,
            "axes": [
                {"axis": a.axis, "ready": a.ready, "value": a.value, "state": a.state}
                for a in self.drives.feedback()
            ],
        }
        out.update(self.endpoint.counters())
        out.update(s.as_dict())
        if not self.lockstep:
            a = self.arrival.summary()
            out["arrival_jitter_p50_ms"] = a.p50_ms
            out["arrival_jitter_p99_ms"] = a.p99_ms
            out["arrival_jitter_max_ms"] = a.max_ms
        return out
