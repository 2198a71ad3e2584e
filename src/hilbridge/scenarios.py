"""The fault scenario suite: controller + virtual robot in one process, faults injected.

Each scenario runs the real :class:`~hilbridge.nodes.controller.ControllerNode` and
:class:`~hilbridge.nodes.robot.RobotNode` on an in-process ``virtual`` bus, the controller's
bus wrapped in a :class:`~hilbridge.faults.FaultyBus`. One thread drives both nodes on a
simulated clock ("fast real time"): per sensor period the robot publishes, the controller
is polled ``polls`` times across the period (so its staleness timer fires at sub-period
resolution, as it would in real time), then the robot takes the commands and integrates.
Runs are deterministic: the same scenario and seed give the same figures.

Figures per scenario (``hilbridge scenarios --json``):

* ``injected`` / ``detected``: faults injected and the controller's count of them (codec
  rejections by reason, lost frames from the E2E counter, plausibility and transport faults;
  for one-off events such as a sensor loss, 1 = the controller reacted);
* ``time_to_safe_stop_s``: from the first injected fault to zero-speed commands on all four
  wheels (controller loss: to all four drive units at standstill; bus-off: to SAFE_STOP,
  since no command can be sent), None where the robot should keep going;
* ``recovery_s``: from the end of the fault to TRACKING;
* ``rms_after_recovery``: RMS of the true position error against the controller's reference
  (its reference time: with ``trajectory.on_stop = "hold"`` it stands still while the
  robot is stopped, and goes on from where the robot stopped), from ``settle`` s after
  recovery (for a fault lasting to the end: ``settle`` s after it starts) to the end, and
  ``rms_limit`` = ``rms_factor`` x the fault-free run's RMS over the same kind of window;
* ``error_recovery_s``: from the end of the fault to the last time the true error (against
  the controller's reference) exceeds ``rms_factor`` x the fault-free run's ``rms_ss``
  (t >= 10 s); None for a fault lasting to the end, or when the error is not back by the
  end of the run;
* ``invalid_commands``: wheel commands sent that were non-finite or outside the DBC range
  (decoded from the wire), which must be 0 everywhere.
"""

from __future__ import annotations

import itertools
import math
import time
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import can

from hilbridge.codec import Codec, WheelCommandFrame
from hilbridge.core.drive import DriveParams, RobotParams
from hilbridge.core.params import ControllerParams, NoiseParams
from hilbridge.core.safety import ControllerState, SafetyParams
from hilbridge.core.trajectory import make_trajectory
from hilbridge.core.validators import ParameterError, check_positive
from hilbridge.faults import FaultRule, FaultScript, FaultyBus
from hilbridge.sdnotify import SystemdNotifier
from hilbridge.timing import ManualClock
from hilbridge.transport import ReopeningBus, open_bus

__all__ = [
    "SCENARIOS",
    "Scenario",
    "ScenarioResult",
    "SuiteConfig",
    "format_table",
    "run_scenario",
    "run_suite",
]

_channels = itertools.count()


