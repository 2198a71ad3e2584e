"""Controller safety state machine: INIT -> TRACKING -> DEGRADED -> SAFE_STOP -> recovery.

Pure logic: no clock, no I/O. Every method takes ``now`` (s), any monotonic clock the caller
uses consistently (the node's monotonic clock in real time, simulated time in lockstep).

States and what the wheels are commanded (the node maps :attr:`SafetyMonitor.action` to a
:class:`~hilbridge.core.pipeline.ControllerCore` call):

=========  =========================================  ==========================================
state      entered when                               wheels commanded
=========  =========================================  ==========================================
INIT       start                                      ``stop``: zero speed, steering held
TRACKING   ``init_frames`` valid positions (INIT);    ``step`` on every accepted position
           one valid position (DEGRADED);
           ``recover_frames`` consecutive valid
           positions (SAFE_STOP)
DEGRADED   a position frame rejected, or none for     ``coast`` (model propagation) while at
           more than ``1 + jitter_tolerance``         most ``coast_periods`` periods are
           periods (TRACKING)                         missing, then ``stop``
SAFE_STOP  no valid position for more than            ``stop``: zero speed, steering held
           ``stale_periods`` periods; an implausible
           position (jump, frozen values); bus-off /
           interface down; a burst of transport faults;
           a drive fault (EMCY, fault bit, axis error,
           heartbeat lost, axis left Operation enabled,
           power cycle) or drives no longer ready
=========  =========================================  ==========================================

Drives (when the node has a drive backend, :meth:`SafetyMonitor.require_drives`): INIT waits
for :meth:`SafetyMonitor.on_drives` to report all axes ready before it tracks. A drive fault
latches SAFE_STOP: valid positions alone never leave it. Recovery is explicit
(:meth:`SafetyMonitor.request_recovery`, from a command or the ``drive_recovery = "auto"``
policy) and rate limited (``drive_recovery_interval`` s after the fault and after the last
recovery); then the drives must be ready again and ``recover_frames`` valid positions follow.

In no state does the monitor itself produce a wheel value: it only chooses which of the core's
outputs (all finite and within :class:`~hilbridge.core.params.Limits`) is sent.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass
from enum import Enum, IntEnum
from typing import NamedTuple

from hilbridge.core.params import ControllerParams
from hilbridge.core.validators import ParameterError, check_int, check_positive

__all__ = [
    "NON_SEVERE_TRANSPORT_FAULTS",
    "Action",
    "Backoff",
    "ControllerState",
    "Plausibility",
    "SafetyMonitor",
    "SafetyParams",
    "Transition",
]


class ControllerState(IntEnum):
    """Controller safety state (sent on the wire in ControllerStatus)."""

    INIT = 0
    TRACKING = 1
    DEGRADED = 2
    SAFE_STOP = 3


class Action(Enum):
    """What the node commands the wheels this tick.

    ``TRACK``: ``ControllerCore.step`` with the accepted measurement; ``COAST``:
    ``ControllerCore.coast`` (no measurement, propagate the model); ``STOP``:
    ``ControllerCore.stop`` (zero speed, steering held).
    """

    TRACK = "track"
    COAST = "coast"
    STOP = "stop"


#: Transport fault reasons that are only counted (and escalate to SAFE_STOP when
#: ``fault_burst`` of them arrive within ``stale_periods`` sensor periods). Any other reason
#: (``"bus_off"``, ``"interface_down"``, an unknown string) stops the robot at once.
NON_SEVERE_TRANSPORT_FAULTS = frozenset(
    {"tx_full", "send_failed", "error_passive", "error_warning", "error_frame"}
)


#: Upper bound of the integer counts: they are multiplied by floats (``stale_periods *
#: sensor_period``) and sized into C (``deque(maxlen=fault_burst)``).
_INT_MAX = 1_000_000_000


def _check_positive_int(name: str, value: object, minimum: int) -> None:
    check_int(f"safety.{name}", value, minimum, _INT_MAX)


def _check_positive_float(name: str, value: object, allow_zero: bool = False) -> None:
    check_positive(f"safety.{name}", value, allow_zero=allow_zero)


@dataclass(frozen=True)
class SafetyParams:
    """Safety thresholds.

    The sensor period is not one of them: it is ``1 / controller.rate_hz``, given to
    :class:`SafetyMonitor` and :class:`Plausibility` by the node.

    Parameters
    ----------
    stale_periods : int
        No valid position for more than this many periods -> SAFE_STOP.
    coast_periods : int
        While at most this many periods are missing, DEGRADED coasts on the model; beyond
        that (but before SAFE_STOP) it commands zero speed. Must be <= ``stale_periods``.
    recover_frames : int
        Consecutive valid positions (each within ``1 + jitter_tolerance`` periods of the
        previous one) needed to leave SAFE_STOP.
    init_frames : int
        Consecutive valid positions needed to leave INIT.
    jitter_tolerance : float
        Fraction of a period a frame may be late before it counts as missing.
    fault_burst : int
        Non-severe transport faults (e.g. TX queue full) within ``stale_periods`` periods that
        escalate to SAFE_STOP.
    max_speed : float
        Fastest plausible robot speed (m/s): a position step larger than
        ``max_speed * (1 + lost) * sensor_period + jump_margin`` is a jump.
    jump_margin : float
        Allowance for measurement noise in the jump test (m).
    frozen_frames : int
        This many bit-identical positions in a row while the commanded speed is at least
        ``moving_speed`` are frozen sensor values (0 disables the test).
    moving_speed : float
        Commanded body speed (m/s) above which the robot must be seen to move.
    max_transitions : int
        Transitions kept in :attr:`SafetyMonitor.transitions` (oldest dropped first).
    drive_recovery : {"manual", "auto"}
        After a drive fault: recover only on request (``"manual"``), or request it by
        policy once ``drive_recovery_interval`` has passed (``"auto"``).
    drive_recovery_interval : float
        Least time (s) from a drive fault, and from the last recovery, to the next recovery.
    """

    stale_periods: int = 3
    coast_periods: int = 2
    recover_frames: int = 5
    init_frames: int = 1
    jitter_tolerance: float = 0.5
    fault_burst: int = 5
    max_speed: float = 4.0
    jump_margin: float = 0.15
    frozen_frames: int = 20
    moving_speed: float = 0.1
    max_transitions: int = 10_000
    drive_recovery: str = "manual"
    drive_recovery_interval: float = 5.0

    def __post_init__(self) -> None:
        _check_positive_int("stale_periods", self.stale_periods, 1)
        _check_positive_int("coast_periods", self.coast_periods, 0)
        if self.coast_periods > self.stale_periods:
            raise ParameterError(
                "safety.coast_periods",
                f"must be <= stale_periods ({self.stale_periods}), got {self.coast_periods}",
            )
        _check_positive_int("recover_frames", self.recover_frames, 1)
        _check_positive_int("init_frames", self.init_frames, 1)
        _check_positive_float("jitter_tolerance", self.jitter_tolerance, allow_zero=True)
        if self.jitter_tolerance >= 1.0:
            raise ParameterError(
                "safety.jitter_tolerance", f"must be < 1 period, got {self.jitter_tolerance}"
            )
        _check_positive_int("fault_burst", self.fault_burst, 1)
        _check_positive_float("max_speed", self.max_speed)
        _check_positive_float("jump_margin", self.jump_margin, allow_zero=True)
        _check_positive_int("frozen_frames", self.frozen_frames, 0)
        if self.frozen_frames == 1:
            raise ParameterError("safety.frozen_frames", "must be 0 (off) or >= 2, got 1")
        _check_positive_float("moving_speed", self.moving_speed)
        _check_positive_int("max_transitions", self.max_transitions, 1)
        if self.drive_recovery not in ("manual", "auto"):
            raise ParameterError(
                "safety.drive_recovery", f"must be manual or auto, got {self.drive_recovery!r}"
            )
        _check_positive_float("drive_recovery_interval", self.drive_recovery_interval)


class Transition(NamedTuple):
    """One state change: at ``t`` (s), ``from_state`` -> ``to_state``, because ``reason``."""

    t: float
    from_state: ControllerState
    to_state: ControllerState
    reason: str


def _sensor_period(period: float | None) -> float:
    """The position frames' period (s): given, else that of the default controller rate."""
    if period is None:
        return 1.0 / ControllerParams().rate_hz
    return check_positive("safety.sensor_period", period)


