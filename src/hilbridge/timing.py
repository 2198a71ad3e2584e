"""Real-time helpers: an absolute-deadline ticker and latency / jitter / overrun statistics.

The ticker schedules tick ``k`` at ``t0 + k * period`` (absolute deadlines), so work done
inside a tick does not push later ticks back (no sleep-after-work drift). Statistics keep a
bounded window of samples (memory does not grow with run length) plus exact running
counters.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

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

    Notes
    -----
    When a tick is late by more than a whole period the missed deadlines are skipped
    (counted in :attr:`missed`) rather than run back to back: a control loop should catch
    up with the present, not replay the past.
    """

    def __init__(self, period: float, clock: Clock = time.monotonic, start: float | None = None):
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"period: must be > 0 and finite, got {period}")
        self.period = period
        self.clock = clock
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
            if stop is not None:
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
        self.budget = budget
        self.samples: deque[float] = deque(maxlen=window)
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
        self.samples.append(latency)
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

    def summary(self) -> StatsSummary:
        """Percentiles over the window; count, max, mean and overruns over the whole run."""
        values = sorted(self.samples)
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
