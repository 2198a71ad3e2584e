"""Real-time helpers: deadlines, latency statistics, garbage collection out of the loop.

The ticker schedules tick ``k`` at ``t0 + k * period`` (absolute deadlines), so work done
inside a tick does not push later ticks back (no sleep-after-work drift). Statistics keep a
bounded, preallocated window of samples (memory does not grow with run length) plus exact
running counters. :class:`QuietGc` keeps the garbage collector's pauses out of the ticks.
"""

from __future__ import annotations

import gc
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

Clock = Callable[[], float]


class ManualClock:
    """A clock that reads what it is set to: simulated time, a log's timestamps, tests.

    Parameters
    ----------
    t : float
        The time (s) it reads; set :attr:`t` or call :meth:`advance` to move it.
    """

    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> float:
        """Move the clock ``dt`` s on; returns the new time."""
        self.t += dt
        return self.t


class DeadlineTicker:
    """Absolute-deadline periodic ticker.

    Parameters
    ----------
    period : float
        Tick period (s), > 0.
    clock : callable, optional
        Monotonic clock returning seconds (default :func:`time.monotonic`).
    start : float, optional
        Time of tick 0 (s, on ``clock``); default: now.
    sleep : callable, optional
        ``sleep(seconds)`` used to wait for a deadline instead of ``time.sleep`` (or the stop
        event's ``wait``): with a simulated ``clock`` it advances that clock (tests).

    Notes
    -----
    When a tick is late by more than a whole period the missed deadlines are skipped
    (counted in :attr:`missed`) rather than run back to back: a control loop should catch
    up with the present, not replay the past.
    """

    def __init__(
        self,
        period: float,
        clock: Clock = time.monotonic,
        start: float | None = None,
        sleep: Callable[[float], None] | None = None,
    ):
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"period: must be > 0 and finite, got {period}")
        self.period = period
        self.clock = clock
        self.sleep = sleep
        self.t0 = clock() if start is None else start
        self.k = 0
        self.missed = 0

    @property
    def deadline(self) -> float:
        """Absolute time (s) of the next tick."""
        return self.t0 + self.k * self.period

    def wait(self, stop: threading.Event | None = None) -> float | None:
        """Sleep until the next deadline and advance; return the lateness (s, >= 0).

        Returns None when ``stop`` was set while waiting.
        """
        deadline = self.deadline
        remaining = deadline - self.clock()
        if remaining > 0:
            if self.sleep is not None:
                self.sleep(remaining)
                if stop is not None and stop.is_set():
                    return None
            elif stop is not None:
                if stop.wait(remaining):
                    return None
            else:
                time.sleep(remaining)
        now = self.clock()
        late = max(0.0, now - deadline)
        self.k += 1
        if late > self.period:
            skip = int(late // self.period)
            self.k += skip
            self.missed += skip
        return late


@dataclass(frozen=True)
class StatsSummary:
    """Summary of a latency series (all in milliseconds except counts)."""

    count: int
    p50_ms: float
    p99_ms: float
    max_ms: float
    mean_ms: float
    jitter_ms: float  # standard deviation of the windowed samples
    overruns: int
    budget_ms: float

    def as_dict(self, prefix: str = "latency") -> dict[str, float | int]:
        """Flat dict for JSON output, keys like ``latency_p50_ms``."""
        return {
            f"{prefix}_count": self.count,
            f"{prefix}_p50_ms": round(self.p50_ms, 4),
            f"{prefix}_p99_ms": round(self.p99_ms, 4),
            f"{prefix}_max_ms": round(self.max_ms, 4),
            f"{prefix}_mean_ms": round(self.mean_ms, 4),
            f"{prefix}_jitter_ms": round(self.jitter_ms, 4),
            "overruns": self.overruns,
            f"{prefix}_budget_ms": round(self.budget_ms, 4),
        }


def _percentile(sorted_values: list[float], q: float) -> float:
    """Linear-interpolated percentile of an already sorted list (``q`` in [0, 100])."""
    if not sorted_values:
        return math.nan
    pos = (len(sorted_values) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(sorted_values) - 1)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (pos - lo)


class LatencyStats:
    """Per-tick latency, jitter and overruns against a budget.

    Parameters
    ----------
    budget : float
        Time budget of one tick (s), > 0 (``inf``: no overruns); a tick longer than this is
        an overrun.
    window : int
        Number of most recent samples kept for percentiles (bounded memory).
    log : logging.Logger, optional
        Where overruns are reported, rate-limited to one line per ``log_interval``.
    log_interval : float
        Minimum time between two overrun log lines (s, on ``clock``).
    clock : callable, optional
        Monotonic clock (s) of that rate limit (default :func:`time.monotonic`).

    Raises
    ------
    ValueError
        ``budget`` is not > 0 (NaN included).
    """

    def __init__(
        self,
        budget: float,
        window: int = 100_000,
        log: logging.Logger | None = None,
        log_interval: float = 5.0,
        clock: Clock = time.monotonic,
    ) -> None:
        if not budget > 0:  # also refuses NaN, which would make every tick an overrun
            raise ValueError(f"budget: must be > 0 s, got {budget}")
        if not (isinstance(window, int) and window >= 1):
            raise ValueError(f"window: must be an integer >= 1, got {window!r}")
        self.budget = budget
        # a preallocated ring (written in place: recording keeps no Python object), filled
        # now (np.zeros' pages would become resident one by one as the run writes them:
        # RSS creeping up by 8 bytes a tick until the ring is full)
        self._ring = np.full(window, 0.0)
        self._ring_mv: Any = memoryview(self._ring)  # type: ignore[arg-type]  # float items
        self.window = window
        self.count = 0
        self.overruns = 0
        self.max = 0.0
        self._sum = 0.0
        self._log = log
        self._log_interval = log_interval
        self._clock = clock
        self._last_log = -math.inf
        self._suppressed = 0
        self.last = 0.0

    def record(self, latency: float) -> bool:
        """Record one tick's latency (s); return True if it was an overrun."""
        self._ring_mv[self.count % self.window] = latency
        self.count += 1
        self._sum += latency
        self.last = latency
        if latency > self.max:
            self.max = latency
        if latency <= self.budget:
            return False
        self.overruns += 1
        if self._log is not None:
            now = self._clock()
            if now - self._last_log >= self._log_interval:
                extra = f" ({self._suppressed} more since last report)" if self._suppressed else ""
                self._log.warning(
                    "overrun: tick took %.3f ms, budget %.3f ms%s",
                    latency * 1e3,
                    self.budget * 1e3,
                    extra,
                )
                self._last_log = now
                self._suppressed = 0
            else:
                self._suppressed += 1
        return True

    @property
    def samples(self) -> NDArray[np.float64]:
        """The latencies in the window (s), oldest first (a copy)."""
        n = min(self.count, self.window)
        if self.count <= self.window:
            return self._ring[:n].copy()
        i = self.count % self.window
        return np.concatenate((self._ring[i:], self._ring[:i]))

    def summary(self) -> StatsSummary:
        """Percentiles over the window; count, max, mean and overruns over the whole run."""
        values = sorted(self.samples.tolist())
        n = len(values)
        if n:
            mean_w = sum(values) / n
            var = sum((v - mean_w) ** 2 for v in values) / n
        else:
            var = math.nan
        return StatsSummary(
            count=self.count,
            p50_ms=_percentile(values, 50) * 1e3,
            p99_ms=_percentile(values, 99) * 1e3,
            max_ms=self.max * 1e3,
            mean_ms=(self._sum / self.count * 1e3) if self.count else math.nan,
            jitter_ms=math.sqrt(var) * 1e3,
            overruns=self.overruns,
            budget_ms=self.budget * 1e3,
        )


class RateLimitedLog:
    """Log a repeated warning at most once per ``interval`` seconds, counting the rest."""

    def __init__(self, log: logging.Logger, interval: float = 5.0, clock: Clock = time.monotonic):
        self._log = log
        self._interval = interval
        self._clock = clock
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warning(self, key: str, msg: str, *args: object) -> None:
        """Emit ``msg % args`` unless ``key`` was logged less than ``interval`` ago."""
        now = self._clock()
        if now - self._last.get(key, -math.inf) >= self._interval:
            n = self._suppressed.pop(key, 0)
            suffix = f" ({n} similar suppressed)" if n else ""
            self._log.warning(msg + suffix, *args)
            self._last[key] = now
        else:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1


def sensor_periods(counter_step: int, elapsed: float, period: float, modulo: int = 16) -> int:
    """Sensor periods between two position frames, from their counter step and time apart.

    The E2E counter counts the frames the sensor produced (a frame it could not send, or
    that was lost, still used up its counter), modulo ``modulo``; the time between the two
    frames' receive timestamps tells how many times the counter wrapped: the result is the
    step ``counter_step + modulo * m`` nearest ``elapsed / period``. The counter decides
    within half its range (a frame delayed on its way, however late, keeps its index); time
    only unwraps it. (A sensor that fell silent does not advance its counter: its silence is
    then counted to within half the counter's range; :class:`SensorSchedule` corrects that.)

    Parameters
    ----------
    counter_step : int
        ``(counter - previous counter) % modulo``, 1 .. ``modulo - 1``.
    elapsed : float
        Time between the two frames' receptions (s); non-finite or negative: the counter
        alone.
    period : float
        Sensor period (s).
    modulo : int
        Counter modulo.

    Returns
    -------
    int
        Periods from the previous frame to this one, >= 1.
    """
    step = counter_step % modulo or modulo
    if not (math.isfinite(elapsed) and elapsed >= 0.0):
        return step  # no usable time (none, or timestamps going back): the counter alone
    m = max(0, round((elapsed / period - step) / modulo))
    return step + modulo * m


class SensorSchedule:
    """The sensor's own schedule: whole periods a sensor did not count (a silence).

    The E2E counter counts the frames a sensor *produced*; a sensor that fell silent (no
    fix, a hung process, an unplugged cable) produced none, so when it comes back its
    counter has not counted the silence, and :func:`sensor_periods` can place its frames
    up to half the counter's range off (a 0.5 s silence at 100 Hz, 50 periods, reads as
    48 = 16 * 3). The frames then arrive whole periods later than their index allows, and
    keep doing so: this class watches each accepted frame's lateness against the sensor's
    schedule, ``event = phase + k * period + lateness`` with ``phase`` the earliest
    ``event - k * period`` seen (allowed to creep up by ``creep`` s per s, a sensor clock
    that runs slow against ours), and once ``confirm`` frames in a row are at least
    ``s >= 2`` periods late (``floor(lateness / period + tol)``), it moves the index on by
    ``s`` (the smallest of them); a slip of one period needs ``confirm_one`` frames, since
    a sensor that stalls sends frames up to (not quite) a period late, with their counters
    (the virtual robot counts a frame it could not send in time as missed). One late frame
    (a sender preempted between sampling and sending, a frame delayed on its way) keeps its
    index: the frame after it is on time.

    Pure: the event times (s) are passed in (a re-run of a capture makes the same calls).

    Parameters
    ----------
    period : float
        Sensor period (s).
    confirm : int
        Frames in a row that must show a slip of two periods or more (>= 1).
    confirm_one : int
        Frames in a row that must show a slip of one period (>= 1).
    tol : float
        Lateness (periods) counted up to the next whole period: a frame ``1 - tol`` periods
        late is one period late (the phase's creep over a silence, timestamp jitter).
    creep : float
        How fast (s per s) the phase may move later between frames (a sensor's clock
        against ours: crystals are good to 1e-4).

    Attributes
    ----------
    slips : int
        Frames whose index was corrected.
    slipped : int
        Periods added by the corrections (net: negative for frames moved back).
    """

    def __init__(
        self,
        period: float,
        confirm: int = 2,
        confirm_one: int = 5,
        tol: float = 0.15,
        creep: float = 2e-4,
    ) -> None:
        self.period = period
        self.confirm = max(1, int(confirm))
        self.confirm_one = max(1, int(confirm_one))
        self.tol = tol
        self.creep = creep
        self.slips = 0
        self.slipped = 0
        self._phase = math.nan  # event time of index 0 (s); nan: no frame yet
        self._at = 0.0  # event time of the last update (s)
        self._run = 0  # consecutive frames at least one period late
        self._slip = 0  # the smallest slip among them (periods)

    def reset(self) -> None:
        """Forget the schedule (a new sensor time base starts at the next frame)."""
        self._phase = math.nan
        self._run = self._slip = 0

    def index(self, k: int, event: float, k_prev: int | None = None, modulo: int = 16) -> int:
        """The sensor index of a frame that :func:`sensor_periods` put at ``k``, received at
        event time ``event`` (s); ``k`` itself unless the sensor's schedule slipped.

        ``k_prev``: the index of the frame before (None: none). A frame cannot arrive before
        its time: one that the counter's unwrapping put ``modulo`` periods (or more) too far
        is moved back by whole counter ranges at once, down to just after ``k_prev``.
        """
        if not math.isfinite(event):
            return k
        period = self.period
        if math.isnan(self._phase):
            self._phase, self._at = event - k * period, event
            return k
        k_counter = k
        phase = self._phase + self.creep * max(event - self._at, 0.0)
        late = math.floor((event - phase) / period - k + self.tol)
        while late <= -1 and k_prev is not None and k - modulo > k_prev:
            k -= modulo
            late += modulo
        if late >= 1:
            self._slip = late if self._run == 0 else min(self._slip, late)
            self._run += 1
            if self._run >= (self.confirm if self._slip >= 2 else self.confirm_one):
                k += self._slip
                self._run = self._slip = 0
        else:
            self._run = self._slip = 0
        if k != k_counter:
            self.slips += 1
            self.slipped += k - k_counter
        self._phase = min(phase, event - k * period)
        self._at = event
        return k


@dataclass
class GcPauses:
    """Garbage collections of this process and how long each stopped it (``gc.callbacks``).

    Attributes
    ----------
    count : int
        Collections seen.
    max_s, total_s : float
        Longest and summed duration (s).
    by_generation : list of int
        Collections per generation (0, 1, 2).
    """

    count: int = 0
    max_s: float = 0.0
    total_s: float = 0.0
    by_generation: list[int] = field(default_factory=lambda: [0, 0, 0])
    _t0: float = 0.0

    def __call__(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
            return
        d = time.perf_counter() - self._t0
        self.count += 1
        self.total_s += d
        if d > self.max_s:
            self.max_s = d
        g = info.get("generation", 0)
        if 0 <= g < 3:
            self.by_generation[g] += 1

    def start(self) -> GcPauses:
        """Start measuring (adds this object to ``gc.callbacks``)."""
        if self not in gc.callbacks:
            gc.callbacks.append(self)
        return self

    def stop(self) -> None:
        """Stop measuring."""
        if self in gc.callbacks:
            gc.callbacks.remove(self)

    def as_dict(self) -> dict[str, float | int]:
        """Flat dict for JSON output."""
        return {
            "gc_collections": self.count,
            "gc_pause_max_ms": round(self.max_s * 1e3, 4),
            "gc_pause_total_ms": round(self.total_s * 1e3, 4),
        }


class QuietGc:
    """Keeps garbage collection out of the control loop.

    :meth:`start` (once start-up is done) collects everything, freezes what exists
    (``gc.freeze()``: never scanned again) and turns automatic collection off, so no
    collection can start inside a tick. The loop calls :meth:`quiet_point` when a tick's work
    is done and the node waits for its next frame: at most once every ``interval`` s it runs
    a collection there (of the young generations, or a full one every ``full_every``-th
    time), which finds the few objects created since (the nodes' ticks create none that
    survive). :meth:`stop` turns automatic collection back on. Every collection's pause is
    measured in :attr:`pauses`.

    Parameters
    ----------
    interval : float
        Seconds between two collections at quiet points.
    full_every : int
        Every so many quiet collections is a full one (generation 2); the others collect
        generations 0 and 1.
    clock : callable
        Monotonic clock (s) of ``interval``.
    """

    def __init__(
        self, interval: float = 1.0, full_every: int = 10, clock: Clock = time.monotonic
    ) -> None:
        if not (interval > 0 and math.isfinite(interval)):
            raise ValueError(f"interval: must be > 0 and finite, got {interval}")
        if not (isinstance(full_every, int) and full_every >= 1):
            raise ValueError(f"full_every: must be an integer >= 1, got {full_every!r}")
        self.interval = interval
        self.full_every = full_every
        self.clock = clock
        self.pauses = GcPauses()
        self.quiet_collections = 0
        self.active = False
        self._was_enabled = True
        self._next = math.inf

    def start(self) -> QuietGc:
        """Collect, freeze, disable automatic collection (idempotent)."""
        if self.active:
            return self
        self._was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()
        self.pauses.start()  # (the start-up collection above is not in the loop)
        self.active = True
        self._next = self.clock() + self.interval
        return self

    def quiet_point(self) -> None:
        """The loop has nothing to do until its next frame: collect here if one is due."""
        if not self.active:
            return
        now = self.clock()
        if now < self._next:
            return
        self._next = now + self.interval
        self.quiet_collections += 1
        gc.collect(2 if self.quiet_collections % self.full_every == 0 else 1)

    def stop(self) -> None:
        """Automatic collection back on (as it was), frozen objects back in the heap."""
        if not self.active:
            return
        self.active = False
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
        self.pauses.stop()

    def __enter__(self) -> QuietGc:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
