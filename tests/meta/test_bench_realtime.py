"""benchmarks/bench_realtime.py runs and computes what it prints (no timing asserted)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from types import ModuleType

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_realtime.py"


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_realtime", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_error_recovery_is_the_last_excursion_after_the_return(bench: ModuleType) -> None:
    errors = [(12.0, 0.5), (12.5, 0.2), (13.0, 0.001), (13.5, 0.01), (14.0, 0.001), (15, 0.0)]
    assert bench.error_recovery(errors, 12.5, 0.005) == pytest.approx(1.0)  # last above: 13.5
    assert bench.error_recovery(errors, 14.0, 0.005) == 0.0
    assert bench.error_recovery([*errors, (16.0, 0.1)], 12.5, 0.005) == math.inf  # not back


def test_ratios_are_against_the_same_noise_lockstep(bench: ModuleType) -> None:
    rows = [
        {"noise": "none", "case": "lockstep", "rms_ss_mm": 2.0},
        {"noise": "none", "case": "idle", "rms_ss_mm": 2.5},
        {"noise": "fast", "case": "lockstep", "rms_ss_mm": 20.0},
        {"noise": "fast", "case": "load1", "rms_ss_mm": 22.0},
    ]
    assert bench.ratios(rows) == {
        "fast": {"load1": pytest.approx(1.1)},
        "none": {"idle": pytest.approx(1.25)},
    }


def test_one_run_reports_every_column(bench: ModuleType) -> None:
    row = bench.run_one("lockstep", "none", 1.0, 0, True, None, (0.5, 0.1))
    for key, _, _, _ in bench.COLUMNS:
        assert key in row or key in bench.PARENT_COLUMNS, key
    assert row["rss_1min_mb"] is None and row["rss_end_mb"] > 0  # a 1 s run: no "at 1 min"
    assert row["safe_stops"] >= 0 and math.isfinite(row["tick_max_ms"])
    assert row["errors_from_outage"][0][0] == pytest.approx(0.5)
    assert "pause_max_ms" in row and row["pause_max_ms"] is None  # lockstep: no deadlines
    assert row["pauses"] == []  # lockstep: no late wake-ups are recorded


def test_a_pause_is_the_machines_only_when_a_probe_stall_overlaps_it(bench: ModuleType) -> None:
    # the robot could not run over [t - late, t]; the probe over [tp - lp, tp]
    stalls = [(100.0, 0.060), (200.0, 0.004)]
    # overlapping a 60 ms stall, 50 ms long: the machine's
    assert bench.attribute_pauses([(100.010, 0.050)], stalls) == (0.0, 1)
    # the same pause 0.2 s later: no stall then, the run's own
    assert bench.attribute_pauses([(100.300, 0.050)], stalls) == (pytest.approx(0.050), 0)
    # a 4 ms probe stall does not explain a 30 ms pause (less than half as long)
    assert bench.attribute_pauses([(200.001, 0.030)], stalls) == (pytest.approx(0.030), 0)
    # just outside the 1 ms slack on either side
    assert bench.attribute_pauses([(99.9385, 0.003)], stalls)[1] == 0  # ends before 99.94 - 1 ms
    assert bench.attribute_pauses([(99.9395, 0.003)], stalls)[1] == 1
    assert bench.attribute_pauses([(100.0115, 0.010)], stalls)[1] == 0  # starts after 100 + 1 ms
    assert bench.attribute_pauses([(100.0105, 0.010)], stalls)[1] == 1
    # the longest own pause of several, the explained one not counted in it
    mixed = [(100.0, 0.055), (150.0, 0.008), (160.0, 0.012)]
    assert bench.attribute_pauses(mixed, stalls) == (pytest.approx(0.012), 1)
    assert bench.attribute_pauses([], stalls) == (0.0, 0)
