"""A fast subset of the scenario suite, asserting the pass criteria of the brief."""

from __future__ import annotations

from dataclasses import replace

import pytest

from hilbridge.core.safety import SafetyParams
from hilbridge.scenarios import SCENARIOS, SuiteConfig, baseline, run_scenario

# short runs: faults from 2 s (during convergence: the RMS limit is taken from the
# fault-free run over the same window, so the comparison stays fair)
CFG = SuiteConfig(start=2.0, settle=0.5, tail=1.5, persistent_s=3.0)


BY_NAME = {s.name: s for s in SCENARIOS}


PERIOD = CFG.period


def short(name: str, duration: float = 1.0) -> object:
    scn = BY_NAME[name]
    return scn if scn.persistent else replace(scn, duration=min(scn.duration, duration))


@pytest.fixture(scope="module")
def base() -> object:
    return baseline(CFG, [short(n) for n in BY_NAME])


@pytest.mark.parametrize(
    "name", ["bitflip", "repeated_counter", "skipped_counter", "babbling", "error_passive"]
)
def test_every_faulty_frame_detected(name: str, base: object) -> None:
    r = run_scenario(short(name), CFG, base)
    assert r.injected > 0
    assert r.detected == r.injected  # 100 %
    assert r.time_to_safe_stop_s is None
    assert r.invalid_commands == 0
    assert r.final_state == "TRACKING"
    assert r.rms_after_recovery is not None and r.rms_after_recovery <= r.rms_limit
    assert r.passed, r.failures


def test_sensor_loss_stops_within_three_periods_and_recovers(base: object) -> None:
    r = run_scenario(short("sensor_loss"), CFG, base)
    assert r.passed, r.failures
    assert r.time_to_safe_stop_s is not None and r.time_to_safe_stop_s <= 3 * PERIOD + 1e-9
    assert r.recovery_s is not None and r.recovery_s <= 6 * PERIOD  # recover_frames = 5
    assert r.safe_stops == 1 and r.final_state == "TRACKING"


def test_controller_loss_drives_stop_within_watchdog_and_ramp(base: object) -> None:
    r = run_scenario(short("controller_loss"), CFG, base)
    assert r.passed, r.failures
    d = CFG.drive
    # wheel speeds are below 5 m/s: timeout + ramp from the highest possible speed
    assert r.time_to_safe_stop_s is not None
    assert r.time_to_safe_stop_s <= d.watchdog_periods * PERIOD + 5.0 / d.brake_decel
    assert r.details["watchdog_trips"] >= 4


def test_ten_percent_loss_tracks_within_twice_fault_free(base: object) -> None:
    r = run_scenario(short("loss_10pct"), CFG, base)
    assert r.passed, r.failures
    assert r.detected == r.injected > 10
    assert r.rms_after_recovery is not None and r.rms_after_recovery <= r.rms_limit


@pytest.mark.parametrize(
    ("name", "bound_periods"), [("frozen_fresh", 21), ("position_jump", 1), ("bus_off", 3)]
)
def test_stop_scenarios(name: str, bound_periods: int, base: object) -> None:
    r = run_scenario(short(name), CFG, base)
    assert r.passed, r.failures
    assert r.time_to_safe_stop_s is not None
    assert r.time_to_safe_stop_s <= bound_periods * PERIOD + 1e-9
    assert r.final_state == "TRACKING" and r.recovery_s is not None


def test_interface_down_reopens_with_backoff(base: object) -> None:
    r = run_scenario(short("interface_down"), CFG, base)
    assert r.passed, r.failures
    assert r.time_to_safe_stop_s is not None and r.time_to_safe_stop_s <= PERIOD
    assert r.details["bus_reopens"] == 1
    # reopened on the Backoff schedule (0.05, 0.1, 0.2, ... s), then 5 valid frames
    assert r.recovery_s is not None and 0.05 <= r.recovery_s <= 1.0
    assert r.details["transport_faults"]["interface_down"] >= 1


