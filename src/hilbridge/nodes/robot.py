"""The virtual robot node: four drive units, the body, and the localisation sensor.

Event loop around the pure models (no numerics here): :class:`hilbridge.core.plant.WheeledPlant`
for the drive units, the body and the model error (the same plant as the offline
simulator's), :class:`hilbridge.core.noise.MeasurementNoise` for the sensor. Simulated time
``t = k * period`` advances one sensor period per cycle (the true period: with a
``model_error.sensor_rate_error`` it differs from the nominal ``1 / controller.rate_hz`` that
the controller counts):

1. integrate ``[t_{k-1}, t_k]`` in ``substeps`` fine steps; each received command is applied
   from the first fine step at or after its (simulated) arrival time. In real time a command
   is as old as its receive timestamp says: one that waited in the queue while the robot
   stalled is dropped if the drive's watchdog would have timed it out meanwhile (the
   controller that sent it may be dead by now);
2. publish position ``k`` (true pose at ``t_k`` + noise; the codec quantises it);
3. tick the drives' twin (``dbc``: our drive statuses every ``HilTickDivider`` periods;
   cia402/odrive: their own feedback and heartbeats) and publish a heartbeat (every 0.1 s);
4. collect commands until the next period: in real time until the next absolute deadline;
   in lockstep until every drive unit has received a command answering position ``k``, or
   ``lockstep_timeout`` of wall time (a dead controller cannot hang the robot: the drive
   watchdogs then act on simulated time).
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
    NODE_CONTROLLER,
    NODE_ROBOT,
    POSITION_QUALITY_INVALID,
    Codec,
    DriveUnit,
    HeartbeatFrame,
    PositionFrame,
    Rejection,
    WheelCommandFrame,
)
from hilbridge.core.drive import DriveParams, RobotParams
from hilbridge.core.model_error import ModelError
from hilbridge.core.noise import MeasurementNoise
from hilbridge.core.params import ControllerParams, Geometry, NoiseParams, ParameterError
from hilbridge.core.plant import UnicycleState, WheeledPlant
from hilbridge.core.trajectory import Trajectory
from hilbridge.drives.base import DriveTwin, open_twin
from hilbridge.drives.config import DrivesConfig
from hilbridge.nodes.endpoint import Endpoint, Listener, send_every
from hilbridge.nodes.history import History, HistoryView
from hilbridge.timing import DeadlineTicker, LatencyStats, QuietGc

__all__ = ["RobotNode", "RobotSample"]

log = logging.getLogger(__name__)

_UNITS = tuple(DriveUnit)
#: what :meth:`RobotNode._recv` returns for a frame the twin consumed (None: nothing came)
_TWIN = object()
#: Real time, while the robot waits for the controller: how often the drive twin ticks (s).
_TWIN_TICK = 0.005
#: While the robot waits: most frames taken from the queue before one tick of the twin (a
#: flood must not hold the tick off for ever).
_DRAIN_MAX = 256


@dataclass(frozen=True)
class RobotSample:
    """Ground truth at one sensor instant (for metrics and plots)."""

    t: float
    x: float
    y: float
    beta: float
    x_meas: float
    y_meas: float
    speeds: tuple[float, float, float, float]
    angles: tuple[float, float, float, float]
    watchdog: tuple[bool, bool, bool, bool]


#: Columns of the robot's sample history (one row per published frame).
SAMPLE_COLUMNS = (
    "t",
    "x",
    "y",
    "beta",
    "x_meas",
    "y_meas",
    *(f"speed_{w}" for w in ("fl", "fr", "rl", "rr")),
    *(f"angle_{w}" for w in ("fl", "fr", "rl", "rr")),
    *(f"watchdog_{w}" for w in ("fl", "fr", "rl", "rr")),
)
#: Default rows of history (``record=True``): 60 s of sensor periods.
DEFAULT_HISTORY_S = 60.0


def _sample_from_row(row: Any) -> RobotSample:
    """The :class:`RobotSample` of one history row."""
    v = row.tolist()
    return RobotSample(
        v[0],
        v[1],
        v[2],
        v[3],
        v[4],
        v[5],
        (v[6], v[7], v[8], v[9]),
        (v[10], v[11], v[12], v[13]),
        (bool(v[14]), bool(v[15]), bool(v[16]), bool(v[17])),
    )


class RobotNode:
    """Virtual robot event loop on one bus.

    Parameters
    ----------
    bus : can.BusABC
        The bus (not owned: the caller shuts it down).
    robot : RobotParams
        Initial pose, integration substeps, sensor rate.
    drive : DriveParams
        Drive-unit parameters (all four alike).
    noise : NoiseParams
        Sensor noise case and seed.
    geometry : Geometry
        Wheel positions.
    model_error : ModelError, optional
        Plant model error (default: none).
    codec : Codec, optional
        This node's codec.
    listeners : iterable of callables
        Called with every message sent and received (e.g. a RunLog).
    lockstep : bool
        Wait for the four commands answering each position frame (see module docstring).
    lockstep_timeout : float
        Longest wall-clock wait (s) for those commands; after a timeout the robot waits
        only ``lockstep_timeout / 200`` per period until the controller answers again.
    record : bool or int
        Keep a history of the samples (:attr:`history`, read as records in :attr:`samples`):
        a preallocated numeric buffer of ``record`` rows (True: ``DEFAULT_HISTORY_S`` worth),
        the oldest overwritten when it is full; recording allocates nothing per period.
    reference : Trajectory, optional
        The controller's reference path: running true / measured tracking error over
        ``t >= t_ss`` without keeping samples (controller time assumed to start at this
        robot's first position frame).
    t_ss : float
        Start of the steady-state window (s).
    wait_for_controller : float
        Before the first frame, wait up to this long (wall s) for the controller's
        heartbeat (lockstep across processes: the controller's time base must start at
        sample 0).
    clock : callable
        Monotonic clock (s) of the real-time schedule (deadlines, command arrival times);
        lockstep waits always use the wall clock.
    rx_clock : callable or None
        The clock of the bus's receive timestamps (``can.Message.timestamp``): the wall
        clock (:func:`time.time`) for SocketCAN and python-can's virtual bus, the simulated
        clock where the sender stamps simulated time. In real time a command's age is
        ``rx_clock() - timestamp`` when it is handled. None: a command is as old as the
        period it is handled in says (a simulated ``clock`` over a wall-stamped bus).
    quiet_gc : hilbridge.timing.QuietGc, optional
        Garbage collection kept out of the loop: its quiet point is called in real time once
        a period's four commands have arrived (the owner of the process starts and stops it).
    sleep : callable, optional
        ``sleep(seconds)`` for the real-time deadlines instead of waiting on the wall clock
        (with a simulated ``clock``: see :class:`hilbridge.timing.DeadlineTicker`).
    rx_filters : bool, optional
        Set the bus's receive filters to the IDs the robot consumes (as the controller's
        ``rx_filters``); default: on SocketCAN only.
    drives : DrivesConfig, optional
        The drive units' protocol (default ``DrivesConfig()``, ``"dbc"``: our ``WheelCmd`` /
        ``DriveStatus`` frames; ``"cia402"``, ``"odrive"``: emulated real drives): its
        :class:`hilbridge.drives.base.DriveTwin` (:attr:`twin`, from the registry) in front
        of the drive models, for every protocol the same path.
    rate_hz : float, optional
        Position frames per second: the controller's ``rate_hz`` (default: its default).
        Status and heartbeat periods come from the DBC.
    """

    def __init__(
        self,
        bus: can.BusABC,
        robot: RobotParams | None = None,
        drive: DriveParams | None = None,
        noise: NoiseParams | None = None,
        geometry: Geometry | None = None,
        *,
        codec: Codec | None = None,
        listeners: Iterable[Listener] = (),
        lockstep: bool = False,
        lockstep_timeout: float = 1.0,
        record: bool | int = False,
        reference: Trajectory | None = None,
        t_ss: float = 10.0,
        wait_for_controller: float = 0.0,
        clock: Callable[[], float] = time.monotonic,
        rx_clock: Callable[[], float] | None = time.time,
        rx_filters: bool | None = None,
        drives: DrivesConfig | None = None,
        model_error: ModelError | None = None,
        rate_hz: float | None = None,
        sleep: Callable[[float], None] | None = None,
        quiet_gc: QuietGc | None = None,
    ) -> None:
        self.robot = robot if robot is not None else RobotParams()
        self.drive_params = drive if drive is not None else DriveParams()
        self.noise_params = noise if noise is not None else NoiseParams()
        self.geometry = geometry if geometry is not None else Geometry()
        self.codec = codec if codec is not None else Codec()
        self.endpoint = Endpoint(bus, self.codec, listeners, name="robot")
        self.model_error = model_error if model_error is not None else ModelError()
        #: the period the controller counts per frame (s); ``period`` is the true one
        self.nominal_period = 1.0 / (rate_hz if rate_hz is not None else ControllerParams().rate_hz)
        self.period = self.model_error.sensor_period(self.nominal_period)
        self.plant = WheeledPlant(
            self.drive_params,
            self.model_error,
            self.geometry,
            UnicycleState(self.robot.x0, self.robot.y0, self.robot.beta0),
            self.period,
        )
        self.drives = self.plant.drives
        #: the drive units' protocol in front of the models: the node's only way to them
        self.twin: DriveTwin = open_twin(
            drives if drives is not None else DrivesConfig(),
            self.endpoint.send_message,
            self.drives,
            self.codec,
            self.endpoint.saturated,
            self.period,
        )
        self._twin_ids = self.twin.receive_ids()
        self.endpoint.apply_receive_filters("robot", rx_filters, self._twin_ids)
        self.drive_frames = 0
        self._twin_wait = 0.0  # the twin's clock while the robot waits (real time)
        self.noise = MeasurementNoise(self.noise_params)
        self.lockstep = lockstep
        self.lockstep_timeout = lockstep_timeout
        self.record = record
        rows = round(DEFAULT_HISTORY_S / self.period) if record is True else record
        #: the sample history (None unless ``record``); :attr:`samples` reads it as records
        self.history = History(SAMPLE_COLUMNS, int(rows)) if record else None
        self.samples: Sequence[RobotSample] = (
            HistoryView(self.history, _sample_from_row) if self.history is not None else ()
        )
        self.clock = clock
        self.rx_clock = rx_clock
        self._rx_stamp = 0.0  # receive timestamp of the message being handled (0: none)
        self.sleep = sleep
        self.quiet_gc = quiet_gc
        self.reference = reference
        self.t_ss = t_ss
        self.wait_for_controller = wait_for_controller
        self.controller_seen = False
        self._ss_n = 0
        self._ss_sum = 0.0
        self._ss_max = 0.0
        self._ss_meas_sum = 0.0
        #: sensor fault to emulate: None, "silent" (no frames) or "invalid" (quality = no fix)
        self.sensor_fault: str | None = None

        self.k = 0
        self.commands_rx = 0
        self.commands_invalid = 0
        #: real time: commands dropped as older than their drive's watchdog timeout when
        #: handled (received before a stall of the robot)
        self.commands_stale = 0
        self.lockstep_timeouts = 0
        self.sensor_missed = 0  # real time: deadlines the sensor could not keep
        #: why :meth:`run` ended ("duration" or "stop"); None while running
        self.stopped_by: str | None = None
        self.other_frames = 0
        self.publish_lateness = LatencyStats(budget=0.5 * self.period)
        self._pending: list[tuple[float, int, WheelCommandFrame]] = []
        self._answered: set[int] = set()
        self._waiting_short = False
        self._wall0: float | None = None
        self._hb_every = send_every(
            self.codec, "Heartbeat_Robot", self.period, round(0.1 / self.period)
        )
        self._hb_alive = 0

    # ------------------------------------------------------------------ properties
    @property
    def t(self) -> float:
        """Simulated time of the current sensor instant (s)."""
        return self.k * self.period

    @property
    def pose(self) -> UnicycleState:
        """True pose of the body now."""
        return self.plant.pose

    @property
    def watchdog_trips(self) -> int:
        """Watchdog trips summed over the four drive units."""
        return sum(d.trips for d in self.drives)

    # ------------------------------------------------------------------ physics
    def _integrate(self) -> None:
        """Advance drives and body over one sensor period, applying pending commands."""
        n = self.robot.substeps
        h = self.period / n
        t0 = self.t
        pending = sorted(self._pending, key=lambda c: c[0])
        self._pending = []
        i = 0
        advance = self.plant.advance
        for j in range(n):
            t = t0 + j * h
            while i < len(pending) and pending[i][0] <= t + 0.5 * h:
                t_rx, _, cmd = pending[i]
                if t_rx < t0:  # received before this period began: it waited in the queue
                    self._apply_late(t0, t_rx, cmd)
                else:
                    self._apply(t, cmd)
                i += 1
            advance(t, h)
        for _, _, cmd in pending[i:]:
            self._apply(t0 + self.period, cmd)
        self.k += 1

    def _apply(self, t: float, cmd: WheelCommandFrame) -> None:
        ok = self.drives[int(cmd.unit)].command(
            t, cmd.speed, cmd.angle, enable=cmd.enable, brake=cmd.brake
        )
        if not ok:
            self.commands_invalid += 1

    def _apply_late(self, t: float, t_rx: float, cmd: WheelCommandFrame) -> None:
        """A command received at ``t_rx`` and handled at ``t`` (s, simulated; ``t_rx < t``).

        The drive got it at ``t_rx``: its watchdog counts from then, and it would have
        timed it out by ``t`` if it is older than the timeout (then it is dropped, counted
        in ``commands_stale``: a stalled robot must not take a dead controller's last
        commands as fresh).
        """
        drive = self.drives[int(cmd.unit)]
        if t - t_rx > drive.timeout + 1e-9:
            self.commands_stale += 1
            return
        self._apply(t_rx, cmd)

    # ------------------------------------------------------------------ sensor + status
    def _publish(self) -> None:
        t = self.t
        x, y, beta = self.pose
        x_s, y_s = self.plant.sensed(t)  # where the robot was, latency ago
        n_x, n_y = self.noise.sample(t, x_s, y_s)
        x_m, y_m = x_s + n_x, y_s + n_y
        hist = self.history
        if hist is not None:
            d0, d1, d2, d3 = self.drives
            hist.put(
                hist.row_slot(),
                (
                    t,
                    x,
                    y,
                    beta,
                    x_m,
                    y_m,
                    d0.speed,
                    d1.speed,
                    d2.speed,
                    d3.speed,
                    d0.angle,
                    d1.angle,
                    d2.angle,
                    d3.angle,
                    d0.watchdog,
                    d1.watchdog,
                    d2.watchdog,
                    d3.watchdog,
                ),
            )
        t_ctrl = self.k * self.nominal_period  # the controller's time of this frame
        if self.reference is not None and t_ctrl >= self.t_ss - 1e-9:
            r = self.reference.ref(t_ctrl)
            e = math.hypot(x - r.x, y - r.y)
            self._ss_n += 1
            self._ss_sum += e * e
            self._ss_max = max(self._ss_max, e)
            self._ss_meas_sum += (x_m - r.x) ** 2 + (y_m - r.y) ** 2
        self._answered.clear()
        if self.sensor_fault == "silent":
            pass
        elif self.sensor_fault == "invalid":
            self.endpoint.send(PositionFrame(x_m, y_m, quality=POSITION_QUALITY_INVALID))
        else:
            self.endpoint.send(PositionFrame(x_m, y_m))
        self.twin.tick(t)  # the drives' own feedback, heartbeats and watchdogs
        if self.k % self._hb_every == 0:
            self._hb_alive = (self._hb_alive + 1) % 256
            self.endpoint.send(HeartbeatFrame(NODE_ROBOT, 0, self._hb_alive))

    def _sim_now(self, age: float = 0.0) -> float:
        """Simulated receive time of a command handled now, received ``age`` s ago.

        A command handled during the period it arrived in is stamped with the time it is
        handled (within the period); one that arrived before the period began (it waited
        in the queue while the robot stalled) with its arrival, before the period.
        """
        if self.lockstep or self._wall0 is None:
            return self.t
        elapsed = self.clock() - self._wall0 - self.t
        if age > 0.0 and age > elapsed:
            return self.t + elapsed - age
        return self.t + min(max(elapsed, 0.0), self.period)

    def _rx_age(self) -> float:
        """How long ago (s) the message being handled was received (0: not known)."""
        rx_clock, stamp = self.rx_clock, self._rx_stamp
        if rx_clock is None or stamp <= 0.0 or self.lockstep or self._wall0 is None:
            return 0.0
        return rx_clock() - stamp

    def _recv(self, timeout: float, answers: bool = True) -> object:
        msg = self.endpoint.recv_message(timeout)
        if msg is None:
            item: object = None
        else:
            self._rx_stamp = msg.timestamp
            item = self._dispatch(msg, answers)
        if self.endpoint.down:
            # interface down: do not spin; the drive watchdogs stop the wheels meanwhile
            time.sleep(min(timeout, 0.01))
        return item

    def _dispatch(self, msg: can.Message, answers: bool = True) -> object:
        """A drive's frame to the twin (its set-points become pending commands), else decode.

        ``answers`` False: set-points are taken but are no answers (dropped, not counted).
        """
        twin = self.twin
        if msg.arbitration_id not in self._twin_ids:
            return self.codec.decode(msg)
        self.drive_frames += 1
        age = self._rx_age()
        now = self._sim_now() + self._twin_wait
        t_rx = now if age <= 0.0 else self._sim_now(age) + self._twin_wait
        twin.handle(msg, now)
        if not answers:
            twin.take_setpoints()
            return _TWIN
        for unit in twin.take_setpoints():
            speed, angle, enable = twin.setpoint(unit)
            cmd = WheelCommandFrame(_UNITS[unit], speed, angle, enable)
            self.commands_rx += 1
            self._pending.append((t_rx, len(self._pending), cmd))
            self._answered.add(unit)
        return _TWIN

    def _handle(self, item: object) -> None:
        # (wheel commands reach the twin, never the codec: see _dispatch)
        if isinstance(item, HeartbeatFrame) and item.node == NODE_CONTROLLER:
            self.controller_seen = True
        elif item is not None and item is not _TWIN and not isinstance(item, Rejection):
            self.other_frames += 1

    def _wait_controller(self, stop: threading.Event) -> None:
        wait0 = time.monotonic()
        deadline = wait0 + self.wait_for_controller
        next_tick = -math.inf
        twin = self.twin
        while not self.controller_seen and not stop.is_set():
            if twin.startup and time.monotonic() >= next_tick:
                # the drives boot, are configured and enabled while the robot waits; in
                # real time their clock runs meanwhile (heartbeats go on), in lockstep it
                # stands still like the controller's. Every _TWIN_TICK, not per frame: a
                # slow machine must keep up with the frames.
                next_tick = time.monotonic() + _TWIN_TICK
                self._twin_wait = 0.0 if self.lockstep else time.monotonic() - wait0
                # first what waits in the queue (a robot back from a stall finds the
                # controller's frames there), at the twin's clock now; then the tick, so
                # that heartbeats and watchdogs are judged on the frames that came
                for _ in range(_DRAIN_MAX):
                    item = self._recv(0.0)
                    if item is None:
                        break
                    self._handle(item)
                twin.tick(self.t + self._twin_wait)
                self._pending.clear()
                self._answered.clear()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                log.warning(
                    "robot: no controller heartbeat within %.1f s; starting anyway",
                    self.wait_for_controller,
                )
                return
            wait = max(0.0, next_tick - time.monotonic()) if twin.startup else 0.1
            # a twin with nothing to bring up takes no answers before the first position
            # (a previous controller's commands); one with a start-up drops them per tick
            self._handle(self._recv(min(remaining, wait), answers=twin.startup))

    def _wait_done(self) -> None:
        self._twin_wait = 0.0

    def _collect_lockstep(self, stop: threading.Event) -> None:
        if self.sensor_fault == "silent":
            return  # nothing to answer: the controller is not waited for
        timeout = self.lockstep_timeout / 200 if self._waiting_short else self.lockstep_timeout
        deadline = time.monotonic() + timeout
        recv = self._recv
        while len(self._answered) < 4 and not stop.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.lockstep_timeouts += 1
                self._waiting_short = True
                return
            self._handle(recv(remaining))
        self._waiting_short = False
        if self.quiet_gc is not None:
            self.quiet_gc.quiet_point()  # answered: the controller waits for the next frame

    def _collect_until(self, deadline: float, stop: threading.Event) -> None:
        recv = self._recv
        quiet = self.quiet_gc
        while not stop.is_set():
            remaining = deadline - self.clock()
            if remaining <= 0:
                return
            self._handle(recv(remaining))
            if quiet is not None and len(self._answered) == 4:
                quiet.quiet_point()  # this period's commands are in: idle until the deadline
                quiet = None

    # ------------------------------------------------------------------ single steps
    # One cycle is publish() -> collect(...) -> advance(); step_lockstep() and run() are
    # made of these, and a single-threaded driver (the fault scenarios) can call them
    # with the controller polled in between.
    def publish(self) -> None:
        """Publish position ``k`` (and the statuses / heartbeat due at ``k``)."""
        self._publish()

    def collect(self, timeout: float = 0.0) -> int:
        """Take the commands that arrive within ``timeout`` s (0: those already queued).

        Returns the number of drive units that have a command answering position ``k``.
        """
        deadline = time.monotonic() + timeout  # wall time, whatever self.clock is
        while True:
            item = self._recv(max(0.0, deadline - time.monotonic()))
            if item is None:
                if time.monotonic() >= deadline:
                    return len(self._answered)
                continue
            self._handle(item)

    def advance(self) -> None:
        """Integrate drives and body over one sensor period (``k`` -> ``k + 1``)."""
        self._integrate()

    # ------------------------------------------------------------------ loop
    def step_lockstep(self, stop: threading.Event | None = None) -> None:
        """One lockstep cycle: publish position k, collect its commands, advance to k+1."""
        stop = stop if stop is not None else threading.Event()
        self._publish()
        self._collect_lockstep(stop)
        self._integrate()

    def run(
        self,
        stop: threading.Event | None = None,
        duration: float | None = None,
        on_period: Callable[[RobotNode], None] | None = None,
    ) -> dict[str, Any]:
        """Run until ``stop`` is set or the sample at ``duration`` (s, simulated) is done.

        Like ``hilbridge sim``, samples ``k = 0 .. floor(duration * rate)`` are published
        (and each is followed by its period of motion).

        Parameters
        ----------
        duration : float, optional
            Simulated time (s); None or ``inf``: until ``stop``.
        on_period : callable, optional
            Called after every period (progress bars, fault scripts).

        Returns
        -------
        dict
            :meth:`summary`.

        Raises
        ------
        ParameterError
            ``duration`` is NaN or ``-inf``.
        """
        if duration is None or duration == math.inf:
            n_end = None  # until stop
        elif math.isfinite(duration):
            # as many frames as the controller counts in duration (its nominal period)
            n_end = math.floor(duration / self.nominal_period + 1e-9) + 1
        else:
            raise ParameterError("duration", f"must be a number of seconds or None, got {duration}")
        stop = stop if stop is not None else threading.Event()
        self.stopped_by = None
        if self.wait_for_controller > 0:
            self._wait_controller(stop)
            self._wait_done()
        if self.lockstep:
            while not stop.is_set() and (n_end is None or self.k < n_end):
                self.step_lockstep(stop)
                if on_period is not None:
                    on_period(self)
        else:
            self._run_realtime(stop, n_end, on_period)
        self.stopped_by = "stop" if stop.is_set() else "duration"
        return self.summary()

    def _run_realtime(
        self,
        stop: threading.Event,
        n_end: int | None,
        on_period: Callable[[RobotNode], None] | None,
    ) -> None:
        """Publish frame ``k`` at deadline ``k`` (absolute), frames ``0 .. n_end - 1``.

        The robot's time is the deadline's index: when the machine misses deadlines, the
        periods in between are integrated and their frames are counted as missed (their E2E
        counters are used up, so the controller sees them as lost and keeps the same time).
        After the last frame's period the motion is integrated, as in lockstep.
        """
        ticker = DeadlineTicker(self.period, clock=self.clock, sleep=self.sleep)
        self._wall0 = ticker.t0
        published = False  # frame self.k has been published (its period not yet integrated)
        while not stop.is_set():
            late = ticker.wait(stop)
            if late is None:
                break
            # the deadline just reached (later ones skipped when the machine was late)
            target = ticker.k - 1
            if n_end is not None:
                target = min(target, n_end - 1)
            if published:
                if self.k >= target:
                    break  # the last frame's period is over (n_end reached)
                self._integrate()
            # deadlines the machine could not keep: the sensor missed those frames (and
            # those that passed meanwhile: a frame goes out less than a period late)
            last = n_end - 1 if n_end is not None else math.inf
            while self.k < target or (
                self.k < last and self.clock() >= ticker.t0 + (self.k + 1) * self.period
            ):
                self.sensor_missed += 1
                self.codec.encode(PositionFrame(*self.pose[:2]))  # counter shows the loss
                self._integrate()
            if ticker.k < self.k + 1:
                ticker.missed += self.k + 1 - ticker.k
                ticker.k = self.k + 1
            self.publish_lateness.record(late)
            self._publish()
            published = True
            if on_period is not None:
                on_period(self)
            self._collect_until(ticker.deadline, stop)
        if published and not stop.is_set():
            self._integrate()  # the last frame's period of motion

    def summary(self) -> dict[str, Any]:
        """Counters (the JSON of ``hilbridge robot``)."""
        out: dict[str, Any] = {
            "node": "robot",
            "stopped_by": self.stopped_by,
            "sim_s": self.t,
            "periods": self.k,
            "commands_rx": self.commands_rx,
            "commands_invalid": self.commands_invalid,
            "commands_stale": self.commands_stale,
            "watchdog_trips": self.watchdog_trips,
            "watchdog_active": [d.watchdog for d in self.drives],
            "lockstep_timeouts": self.lockstep_timeouts,
            "sensor_missed": self.sensor_missed,
            "pose": {"x": self.pose.x, "y": self.pose.y, "beta": self.pose.beta},
        }
        if self.reference is not None:
            n = self._ss_n
            out["rms_ss"] = math.sqrt(self._ss_sum / n) if n else math.nan
            out["max_ss"] = self._ss_max if n else math.nan
            out["rms_meas_ss"] = math.sqrt(self._ss_meas_sum / n) if n else math.nan
        out["drives"] = {
            "protocol": self.twin.name,
            "frames_rx": self.drive_frames,
            "speeds": self.twin.speeds(),
        }
        out.update(self.endpoint.counters())
        if not self.lockstep:
            out.update(self.publish_lateness.summary().as_dict("deadline"))
            out.pop("overruns", None)
            out["deadline_overruns"] = self.publish_lateness.overruns
        return out