@dataclass(frozen=True)
class Scenario:
    """One fault scenario.

    Parameters
    ----------
    name, title : str
        Short key and one-line description.
    rules : tuple of FaultRule
        Faults on the controller's bus; their windows are relative to ``start`` (a rule's
        ``start``/``stop`` of 0/inf mean the whole fault window).
    sensor_silent : bool
        The robot's localisation sensor sends nothing during the window.
    controller_crash : bool
        The controller stops (no brake on exit) during the window and restarts after it.
    reopen : bool
        The controller's bus is a :class:`~hilbridge.transport.ReopeningBus`: a bus that went
        down is closed and reopened with backoff (opening fails while the interface is down).
    duration : float
        Fault window length (s).
    persistent : bool
        The fault lasts until the end of the run (no recovery expected).
    should_stop : bool
        The robot must be stopped; ``max_stop_periods`` bounds the time (sensor periods),
        ``None`` = the drive units' watchdog timeout plus their brake ramp.
    stop_measure : str
        ``"commands"`` (zero-speed commands), ``"drives"`` (drive units at standstill) or
        ``"state"`` (controller in SAFE_STOP).
    detect : tuple of str
        What counts as detected: codec rejection reasons, ``"lost"`` (E2E lost frames),
        ``"tx_errors"``, ``"implausible"``, ``"stop"`` (a one-off event followed by a stop),
        ``"late"`` (degraded for a late frame).
    event : bool
        The fault is one event (injected = 1, detected = 1 if the controller reacted).
    require_all_detected : bool
        Pass needs ``detected == injected``.
    judge_rms : bool
        Pass needs ``rms_after_recovery <= rms_limit``. Off where the robot is stopped:
        re-converging after a stop takes as long as the initial convergence (about 10 s,
        a property of the controller, reported but not judged).
    """

    name: str
    title: str
    rules: tuple[FaultRule, ...] = ()
    sensor_silent: bool = False
    controller_crash: bool = False
    reopen: bool = False
    duration: float = 1.0
    persistent: bool = False
    should_stop: bool = False
    max_stop_periods: float | None = 3.0
    stop_measure: str = "commands"
    detect: tuple[str, ...] = ()
    event: bool = False
    require_all_detected: bool = True
    judge_rms: bool = True

    def __post_init__(self) -> None:
        if self.stop_measure not in ("commands", "drives", "state"):
            raise ParameterError("stop_measure", f"unknown {self.stop_measure!r}")


POS = 0x110  # Position (DBC BO_ 272)
_POS = frozenset({POS})