def test_judge_fails_a_slow_monitor(base: object) -> None:
    """The pass criteria can fail: a monitor that waits 10 periods is too slow."""
    # (coasting for 10 periods too: with coast_periods=2 the wheels get zero speed after the
    # third missing period, within the 3-period bound)
    slow = replace(CFG, safety=SafetyParams(stale_periods=10, coast_periods=10))
    r = run_scenario(short("sensor_loss"), slow, base)
    assert not r.passed
    assert any("stopped after" in f for f in r.failures)


def test_judge_fails_missed_detections(base: object) -> None:
    """The "everything injected was detected" criterion can fail (issue 16, item 9).

    The controller sees every skipped counter (lost frames); a judge told to look for CRC
    rejections instead finds none of them, and must fail the scenario on that alone.
    """
    scn = replace(short("skipped_counter"), detect=("crc",))
    r = run_scenario(scn, CFG, base)
    assert r.injected > 0 and r.detected == 0
    assert r.failures == [f"detected 0 of {r.injected}"]
    assert not r.passed
    # the same run judged on the right evidence passes
    assert r.details["lost_frames"] == r.injected
    lenient = run_scenario(replace(scn, require_all_detected=False), CFG, base)
    assert lenient.passed and lenient.detected == 0


def test_deterministic(base: object) -> None:
    a = run_scenario(short("skipped_counter"), CFG, base).as_dict()
    b = run_scenario(short("skipped_counter"), CFG, base).as_dict()
    for d in (a, b):
        for key in ("wall_s", "latency_p99_ms", "overruns"):
            d["details"].pop(key)
    assert a == b


@pytest.fixture(scope="module")
def outage_base() -> object:
    """The fault-free reference of the sensor-outage runs (17.5 s), made once for both tests.

    A baseline has no faults: it depends on the controller, plant, noise and seed, not on
    ``start``, ``settle`` or ``tail``, so its first 14.5 s are bit for bit the baseline a
    14.5 s run with ``start=11`` makes by itself.
    """
    cfg = SuiteConfig(start=12.0)
    return baseline(cfg, [BY_NAME["sensor_outage"]])


@pytest.mark.slow
def test_sensor_outage_resumes_where_the_robot_stopped(outage_base: object) -> None:
    """0.5 s without the sensor: with "hold" the path resumes; "catch_up" races after it."""
    from hilbridge.core.params import ControllerParams, TrajectorySpec

    # once converged (from 11 s): during the convergence from the start pose both race
    cfg = replace(CFG, start=11.0)
    # what is asserted here does not read the baseline (sensor_outage is not judged on the
    # RMS; only error_recovery_s, not checked here, does), so one serves both runs
    hold = run_scenario(BY_NAME["sensor_outage"], cfg, outage_base)
    assert hold.passed, hold.failures
    assert hold.safe_stops == 1 and hold.final_state == "TRACKING"
    catch_cfg = replace(
        cfg, controller=ControllerParams(trajectory=TrajectorySpec(on_stop="catch_up"))
    )
    catch = run_scenario(BY_NAME["sensor_outage"], catch_cfg, outage_base)
    assert hold.rms_after_recovery is not None and catch.rms_after_recovery is not None
    assert hold.rms_after_recovery < 0.3 * catch.rms_after_recovery, (hold, catch)


@pytest.mark.slow
def test_sensor_outage_error_is_back_within_two_seconds(outage_base: object) -> None:
    """Issue 15: 0.5 s without the sensor at 12 s (the controller converged), ``hold``: the
    true error is back under 2x the fault-free ``rms_ss`` within 2 s of the sensor's return
    (``hilbridge scenarios --only sensor_outage --start 12``; simulated clock). It took ~9 s
    before the start phase modelled the brake's timing and the drives' response."""
    cfg = SuiteConfig(start=12.0)
    scn = BY_NAME["sensor_outage"]
    result = run_scenario(scn, cfg, outage_base)
    assert result.passed, result.failures
    assert result.error_recovery_s is not None, result  # None: not back within the run
    assert result.error_recovery_s <= 2.0, result