class SafetyMonitor:
    """The controller's safety state machine (see the module docstring for the table).

    Parameters
    ----------
    params : SafetyParams
        Thresholds.
    sensor_period : float, optional
        Nominal period of the position frames (s); default ``1 / ControllerParams().rate_hz``.

    Attributes
    ----------
    state : ControllerState
        Current state.
    transitions : list[Transition]
        State changes, oldest first (at most ``params.max_transitions``).
    frames_ok, frames_rejected : int
        Position frames reported accepted / rejected.
    transport_faults : collections.Counter[str]
        Transport faults by reason.
    implausible : collections.Counter[str]
        Implausible positions by reason.
    """

    def __init__(
        self, params: SafetyParams | None = None, sensor_period: float | None = None
    ) -> None:
        self.params = params if params is not None else SafetyParams()
        self.sensor_period = _sensor_period(sensor_period)
        self.state = ControllerState.INIT
        self.transitions: list[Transition] = []
        self.transitions_dropped = 0
        self.frames_ok = 0
        self.frames_rejected = 0
        self.transport_faults: Counter[str] = Counter()
        self.implausible: Counter[str] = Counter()
        self._last_valid: float | None = None  # time of the last accepted position (s)
        self._streak = 0  # consecutive valid positions
        self._missed = 0  # whole sensor periods missing at the last evaluation
        self._recent_faults: deque[float] = deque(maxlen=self.params.fault_burst)
        self.drive_faults: Counter[str] = Counter()
        self.recoveries = 0
        self.recoveries_refused = 0
        self._drives_required = False
        self._drives_ready = True
        self._drive_latched = False  # a drive fault holds SAFE_STOP until a recovery
        self._last_drive_event = -math.inf  # last drive fault or recovery (s)

    # -- queries -----------------------------------------------------------------------
    @property
    def missed_periods(self) -> int:
        """Sensor periods missing at the last call (0 while frames arrive on time)."""
        return self._missed

    @property
    def last_valid(self) -> float | None:
        """Time (s) of the last accepted position frame, None before the first."""
        return self._last_valid

    @property
    def action(self) -> Action:
        """What to command the wheels now (after the latest ``on_*`` call)."""
        if self.state is ControllerState.TRACKING:
            return Action.TRACK
        if self.state is ControllerState.DEGRADED and self._missed <= self.params.coast_periods:
            return Action.COAST
        return Action.STOP

    # -- events ------------------------------------------------------------------------
    def on_position(self, now: float, ok: bool) -> ControllerState:
        """A position frame arrived at ``now`` (s); ``ok``: accepted by codec and plausibility."""
        if not self._check_time(now):
            return self.state
        self._evaluate_staleness(now)
        if not ok:
            self.frames_rejected += 1
            self._streak = 0
            if self.state is ControllerState.TRACKING:
                self._go(now, ControllerState.DEGRADED, "position rejected")
            return self.state
        self.frames_ok += 1
        p = self.params
        on_time = (
            self._last_valid is not None
            and now - self._last_valid <= (1.0 + p.jitter_tolerance) * self.sensor_period
        )
        self._streak = self._streak + 1 if on_time else 1
        self._last_valid = now
        self._missed = 0
        if self._drives_required and not self._drives_ready:
            return self.state  # INIT waits for the drives; a SAFE_STOP waits for them too
        if self.state is ControllerState.INIT and self._streak >= p.init_frames:
            self._go(now, ControllerState.TRACKING, "sensor valid")
        elif self.state is ControllerState.DEGRADED:
            self._go(now, ControllerState.TRACKING, "position recovered")
        elif (
            self.state is ControllerState.SAFE_STOP
            and self._streak >= p.recover_frames
            and not self._drive_latched
        ):
            self._go(now, ControllerState.TRACKING, f"recovered: {self._streak} valid frames")
        return self.state

    # -- drives ------------------------------------------------------------------------
    def require_drives(self) -> None:
        """The node has a drive backend: track only while :meth:`on_drives` says ready."""
        self._drives_required = True
        self._drives_ready = False

    @property
    def drive_latched(self) -> bool:
        """A drive fault holds SAFE_STOP until :meth:`request_recovery`."""
        return self._drive_latched

    def on_drives(self, now: float, ready: bool) -> ControllerState:
        """The drives report whether all axes are enabled and following set-points.

        Ready -> not ready while TRACKING or DEGRADED (without a fault reported first) is a
        drive fault in itself.
        """
        if not self._check_time(now):
            return self.state
        was, self._drives_ready = self._drives_ready, bool(ready)
        if was and not ready and self.state in (ControllerState.TRACKING, ControllerState.DEGRADED):
            self.on_drive_fault(now, "drives not ready")
        return self.state

    def on_drive_fault(self, now: float, reason: str) -> ControllerState:
        """A drive fault (``reason`` names the axis and the fault): SAFE_STOP, latched."""
        self.drive_faults[reason.split(":")[1].strip() if ":" in reason else reason] += 1
        if not self._check_time(now):
            return self.state
        self._drive_latched = True
        self._last_drive_event = now
        self._streak = 0
        if self.state is not ControllerState.SAFE_STOP:
            self._go(now, ControllerState.SAFE_STOP, f"drive: {reason}")
        return self.state

    def recovery_due(self, now: float) -> bool:
        """A recovery request at ``now`` would be granted (latched, interval passed)."""
        return (
            self._drive_latched
            and math.isfinite(now)
            and now - self._last_drive_event >= self.params.drive_recovery_interval
        )

    def request_recovery(self, now: float) -> bool:
        """Explicit recovery from a drive fault; True if granted (the node then restarts
        its drives). Refused (and counted) before ``drive_recovery_interval`` has passed
        since the fault or the last recovery, or when there is nothing to recover."""
        if not self.recovery_due(now):
            self.recoveries_refused += 1
            return False
        self._drive_latched = False
        self._last_drive_event = now
        self.recoveries += 1
        self._drives_ready = False
        return True

    def on_tick(self, now: float) -> ControllerState:
        """Periodic check at ``now`` (s): a late or missing sensor degrades, then stops."""
        if self._check_time(now):
            self._evaluate_staleness(now)
        return self.state

    def on_implausible(self, now: float, reason: str) -> ControllerState:
        """An accepted frame failed a plausibility check (``"jump"``, ``"frozen"``): stop.

        Such a frame is not passed to ``on_position``; the monitor counts it as rejected.
        """
        if not self._check_time(now):
            return self.state
        self.implausible[reason] += 1
        self.frames_rejected += 1
        self._streak = 0
        if self.state is not ControllerState.SAFE_STOP:
            self._go(now, ControllerState.SAFE_STOP, f"implausible position: {reason}")
        return self.state

    def on_transport_fault(self, now: float, reason: str) -> ControllerState:
        """A transport fault at ``now`` (s).

        Reasons in :data:`NON_SEVERE_TRANSPORT_FAULTS` are counted and stop the robot only
        when ``fault_burst`` of them arrive within ``stale_periods`` sensor periods; any other
        reason (``"bus_off"``, ``"interface_down"``, ...) stops it at once. Recovery then
        needs ``recover_frames`` consecutive valid positions received after the fault.
        """
        self.transport_faults[reason] += 1
        if not self._check_time(now):
            return self.state
        p = self.params
        if reason in NON_SEVERE_TRANSPORT_FAULTS:
            self._recent_faults.append(now)
            window = p.stale_periods * self.sensor_period
            burst = (
                len(self._recent_faults) == p.fault_burst and now - self._recent_faults[0] <= window
            )
            if not burst:
                return self.state
            why = f"transport: {p.fault_burst} faults in {window:g} s ({reason})"
        else:
            why = f"transport: {reason}"
        self._streak = 0
        if self.state is not ControllerState.SAFE_STOP:
            self._go(now, ControllerState.SAFE_STOP, why)
        return self.state

    # -- internals ---------------------------------------------------------------------
    def _check_time(self, now: float) -> bool:
        """A non-finite clock reading is a fault in itself: stop rather than guess."""
        if isinstance(now, (int, float)) and math.isfinite(now):
            return True
        self._streak = 0
        if self.state is not ControllerState.SAFE_STOP:
            self._go(math.nan, ControllerState.SAFE_STOP, f"non-finite time {now!r}")
        return False

    def _evaluate_staleness(self, now: float) -> None:
        p = self.params
        if self._last_valid is None:
            return
        age = max(0.0, now - self._last_valid)  # a clock stepping back never reads as stale
        # a frame counts as missing once it is jitter_tolerance of a period late
        self._missed = max(0, math.floor(age / self.sensor_period - p.jitter_tolerance))
        # relative epsilon: a frame exactly N periods late is not yet stale, whatever the rounding
        stale = age > p.stale_periods * self.sensor_period * (1.0 + 1e-9)
        if self.state in (ControllerState.TRACKING, ControllerState.DEGRADED) and stale:
            self._go(now, ControllerState.SAFE_STOP, f"sensor stale: {age * 1e3:.1f} ms")
        elif self.state is ControllerState.TRACKING and self._missed >= 1:
            self._go(now, ControllerState.DEGRADED, f"sensor late: {self._missed} missing")

    def _go(self, now: float, to: ControllerState, reason: str) -> None:
        self.transitions.append(Transition(now, self.state, to, reason))
        self.state = to
        excess = len(self.transitions) - self.params.max_transitions
        if excess > 0:
            del self.transitions[:excess]
            self.transitions_dropped += excess