#: The suite. Rule windows are relative to the fault start.
SCENARIOS: tuple[Scenario, ...] = (
    Scenario(
        "bitflip",
        "corrupted position frames (1-bit flips, 5 %)",
        rules=(FaultRule("bitflip", ids=_POS, p=0.05),),
        duration=3.0,
        detect=("crc",),
    ),
    Scenario(
        "bitflip_multi",
        "corrupted position frames (3-bit flips, 5 %)",
        rules=(FaultRule("bitflip", ids=_POS, p=0.05, length=3),),
        duration=3.0,
        detect=("crc", "counter_repeated", "counter_stale", "out_of_range"),
    ),
    Scenario(
        "repeated_counter",
        "repeated counters (duplicated position frames, 10 %)",
        rules=(FaultRule("duplicate", ids=_POS, p=0.1),),
        duration=3.0,
        detect=("counter_repeated",),
    ),
    Scenario(
        "skipped_counter",
        "skipped counters (position frames dropped, 5 %)",
        rules=(FaultRule("drop", ids=_POS, p=0.05),),
        duration=3.0,
        detect=("lost",),
    ),
    Scenario(
        "sensor_loss",
        "localisation sensor silent for 1 s",
        sensor_silent=True,
        should_stop=True,
        detect=("stop",),
        event=True,
        judge_rms=False,
    ),
    Scenario(
        "sensor_outage",
        "localisation sensor silent for 0.5 s (hold: the path resumes where the robot stopped)",
        sensor_silent=True,
        duration=0.5,
        should_stop=True,
        detect=("stop",),
        event=True,
        judge_rms=False,
    ),
    Scenario(
        "controller_loss",
        "controller crashes for 1 s (no brake on exit), then restarts",
        controller_crash=True,
        should_stop=True,
        max_stop_periods=None,
        stop_measure="drives",
        detect=("stop",),
        event=True,
        judge_rms=False,  # the restarted controller also starts its reference at t = 0
    ),
    Scenario(
        "loss_10pct",
        "10 % random loss of position frames, to the end",
        rules=(FaultRule("drop", ids=_POS, p=0.1),),
        duration=math.inf,
        persistent=True,
        detect=("lost", "counter_stale"),
    ),
    Scenario(
        "bursts",
        "bursts of 5 lost position frames (2 % start chance)",
        rules=(FaultRule("burst", ids=_POS, p=0.02, length=5),),
        duration=3.0,
        should_stop=True,
        detect=("lost", "counter_stale"),
        judge_rms=False,
    ),
    Scenario(
        "delay_jitter",
        "position frames delayed 3 ms + up to 7 ms jitter",
        rules=(FaultRule("delay", ids=_POS, delay=0.003, jitter=0.007),),
        duration=3.0,
        detect=("late",),
        require_all_detected=False,  # only frames later than the jitter tolerance count
    ),
    Scenario(
        "frozen",
        "frozen sensor: the same payload repeated (repeated counter)",
        rules=(FaultRule("freeze", ids=_POS),),
        should_stop=True,
        detect=("counter_repeated", "counter_stale"),
        judge_rms=False,
    ),
    Scenario(
        "frozen_fresh",
        "frozen values with fresh counter and CRC",
        rules=(FaultRule("freeze_fresh", ids=_POS),),
        should_stop=True,
        max_stop_periods=21.0,  # frozen_frames (20) identical positions, + 1 period
        detect=("implausible",),
        event=True,
        judge_rms=False,
    ),
    Scenario(
        "position_jump",
        "position jumps 0.5 m (valid E2E) for 1 s",
        rules=(FaultRule("jump", ids=_POS, dx=0.5),),
        should_stop=True,
        max_stop_periods=1.0,
        detect=("implausible",),
        event=True,
        judge_rms=False,
    ),
    Scenario(
        "babbling",
        "babbling node: ID 0x000 at full bus rate (500 kbit/s)",
        rules=(FaultRule("babble", ids=frozenset({0x000})),),
        duration=3.0,
        detect=("unknown_id",),
    ),
    Scenario(
        "bus_off",
        "bus-off for 1 s (sends fail, error frame, nothing received)",
        rules=(FaultRule("bus_off", direction="both"),),
        should_stop=True,
        stop_measure="state",
        detect=("stop",),
        event=True,
        judge_rms=False,
    ),
    Scenario(
        "interface_down",
        "interface down for 1 s: bus closed, reopened with backoff",
        rules=(FaultRule("interface_down"),),
        reopen=True,
        should_stop=True,
        stop_measure="state",
        detect=("stop",),
        event=True,
        judge_rms=False,
    ),
    Scenario(
        "tx_full",
        "TX queue full (ENOBUFS on 5 % of sends)",
        rules=(FaultRule("tx_full", p=0.05),),
        duration=3.0,
        detect=("tx_errors",),
    ),
    Scenario(
        "error_passive",
        "error-passive controller: error frames at 100/s",
        rules=(FaultRule("error_passive", rate=100.0),),
        duration=3.0,
        detect=("error_frame",),
    ),
)


