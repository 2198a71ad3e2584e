"""Tick timing: absolute deadlines, latency statistics, rate-limited overrun logs."""

from __future__ import annotations

import logging
import sys

import pytest

from hilbridge.timing import DeadlineTicker, LatencyStats, ManualClock, RateLimitedLog


def test_ticker_uses_absolute_deadlines(monkeypatch: pytest.MonkeyPatch) -> None:
    clock = ManualClock(100.0)
    monkeypatch.setattr("time.sleep", lambda s: setattr(clock, "t", clock.t + s))
    ticker = DeadlineTicker(0.01, clock=clock)
    assert ticker.wait() == 0.0  # tick 0 at once
    clock.t += 0.004  # work inside the tick does not shift the next deadline
    assert ticker.wait() == 0.0
    assert clock.t == pytest.approx(100.01)
    clock.t += 0.035  # a long stall: late, and the missed deadlines are skipped
    late = ticker.wait()
    assert late == pytest.approx(0.025)
    assert ticker.missed == 2
    assert ticker.deadline == pytest.approx(100.05)


def test_latency_stats_and_rate_limited_overrun_log(caplog: pytest.LogCaptureFixture) -> None:
    clock = ManualClock(100.0)
    log = logging.getLogger("test.latency")
    stats = LatencyStats(budget=0.005, window=1000, log=log, log_interval=5.0, clock=clock)
    with caplog.at_level(logging.WARNING, logger="test.latency"):
        for i in range(100):
            stats.record(0.001 if i % 10 else 0.007)
    s = stats.summary()
    assert s.count == 100 and s.overruns == 10
    assert s.p50_ms == pytest.approx(1.0) and s.max_ms == pytest.approx(7.0)
    assert s.p99_ms == pytest.approx(7.0)
    lines = [r.getMessage() for r in caplog.records]
    assert lines == ["overrun: tick took 7.000 ms, budget 5.000 ms"]  # 9 more suppressed
    clock.t += 6.0
    with caplog.at_level(logging.WARNING, logger="test.latency"):
        stats.record(0.009)
    assert "(9 more since last report)" in caplog.records[-1].getMessage()


def test_latency_window_is_bounded() -> None:
    stats = LatencyStats(budget=1.0, window=10)
    for i in range(1000):
        stats.record(i * 1e-3)
    assert len(stats.samples) == 10 and stats.count == 1000
    assert stats.summary().max_ms == pytest.approx(999.0)


def test_rate_limited_log(caplog: pytest.LogCaptureFixture) -> None:
    clock = ManualClock(100.0)
    rl = RateLimitedLog(logging.getLogger("test.rl"), interval=1.0, clock=clock)
    with caplog.at_level(logging.WARNING, logger="test.rl"):
        for _ in range(5):
            rl.warning("tx", "send failed: %s", "ENOBUFS")
        clock.t += 2.0
        rl.warning("tx", "send failed: %s", "ENOBUFS")
    msgs = [r.getMessage() for r in caplog.records]
    assert msgs == ["send failed: ENOBUFS", "send failed: ENOBUFS (4 similar suppressed)"]


@pytest.mark.parametrize("budget", [float("nan"), 0.0, -1.0])
def test_latency_budget_must_be_positive(budget: float) -> None:
    with pytest.raises(ValueError, match="budget"):
        LatencyStats(budget)
    assert LatencyStats(float("inf")).record(1e9) is False  # inf: no overruns


def _rss_kib() -> int:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise AssertionError("no VmRSS")  # pragma: no cover


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/status")
def test_latency_ring_is_resident_from_the_start() -> None:
    """The ring's memory is touched at construction, not tick by tick during the run (a
    long run's RSS would creep up by 8 bytes a tick until the window is full)."""
    window = 2_000_000  # 16 MB of float64
    before = _rss_kib()
    stats = LatencyStats(budget=1.0, window=window)
    grown = _rss_kib() - before
    assert grown >= 0.9 * window * 8 / 1024, grown
    before = _rss_kib()
    for _ in range(window // 2):
        stats.record(0.001)
    assert _rss_kib() - before < 0.05 * window * 8 / 1024  # recording touches nothing new