class Plausibility:
    """Checks that catch what E2E cannot: position jumps and frozen values with fresh CRCs.

    A frame that fails goes to :meth:`SafetyMonitor.on_implausible` (SAFE_STOP) instead of
    the controller. After a jump, later frames are compared with the last *received*
    position, so a relocalised sensor is re-acquired after ``recover_frames`` frames.
    Frozen values are latched: once reported, every identical position is "frozen" until
    the value changes, so the controller does not re-acquire a dead sensor once stopped.

    Parameters
    ----------
    params : SafetyParams
        Uses ``max_speed``, ``jump_margin``, ``frozen_frames``, ``moving_speed``.
    sensor_period : float, optional
        As in :class:`SafetyMonitor`.
    """

    def __init__(
        self, params: SafetyParams | None = None, sensor_period: float | None = None
    ) -> None:
        self.params = params if params is not None else SafetyParams()
        self.sensor_period = _sensor_period(sensor_period)
        self._last: tuple[float, float] | None = None
        self._same = 0  # consecutive bit-identical positions while commanded to move
        self._latched = False  # "frozen" reported: until the position changes

    def reset(self) -> None:
        """Forget the last position (e.g. after the bus was reopened)."""
        self._last = None
        self._same = 0
        self._latched = False

    def check(self, x: float, y: float, lost: int = 0, v_cmd: float = 0.0) -> str | None:
        """Return ``None`` if plausible, else why: ``"non_finite"``, ``"jump"``, ``"frozen"``.

        Parameters
        ----------
        x, y : float
            Decoded position (m).
        lost : int
            Frames lost before this one (from the E2E counter).
        v_cmd : float
            Body speed (m/s) commanded on the previous tick.
        """
        p = self.params
        if not (math.isfinite(x) and math.isfinite(y)):
            return "non_finite"
        last, self._last = self._last, (x, y)
        if last is None:
            return None
        if self._latched:
            # frozen values stay implausible until they change, even once the robot has
            # stopped (a stopped robot cannot show that the sensor is alive)
            if (x, y) == last:
                return "frozen"
            self._latched = False
            self._same = 0
        step = math.hypot(x - last[0], y - last[1])
        reach = p.max_speed * (1 + max(0, lost)) * self.sensor_period + p.jump_margin
        if step > reach:
            self._same = 0
            return "jump"
        moving = math.isfinite(v_cmd) and abs(v_cmd) >= p.moving_speed
        self._same = self._same + 1 if (moving and (x, y) == last) else 0
        if p.frozen_frames and self._same >= p.frozen_frames - 1:
            self._latched = True
            return "frozen"
        return None


@dataclass(frozen=True)
class Backoff:
    """Exponential reopen backoff for a bus that went off or down (pure; time passed in).

    ``delay(n)`` is the wait (s) before reopen attempt ``n`` (0-based):
    ``min(maximum, initial * factor**n)``.
    """

    initial: float = 0.05
    factor: float = 2.0
    maximum: float = 2.0

    def __post_init__(self) -> None:
        for name in ("initial", "factor", "maximum"):
            check_positive(f"backoff.{name}", getattr(self, name))
        if self.factor < 1:
            raise ParameterError("backoff.factor", f"must be >= 1, got {self.factor}")
        if self.maximum < self.initial:
            raise ParameterError(
                "backoff.maximum", f"must be >= initial ({self.initial}), got {self.maximum}"
            )

    def delay(self, attempt: int) -> float:
        """Wait (s) before reopen attempt ``attempt`` (0-based)."""
        if attempt <= 0 or self.factor == 1:
            return float(self.initial)
        # cap the exponent: no overflow however long the outage
        n_cap = math.ceil(math.log(self.maximum / self.initial) / math.log(self.factor))
        return float(min(self.maximum, self.initial * self.factor ** min(attempt, n_cap)))