@dataclass(frozen=True)
class SuiteConfig:
    """Common settings of the scenario runs (default: the paper's Section 5 run).

    Faults start at ``start`` s, once the controller has converged (about 10 s from the
    paper's initial pose). The RMS window starts ``settle`` s after the fault clears and
    the controller is back in TRACKING, and the run ends ``tail`` s after that.
    """

    controller: ControllerParams = field(default_factory=ControllerParams)
    safety: SafetyParams | None = None
    drive: DriveParams = field(default_factory=DriveParams)
    robot: RobotParams = field(default_factory=RobotParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    start: float = 12.0  # s: faults start here
    settle: float = 1.0  # s after recovery before the RMS window
    tail: float = 3.0  # s of RMS window
    persistent_s: float = 6.0  # s a fault lasting "to the end" runs for
    polls: int = 4  # controller polls per sensor period
    rms_factor: float = 2.0
    seed: int = 1

    def __post_init__(self) -> None:
        for name in ("start", "settle", "tail", "persistent_s", "rms_factor"):
            check_positive(f"scenarios.{name}", getattr(self, name))
        if not (isinstance(self.polls, int) and self.polls >= 1):
            raise ParameterError("scenarios.polls", f"must be an integer >= 1, got {self.polls!r}")

    @property
    def period(self) -> float:
        return 1.0 / self.controller.rate_hz

    def end_of(self, scn: Scenario) -> float:
        """Simulated end time (s) of a scenario's run."""
        if scn.persistent:
            return self.start + self.persistent_s
        return self.start + scn.duration + self.settle + self.tail + 1.0  # 1 s for recovery


@dataclass
class ScenarioResult:
    """Figures of one scenario (see the module docstring)."""

    scenario: str
    title: str
    injected: int
    detected: int
    time_to_safe_stop_s: float | None
    recovery_s: float | None
    rms_after_recovery: float | None
    rms_limit: float | None
    error_recovery_s: float | None
    invalid_commands: int
    safe_stops: int
    final_state: str
    passed: bool
    failures: list[str] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "title": self.title,
            "injected": self.injected,
            "detected": self.detected,
            "time_to_safe_stop_s": _round(self.time_to_safe_stop_s),
            "recovery_s": _round(self.recovery_s),
            "rms_after_recovery": _round(self.rms_after_recovery, 6),
            "rms_limit": _round(self.rms_limit, 6),
            "error_recovery_s": _round(self.error_recovery_s),
            "invalid_commands": self.invalid_commands,
            "safe_stops": self.safe_stops,
            "final_state": self.final_state,
            "passed": self.passed,
            "failures": list(self.failures),
            "details": self.details,
        }


def _round(value: float | None, digits: int = 4) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), digits)


class CommandWatch:
    """Listener on the controller's endpoint: decodes every wheel command it sends.

    Records when all four wheels were last commanded zero speed, and counts commands that
    do not decode, are non-finite or lie outside the DBC range.
    """

    def __init__(self, clock: Callable[[], float]) -> None:
        self.clock = clock
        self.codec = Codec()
        self.command_ids = set(self.codec.command_ids.values())
        self.invalid = 0
        self.commands = 0
        self._speed: dict[int, float] = {}
        self.zero_since: float | None = None  # sim time all four became zero (None: moving)
        self.zero_times: list[float] = []  # each time all four became zero

    def __call__(self, msg: can.Message) -> None:
        if msg.is_rx or msg.arbitration_id not in self.command_ids:
            return
        self.commands += 1
        self.codec.reset_counters()  # failed sends skip counters: judge values only
        frame = self.codec.decode(msg)
        if not isinstance(frame, WheelCommandFrame) or not (
            math.isfinite(frame.speed) and math.isfinite(frame.angle)
        ):
            self.invalid += 1
            return
        self._speed[int(frame.unit)] = 0.0 if frame.brake else frame.speed
        zero = len(self._speed) == 4 and all(v == 0.0 for v in self._speed.values())
        if zero and self.zero_since is None:
            self.zero_since = self.clock()
            self.zero_times.append(self.zero_since)
        elif not zero:
            self.zero_since = None


@dataclass
class _Trace:
    """What a scenario run recorded."""

    controllers: list[Any]
    robot: Any
    injected: Counter[str]  # faults injected, summed over (re)opened buses
    reopens: int
    watch: CommandWatch
    t_ctrl: list[float]  # controller reference time after each robot period (nan: none)
    first_injection: float | None
    fault_start: float
    fault_stop: float
    end: float
    wall_s: float
    max_pending: int


def _shifted(rule: FaultRule, start: float, stop: float) -> FaultRule:
    """Place a rule's window (relative to the fault start) inside [start, stop)."""
    lo = start + rule.start
    hi = stop if math.isinf(rule.stop) else min(stop, start + rule.stop)
    return replace(rule, start=lo, stop=hi)


