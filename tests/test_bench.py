"""The benchmark engine: it measures what it says (no timing assertions: see benchmarks/)."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from hilbridge import bench
from hilbridge.bench import BenchTargets, _check, _Harness, _percentile, _top_imports
from hilbridge.codec import Codec, WheelCommandFrame
from hilbridge.config import Config


def test_percentile_nearest_rank() -> None:
    ns = [1000 * k for k in range(1, 101)]  # 1..100 µs
    assert _percentile(ns, 50) == 50.0
    assert _percentile(ns, 99) == 99.0
    assert _percentile(ns, 100) == 100.0
    assert math.isnan(_percentile([], 50))


def test_measure_ticks_reports_consistent_figures() -> None:
    r = bench.measure_ticks(samples=300, warmup=50)
    for key in ("tick_p50_us", "tick_p99_us", "floor_p50_us", "floor_p99_us", "ratio_p50"):
        assert math.isfinite(r[key]) and r[key] > 0, key
    assert r["tick_p50_us"] <= r["tick_p99_us"] <= r["tick_max_us"]
    assert r["floor_p50_us"] <= r["floor_p99_us"] <= r["floor_max_us"]
    assert r["ratio_p50"] == pytest.approx(r["tick_p50_us"] / r["floor_p50_us"], rel=1e-2)
    # every measured tick tracked: a bench of SAFE_STOP ticks would flatter the controller
    assert r["tracking_fraction"] == 1.0
    assert r["samples"] == 300 and r["crc_backend"] == Codec().crc_backend


def test_floor_sends_the_same_frames_as_the_tick() -> None:
    """The floor's commands are valid frames (CRC, counter, values) of the same size."""
    harness = _Harness(Config(), "test-floor-frames")
    robot = Codec()
    try:
        for _ in range(30):
            harness.tick()
            harness.advance()
        harness.tick()
        tick_msgs = []
        while (msg := harness.bus_r.recv(0.0)) is not None:
            tick_msgs.append(msg)
        extra = harness.floor.extra_frames(tick_msgs)
        wheels = harness.wheels()
        harness.floor.run(harness.msg, wheels, extra)
        floor_msgs = []
        while (msg := harness.bus_fr.recv(0.0)) is not None:
            floor_msgs.append(msg)
    finally:
        harness.close()
    assert [m.arbitration_id for m in floor_msgs] == [m.arbitration_id for m in tick_msgs]
    assert [len(m.data) for m in floor_msgs] == [len(m.data) for m in tick_msgs]
    decoded = [robot.decode(m) for m in floor_msgs[:4]]
    assert all(isinstance(d, WheelCommandFrame) for d in decoded), decoded
    for d, (speed, angle) in zip(decoded, wheels, strict=True):
        assert isinstance(d, WheelCommandFrame)
        assert d.speed == pytest.approx(speed, abs=1e-3)
        assert d.angle == pytest.approx(angle, abs=1e-3)


def test_breakdown_covers_the_phases() -> None:
    r = bench.measure_breakdown(samples=200)
    tick, floor = r["tick_phases_us"], r["floor_phases_us"]
    for phase in ("decode", "encode", "send", "core", "core.prefilter", "core.observer"):
        assert tick[phase] > 0, phase
    assert tick["core"] >= tick["core.prefilter"]
    assert set(floor) == {"decode", "filterpy", "encode", "send", "total"}
    assert floor["total"] == pytest.approx(
        sum(v for k, v in floor.items() if k != "total"), abs=0.05
    )


@pytest.mark.slow
def test_startup_child_and_no_matplotlib() -> None:
    r = bench.measure_startup(runs=1, frames=30)
    assert r["matplotlib_imported"] is False
    assert 0 < r["startup_s"] < 120
    assert 0 < r["interpreter_s"] <= r["startup_s"] + 1
    assert r["rss_mb"] > 10 and r["rss_peak_mb"] >= r["rss_mb"]


@pytest.mark.slow
def test_controller_command_imports_no_plotting() -> None:
    code = (
        "import sys\n"
        "import hilbridge.commands.controller, hilbridge.nodes.controller\n"
        "import hilbridge.config, hilbridge.sdnotify\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
        "('matplotlib', 'hilbridge.plots', 'tqdm'))\n"
        "bad += [m for m in sys.modules if m.startswith('hilbridge.plots')]\n"
        "assert not bad, bad\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr


def test_config_and_sdnotify_import_no_can() -> None:
    code = (
        "import sys\n"
        "import hilbridge.config, hilbridge.sdnotify\n"
        "bad = [m for m in ('can', 'cantools', 'matplotlib', 'filterpy') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr


def test_checks_against_targets() -> None:
    targets = BenchTargets(ratio_p50=1.5, tick_p99_us=400, rss_mb=150, startup_s=3)
    good = {"ratio_p50": 1.2, "tick_p99_us": 300.0, "rss_mb": 90.0, "startup_s": 1.0}
    good |= {"matplotlib_imported": False, "tracking_fraction": 1.0}
    assert all(c["ok"] for c in _check(good, targets).values())
    assert len(_check(good, targets)) == 6
    for key, bad_value in (
        ("ratio_p50", 1.6),
        ("tick_p99_us", 401.0),
        ("rss_mb", 151.0),
        ("startup_s", 3.5),
        ("matplotlib_imported", True),
        ("tracking_fraction", 0.5),
    ):
        checks = _check({**good, key: bad_value}, targets)
        failed = [k for k, c in checks.items() if not c["ok"]]
        assert len(failed) == 1, (key, failed)


def test_top_imports_parsing() -> None:
    text = "\n".join(
        [
            "import time: self [us] | cumulative | imported package",
            "import time:       100 |        100 |     numpy.core",
            "import time:       200 |     250000 | numpy",
            "import time:        10 |       1500 | json",
            "garbage",
        ]
    )
    assert _top_imports(text) == [("numpy", 250.0), ("json", 1.5)]


def test_startup_without_an_optional_package() -> None:
    r = bench.measure_startup(runs=1, frames=10, without=["asammdf", "pandas"])
    assert r["startup_without"] == ["asammdf", "pandas"]
    assert "asammdf" not in r["heavy_imports"] and "pandas" not in r["heavy_imports"]
    assert "scipy" in r["heavy_imports"]  # filterpy's, really imported
