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
        assert key in row, key
    assert row["rss_1min_mb"] is None and row["rss_end_mb"] > 0  # a 1 s run: no "at 1 min"
    assert row["safe_stops"] >= 0 and math.isfinite(row["tick_max_ms"])
    assert row["errors_from_outage"][0][0] == pytest.approx(0.5)
    assert "pause_max_ms" in row and row["pause_max_ms"] is None  # lockstep: no deadlines