def _simulate(
    scn: Scenario, cfg: SuiteConfig, baseline: bool = False, end: float | None = None
) -> _Trace:
    from hilbridge.nodes.controller import ControllerNode
    from hilbridge.nodes.robot import RobotNode

    period = cfg.period
    start = cfg.start
    stop = math.inf if scn.persistent else start + scn.duration
    end = cfg.end_of(scn) if end is None else end
    n_periods = round(end / period)
    clock = ManualClock()
    rules = () if baseline else tuple(_shifted(r, start, stop) for r in scn.rules)
    first: list[float] = []

    def on_inject(kind: str, msg: can.Message) -> None:
        if not first:
            first.append(clock.t)

    channel = f"hilbridge-scenario-{next(_channels)}"
    script = FaultScript(rules, seed=cfg.seed)
    opened: list[FaultyBus] = []

    def open_faulty() -> FaultyBus:
        if opened and any(r.kind == "interface_down" and r.active(clock.t) for r in rules):
            raise can.CanInitializationError("interface down: No such device")
        inner = open_bus(interface="virtual", channel=channel)
        # one fault schedule (from t = 0) across reopened buses
        opened.append(FaultyBus(inner, script, clock=clock, on_inject=on_inject, t0=0.0))
        return opened[-1]

    r_bus = open_bus(interface="virtual", channel=channel)
    c_bus: can.BusABC
    try:
        c_bus = ReopeningBus(open_faulty, clock=clock) if scn.reopen else open_faulty()
    except Exception:
        r_bus.shutdown()
        raise
    watch = CommandWatch(clock)
    safety = cfg.safety if cfg.safety is not None else SafetyParams()

    def new_controller() -> Any:
        return ControllerNode(
            c_bus,
            cfg.controller,
            safety,
            listeners=[watch],
            clock=clock,
            brake_on_exit=False,
            notifier=SystemdNotifier(None),
            overrun_warnings=False,  # a simulated clock: no deadline to miss
        )

    controllers = [new_controller()]
    robot = RobotNode(
        r_bus,
        cfg.robot,
        cfg.drive,
        cfg.noise,
        cfg.controller.geometry,
        lockstep=True,  # commands take effect from the start of the period they answer
        record=n_periods + 1,
        clock=clock,
        rate_hz=cfg.controller.rate_hz,
    )
    t_ctrl: list[float] = []
    max_pending = 0
    wall0 = time.perf_counter()
    crashed = False
    try:
        for k in range(n_periods):
            t = k * period
            clock.t = t
            in_window = not baseline and start <= t < stop
            robot.sensor_fault = "silent" if (scn.sensor_silent and in_window) else None
            if scn.controller_crash and not baseline:
                if in_window and not crashed:
                    crashed = True
                    if not first:
                        first.append(t)
                elif crashed and not in_window:
                    crashed = False
                    # a restarted process opens a new socket: no backlog of old frames
                    while c_bus.recv(0) is not None:
                        pass
                    controllers.append(new_controller())
            robot.publish()
            ctrl = controllers[-1]
            for j in range(cfg.polls):
                clock.t = t + j * period / cfg.polls
                if not crashed:
                    while ctrl.poll(0):
                        pass
            max_pending = max(max_pending, sum(f.pending for f in opened))
            out = ctrl.last_out
            t_ctrl.append(out.t_ref if out is not None else math.nan)
            # RobotNode.step_lockstep waits (wall time) for the controller's answer, which
            # a single-threaded driver cannot give: the same cycle, controller polled between
            robot.collect(0.0)
            robot.advance()
    finally:
        wall = time.perf_counter() - wall0
        c_bus.shutdown()
        r_bus.shutdown()
    injected: Counter[str] = Counter()
    for f in opened:
        injected.update(f.injected)
    return _Trace(
        controllers=controllers,
        robot=robot,
        injected=injected,
        reopens=getattr(c_bus, "reopens", 0),
        watch=watch,
        t_ctrl=t_ctrl,
        first_injection=first[0] if first else None,
        fault_start=start,
        fault_stop=stop,
        end=n_periods * period,
        wall_s=wall,
        max_pending=max_pending,
    )


def _rms_window(trace: _Trace, cfg: SuiteConfig, t0: float, t1: float) -> float:
    """RMS of |true position - reference at the controller's time| over [t0, t1) (s)."""
    traj = make_trajectory(cfg.controller.trajectory)
    total = 0.0
    n = 0
    for sample, t_c in zip(trace.robot.samples, trace.t_ctrl, strict=False):
        if not (t0 <= sample.t < t1) or not math.isfinite(t_c):
            continue
        ref = traj.ref(t_c)
        total += (sample.x - ref[0]) ** 2 + (sample.y - ref[1]) ** 2
        n += 1
    return math.sqrt(total / n) if n else math.nan


def _errors(trace: _Trace, cfg: SuiteConfig) -> list[tuple[float, float]]:
    """``(t, |true position - reference at the controller's time|)`` per robot sample."""
    traj = make_trajectory(cfg.controller.trajectory)
    out = []
    for sample, t_c in zip(trace.robot.samples, trace.t_ctrl, strict=False):
        if math.isfinite(t_c):
            ref = traj.ref(t_c)
            out.append((sample.t, math.hypot(sample.x - ref[0], sample.y - ref[1])))
    return out


def _error_recovery(trace: _Trace, cfg: SuiteConfig, base: _Trace) -> float | None:
    """Fault end -> last true error above ``rms_factor`` x the fault-free ``rms_ss`` (s)."""
    if math.isinf(trace.fault_stop):
        return None
    limit = cfg.rms_factor * _rms_window(base, cfg, min(10.0, cfg.start), base.end)
    errors = [(t, e) for t, e in _errors(trace, cfg) if t >= trace.fault_stop]
    if not errors or not errors[-1][1] <= limit:
        return None  # not back within the run
    last = trace.fault_stop
    for t, e in errors:
        if not e <= limit:
            last = t
    return max(0.0, last - trace.fault_stop)


def _transitions(trace: _Trace) -> list[Any]:
    out = []
    for ctrl in trace.controllers:
        out.extend(ctrl.safety.transitions)
    return out


def _detected(scn: Scenario, trace: _Trace, stopped: bool) -> int:
    ctrls = trace.controllers
    n = 0
    for what in scn.detect:
        if what == "lost":
            n += sum(c.codec.lost_frames for c in ctrls)
        elif what == "tx_errors":
            n += sum(sum(c.endpoint.tx_errors.values()) for c in ctrls)
        elif what == "implausible":
            n += sum(sum(c.safety.implausible.values()) for c in ctrls)
        elif what == "stop":
            n += int(stopped)
        elif what == "late":
            n += sum(
                1
                for tr in _transitions(trace)
                if tr.reason.startswith("sensor late") and tr.t >= trace.fault_start
            )
        else:
            n += sum(c.codec.rejections[what] for c in ctrls)
    return n


def _injected(scn: Scenario, trace: _Trace) -> int:
    if scn.sensor_silent or scn.controller_crash:
        return 1  # one event, not a frame fault
    inj = trace.injected
    return sum(inj[r.kind] for r in scn.rules)


def _drives_stopped_at(trace: _Trace, after: float) -> float | None:
    for s in trace.robot.samples:
        if s.t >= after and all(abs(v) < 1e-3 for v in s.speeds):
            return float(s.t)
    return None


def _speed_at(trace: _Trace, t: float) -> float:
    for s in trace.robot.samples:
        if s.t >= t:
            return max(abs(v) for v in s.speeds)
    return 0.0


def run_scenario(
    scn: Scenario, cfg: SuiteConfig | None = None, base: _Trace | None = None
) -> ScenarioResult:
    """Run one scenario and judge it.

    Parameters
    ----------
    scn : Scenario
    cfg : SuiteConfig, optional
    base : optional
        Fault-free run from :func:`baseline` lasting at least as long as this scenario
        (made when omitted).
    """
    cfg = cfg if cfg is not None else SuiteConfig()
    period = cfg.period
    if base is None or base.end < cfg.end_of(scn) - 1e-9:
        base = baseline(cfg, [scn])
    trace = _simulate(scn, cfg)
    transitions = _transitions(trace)
    start = trace.fault_start
    onset = trace.first_injection if trace.first_injection is not None else start
    failures: list[str] = []

    stops = [tr for tr in transitions if tr.to_state is ControllerState.SAFE_STOP]
    stop_at: float | None = None
    if scn.stop_measure == "drives":
        stop_at = _drives_stopped_at(trace, onset)
    elif scn.stop_measure == "state":
        stop_at = next((tr.t for tr in stops if tr.t >= onset), None)
    else:
        stop_at = next((t for t in trace.watch.zero_times if t >= onset), None)
        if stop_at is None and trace.watch.zero_since is not None:
            stop_at = trace.watch.zero_since if trace.watch.zero_since >= onset else None
    stopped = stop_at is not None and stop_at < trace.fault_stop + period

    time_to_stop = (stop_at - onset) if (scn.should_stop and stop_at is not None) else None
    if scn.should_stop:
        if time_to_stop is None:
            failures.append("robot not stopped")
        else:
            if scn.max_stop_periods is not None:
                bound = scn.max_stop_periods * period
            else:  # drive watchdog timeout + brake ramp from the speed at the crash
                d = cfg.drive
                bound = (
                    d.watchdog_periods * period
                    + _speed_at(trace, onset) / d.brake_decel
                    + 2 * period
                )
            if time_to_stop > bound + 1e-9:
                failures.append(f"stopped after {time_to_stop:.3f} s > {bound:.3f} s")
    # (where no stop is expected, a stop is allowed if tracking recovers: judged by the RMS)

    # recovery: the end of the fault (or the restart) to the last entry into TRACKING
    recovery: float | None = None
    t_eval: float
    if scn.persistent:
        t_eval = start + cfg.settle
    else:
        after = [
            tr.t for tr in transitions if tr.to_state is ControllerState.TRACKING and tr.t >= start
        ]
        final_tracking = trace.controllers[-1].safety.state is ControllerState.TRACKING
        if not final_tracking:
            failures.append(f"not TRACKING at the end ({trace.controllers[-1].safety.state.name})")
        t_back = max(after) if after else trace.fault_stop
        recovery = max(0.0, t_back - trace.fault_stop)
        t_eval = max(t_back, trace.fault_stop) + cfg.settle
    rms = _rms_window(trace, cfg, t_eval, trace.end)
    limit = cfg.rms_factor * _rms_window(base, cfg, t_eval, trace.end)
    if scn.judge_rms and not (rms <= limit):
        failures.append(f"rms {rms:.4f} m > {limit:.4f} m")

    injected = _injected(scn, trace)
    detected = _detected(scn, trace, stopped)
    if scn.event:
        injected, detected = 1, int(detected > 0)
    if injected == 0:
        failures.append("nothing injected")
    if scn.require_all_detected and detected != injected:
        failures.append(f"detected {detected} of {injected}")
    if trace.watch.invalid:
        failures.append(f"{trace.watch.invalid} invalid wheel commands")

    ctrl = trace.controllers[-1]
    details = {
        "onset_s": round(onset, 4),
        "fault_stop_s": None if math.isinf(trace.fault_stop) else round(trace.fault_stop, 4),
        "rejections": dict(sum((c.codec.rejections for c in trace.controllers), Counter())),
        "lost_frames": sum(c.codec.lost_frames for c in trace.controllers),
        "implausible": dict(ctrl.safety.implausible),
        "transport_faults": dict(ctrl.safety.transport_faults),
        "tx_errors": dict(ctrl.endpoint.tx_errors),
        "faults_injected": dict(trace.injected),
        "bus_reopens": trace.reopens,
        "commands": trace.watch.commands,
        "watchdog_trips": trace.robot.watchdog_trips,
        "max_held_frames": trace.max_pending,
        "latency_p99_ms": _round(ctrl.stats.summary().p99_ms, 3),
        "overruns": ctrl.stats.overruns,
        "transitions": len(transitions),
        "sim_s": round(trace.end, 3),
        "wall_s": round(trace.wall_s, 3),
    }
    return ScenarioResult(
        scenario=scn.name,
        title=scn.title,
        injected=injected,
        detected=detected,
        time_to_safe_stop_s=time_to_stop,
        recovery_s=recovery,
        rms_after_recovery=rms if math.isfinite(rms) else None,
        rms_limit=limit if scn.judge_rms else None,
        error_recovery_s=_error_recovery(trace, cfg, base),
        invalid_commands=trace.watch.invalid,
        safe_stops=len(stops),
        final_state=ctrl.safety.state.name,
        passed=not failures,
        failures=failures,
        details=details,
    )


def baseline(cfg: SuiteConfig | None = None, scenarios: Iterable[Scenario] = SCENARIOS) -> _Trace:
    """Fault-free run as long as the longest of ``scenarios`` (the RMS reference)."""
    cfg = cfg if cfg is not None else SuiteConfig()
    end = max((cfg.end_of(s) for s in scenarios), default=cfg.start + cfg.settle + cfg.tail)
    return _simulate(Scenario("baseline", "no faults"), cfg, baseline=True, end=end)


def run_suite(
    names: Iterable[str] | None = None,
    cfg: SuiteConfig | None = None,
    progress: Callable[[ScenarioResult], None] | None = None,
) -> tuple[float, list[ScenarioResult]]:
    """Run the named scenarios (default: all).

    Returns
    -------
    baseline_rms : float
        Fault-free RMS (m) from ``start + settle`` to the end of the fault-free run.
    results : list of ScenarioResult
    """
    cfg = cfg if cfg is not None else SuiteConfig()
    by_name = {s.name: s for s in SCENARIOS}
    selected = list(by_name) if names is None else list(names)
    unknown = [n for n in selected if n not in by_name]
    if unknown:
        raise ParameterError(
            "scenarios", f"unknown: {', '.join(unknown)}; known: {', '.join(by_name)}"
        )
    scenarios = [by_name[n] for n in selected]
    base = baseline(cfg, scenarios)
    results = []
    for scn in scenarios:
        result = run_scenario(scn, cfg, base)
        results.append(result)
        if progress is not None:
            progress(result)
    return _rms_window(base, cfg, cfg.start + cfg.settle, base.end), results


def format_table(results: Sequence[ScenarioResult], baseline_rms: float) -> str:
    """The suite as a plain-text table."""

    def num(v: float | None, fmt: str) -> str:
        return "-" if v is None else format(v, fmt)

    def mm(v: float | None) -> str:
        return "-" if v is None else f"{v * 1e3:.2f}"

    head = (
        f"{'scenario':<17} {'injected':>8} {'detected':>8} {'t_stop_s':>8} "
        f"{'recov_s':>7} {'err_rec_s':>9} {'rms_mm':>7} {'lim_mm':>6} {'stops':>5} "
        f"{'final':<9} result"
    )
    lines = [head, "-" * len(head)]
    for r in results:
        lines.append(
            f"{r.scenario:<17} {r.injected:>8} {r.detected:>8} "
            f"{num(r.time_to_safe_stop_s, '.3f'):>8} {num(r.recovery_s, '.3f'):>7} "
            f"{num(r.error_recovery_s, '.2f'):>9} "
            f"{mm(r.rms_after_recovery):>7} {mm(r.rms_limit):>6} "
            f"{r.safe_stops:>5} {r.final_state:<9} "
            f"{'PASS' if r.passed else 'FAIL: ' + '; '.join(r.failures)}"
        )
    passed = sum(r.passed for r in results)
    lines.append("-" * len(head))
    lines.append(f"{passed}/{len(results)} passed; fault-free rms {baseline_rms * 1e3:.2f} mm")
    return "\n".join(lines)
