"""The safety monitor pinned frame by frame to its specification (issue 16).

tests/core/test_safety.py checks final states; these check *when* each transition happens
(the exact frame, the exact time) and the thresholds at their boundaries, so that a monitor
that is one frame early or late, or ignores a count, fails.
"""

from __future__ import annotations

import math

import pytest

from hilbridge.core.safety import (
    NON_SEVERE_TRANSPORT_FAULTS,
    Action,
    Backoff,
    ControllerState,
    Plausibility,
    SafetyMonitor,
    SafetyParams,
)

INIT, TRACKING, DEGRADED, SAFE_STOP = (
    ControllerState.INIT,
    ControllerState.TRACKING,
    ControllerState.DEGRADED,
    ControllerState.SAFE_STOP,
)
P = 0.01  # sensor period of the default parameters (s)


def _tracking(monitor: SafetyMonitor, n: int) -> None:
    """``n`` valid frames at k = 0 .. n-1: TRACKING with a streak of ``n``."""
    for k in range(n):
        monitor.on_position(k * P, True)
    assert monitor.state is TRACKING


def _fault(monitor: SafetyMonitor, now: float, kind: str) -> None:
    if kind == "bus_off":
        monitor.on_transport_fault(now, "bus_off")
    else:  # a full transmit queue: fault_burst of them within the window
        for i in range(monitor.params.fault_burst):
            monitor.on_transport_fault(now + i * 1e-4, "tx_full")


# -- 1. recovery after a transport fault counts only the frames *after* it ---------------


@pytest.mark.parametrize("kind", ["bus_off", "tx_full"])
@pytest.mark.parametrize("before", [5, 12])
def test_recovery_after_a_transport_fault_at_exactly_recover_frames_after_it(
    kind: str, before: int
) -> None:
    """SAFE_STOP after the fault until the recover_frames-th valid frame *after* it.

    ``before`` >= recover_frames valid frames came before the fault: a monitor that keeps
    counting them would leave SAFE_STOP on the very next frame.
    """
    p = SafetyParams()
    monitor = SafetyMonitor(p)
    _tracking(monitor, before)
    t_fault = (before - 1) * P + 0.5 * P
    _fault(monitor, t_fault, kind)
    assert monitor.state is SAFE_STOP and monitor.action is Action.STOP
    states = []
    for j in range(1, p.recover_frames + 3):
        states.append(monitor.on_position((before - 1 + j) * P, True))
    want = [SAFE_STOP] * (p.recover_frames - 1) + [TRACKING] * 3
    assert states == want
    back = monitor.transitions[-1]
    assert (back.from_state, back.to_state) == (SAFE_STOP, TRACKING)
    assert back.t == pytest.approx((before - 1 + p.recover_frames) * P)
    assert back.reason == f"recovered: {p.recover_frames} valid frames"
    stop = monitor.transitions[-2]
    assert (stop.from_state, stop.to_state) == (TRACKING, SAFE_STOP)
    assert stop.t == pytest.approx(t_fault + (0 if kind == "bus_off" else 4e-4))


def test_a_fault_during_recovery_restarts_the_count() -> None:
    p = SafetyParams(recover_frames=3)
    monitor = SafetyMonitor(p)
    _tracking(monitor, 4)
    monitor.on_transport_fault(0.035, "bus_off")
    monitor.on_position(0.04, True)
    monitor.on_position(0.05, True)
    monitor.on_transport_fault(0.055, "interface_down")  # already stopped: no transition
    assert [tr.to_state for tr in monitor.transitions] == [TRACKING, SAFE_STOP]
    got = [monitor.on_position(k * P, True) for k in range(6, 9)]
    assert got == [SAFE_STOP, SAFE_STOP, TRACKING]
    assert monitor.transport_faults == {"bus_off": 1, "interface_down": 1}


def test_fault_burst_needs_fault_burst_faults_within_the_window() -> None:
    p = SafetyParams(fault_burst=3, stale_periods=3)
    window = p.stale_periods * P
    monitor = SafetyMonitor(p)
    _tracking(monitor, 3)
    t0 = 0.025
    assert monitor.on_transport_fault(t0, "tx_full") is TRACKING
    assert monitor.on_transport_fault(t0 + 0.001, "send_failed") is TRACKING
    # the third just inside the window: a burst
    t3 = t0 + 0.999 * window
    assert monitor.on_transport_fault(t3, "error_passive") is SAFE_STOP
    tr = monitor.transitions[-1]
    assert tr.reason == f"transport: 3 faults in {window:g} s (error_passive)"
    assert tr.t == t3

    spread = SafetyMonitor(p)
    _tracking(spread, 3)
    spread.on_transport_fault(t0, "tx_full")
    spread.on_transport_fault(t0 + 0.001, "tx_full")
    # the third just outside the window of the first: not a burst
    assert spread.on_transport_fault(t0 + window + 1e-6, "tx_full") is TRACKING
    # the fourth: the last three (0.001 .. window + 2e-6 after t0) are within the window
    assert spread.on_transport_fault(t0 + window + 2e-6, "tx_full") is SAFE_STOP
    assert spread.transport_faults == {"tx_full": 4}


@pytest.mark.parametrize("reason", sorted(NON_SEVERE_TRANSPORT_FAULTS))
def test_each_non_severe_fault_is_only_counted(reason: str) -> None:
    monitor = SafetyMonitor()
    _tracking(monitor, 2)
    assert monitor.on_transport_fault(0.015, reason) is TRACKING
    assert monitor.transport_faults == {reason: 1}


def test_non_severe_set_is_exactly_the_documented_one() -> None:
    assert {
        "tx_full",
        "send_failed",
        "error_passive",
        "error_warning",
        "error_frame",
    } == NON_SEVERE_TRANSPORT_FAULTS


# -- INIT, staleness, degradation at their boundaries ------------------------------------


def test_init_needs_init_frames_consecutive_frames() -> None:
    monitor = SafetyMonitor(SafetyParams(init_frames=3))
    got = [monitor.on_position(k * P, True) for k in range(4)]
    assert got == [INIT, INIT, TRACKING, TRACKING]
    tr = monitor.transitions[0]
    assert (tr.t, tr.from_state, tr.to_state, tr.reason) == (2 * P, INIT, TRACKING, "sensor valid")
    # a gap restarts the INIT count too
    gap = SafetyMonitor(SafetyParams(init_frames=3))
    got = [gap.on_position(t, True) for t in (0.0, P, 3 * P, 4 * P, 5 * P)]
    assert got == [INIT, INIT, INIT, INIT, TRACKING]


def test_on_time_means_within_one_plus_jitter_periods() -> None:
    p = SafetyParams(init_frames=2, jitter_tolerance=0.5)
    ok = SafetyMonitor(p)
    ok.on_position(0.0, True)
    assert ok.on_position(1.5 * P, True) is TRACKING  # exactly 1.5 periods: on time
    late = SafetyMonitor(p)
    late.on_position(0.0, True)
    assert late.on_position(1.5 * P + 1e-6, True) is INIT  # a little later: streak restarts


def test_staleness_boundary_and_reasons() -> None:
    p = SafetyParams()
    monitor = SafetyMonitor(p)
    _tracking(monitor, 3)
    last = 2 * P
    # a frame is missing once it is jitter_tolerance (0.5) of a period late
    assert monitor.on_tick(last + 1.49 * P) is TRACKING and monitor.missed_periods == 0
    assert monitor.on_tick(last + 1.51 * P) is DEGRADED and monitor.missed_periods == 1
    tr = monitor.transitions[-1]
    assert tr.reason == "sensor late: 1 missing" and tr.t == last + 1.51 * P
    assert monitor.action is Action.COAST
    assert monitor.on_tick(last + 2.6 * P) is DEGRADED and monitor.missed_periods == 2
    assert monitor.action is Action.COAST  # coast_periods = 2: still coasting
    assert monitor.on_tick(last + 3 * P) is DEGRADED  # exactly stale_periods: not stale
    assert monitor.on_tick(last + 3.001 * P) is SAFE_STOP
    tr = monitor.transitions[-1]
    assert tr.reason == f"sensor stale: {3.001 * P * 1e3:.1f} ms"
    assert (tr.from_state, tr.to_state) == (DEGRADED, SAFE_STOP)


def test_missed_periods_count_and_coast_limit() -> None:
    p = SafetyParams(stale_periods=6, coast_periods=3, jitter_tolerance=0.25)
    monitor = SafetyMonitor(p)
    _tracking(monitor, 1)
    seen = []
    for age in (1.2, 1.3, 2.3, 3.3, 4.3, 5.3):
        monitor.on_tick(age * P)
        seen.append((monitor.missed_periods, monitor.action))
    assert seen == [
        (0, Action.TRACK),
        (1, Action.COAST),
        (2, Action.COAST),
        (3, Action.COAST),
        (4, Action.STOP),
        (5, Action.STOP),
    ]
    assert monitor.state is DEGRADED
    # a frame resets the count and tracks again
    assert monitor.on_position(5.4 * P, True) is TRACKING and monitor.missed_periods == 0
    assert monitor.last_valid == 5.4 * P


def test_rejected_frame_in_init_and_safe_stop_changes_no_state() -> None:
    monitor = SafetyMonitor()
    assert monitor.on_position(0.0, False) is INIT
    assert monitor.frames_rejected == 1 and monitor.frames_ok == 0
    assert monitor.last_valid is None and monitor.transitions == []
    _tracking(monitor, 2)
    monitor.on_transport_fault(0.015, "bus_off")
    assert monitor.on_position(0.02, False) is SAFE_STOP
    assert [tr.to_state for tr in monitor.transitions] == [TRACKING, SAFE_STOP]


def test_degraded_recovers_on_the_first_valid_frame() -> None:
    monitor = SafetyMonitor()
    _tracking(monitor, 3)
    assert monitor.on_position(3 * P, False) is DEGRADED
    assert monitor.transitions[-1].reason == "position rejected"
    assert monitor.on_position(4 * P, True) is TRACKING
    assert monitor.transitions[-1].reason == "position recovered"
    assert monitor.transitions[-1].t == 4 * P


def test_implausible_stops_counts_and_restarts_the_count() -> None:
    monitor = SafetyMonitor(SafetyParams(recover_frames=2))
    _tracking(monitor, 3)
    assert monitor.on_implausible(3 * P, "jump") is SAFE_STOP
    assert monitor.transitions[-1].reason == "implausible position: jump"
    assert monitor.on_implausible(4 * P, "jump") is SAFE_STOP  # no second transition
    assert len(monitor.transitions) == 2
    assert monitor.implausible == {"jump": 2} and monitor.frames_rejected == 2
    assert monitor.frames_ok == 3
    got = [monitor.on_position(k * P, True) for k in (5, 6)]
    assert got == [SAFE_STOP, TRACKING]


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "0.1", None])
def test_non_finite_time_stops_once_and_is_ignored(bad: object) -> None:
    monitor = SafetyMonitor()
    _tracking(monitor, 3)
    assert monitor.on_position(bad, True) is SAFE_STOP  # type: ignore[arg-type]
    tr = monitor.transitions[-1]
    assert math.isnan(tr.t) and tr.reason == f"non-finite time {bad!r}"
    assert monitor.frames_ok == 3  # the frame was not counted
    for call in (monitor.on_tick, lambda t: monitor.on_implausible(t, "jump")):
        assert call(bad) is SAFE_STOP  # type: ignore[operator]
    assert monitor.on_transport_fault(bad, "tx_full") is SAFE_STOP  # type: ignore[arg-type]
    assert len(monitor.transitions) == 2
    assert monitor.implausible == {} and monitor.transport_faults == {"tx_full": 1}
    # a non-finite time also restarts the recovery count
    got = [monitor.on_position(k * P, True) for k in range(3, 9)]
    assert got.index(TRACKING) == monitor.params.recover_frames - 1


def test_init_is_never_stale_and_integer_time_is_fine() -> None:
    monitor = SafetyMonitor()
    assert monitor.on_tick(100) is INIT and monitor.missed_periods == 0
    assert monitor.on_position(1, True) is TRACKING  # an int clock reading is finite


def test_transitions_keep_the_newest() -> None:
    monitor = SafetyMonitor(SafetyParams(max_transitions=3))
    for k in range(6):
        monitor.on_position(k * P, k % 2 == 0)
    # INIT->T at 0, T->D at 1, D->T at 2, T->D at 3, D->T at 4, T->D at 5
    assert [tr.t for tr in monitor.transitions] == [3 * P, 4 * P, 5 * P]
    assert monitor.transitions_dropped == 3


def test_default_parameters_are_the_documented_ones() -> None:
    p = SafetyParams()
    assert (SafetyMonitor().sensor_period, p.stale_periods, p.coast_periods, p.recover_frames) == (
        0.01,
        3,
        2,
        5,
    )
    assert (p.init_frames, p.jitter_tolerance, p.fault_burst) == (1, 0.5, 5)
    assert (p.max_speed, p.jump_margin, p.frozen_frames, p.moving_speed) == (4.0, 0.15, 20, 0.1)
    assert p.max_transitions == 10_000
    assert SafetyMonitor().params == p and Plausibility().params == p


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("stale_periods", True, "must be an integer >= 1, got True"),
        ("stale_periods", 1_000_000_001, "must be <= 1000000000, got 1000000001"),
        ("coast_periods", 4, "must be <= stale_periods (3), got 4"),
        ("jitter_tolerance", 1.0, "must be < 1 period, got 1.0"),
        ("frozen_frames", 1, "must be 0 (off) or >= 2, got 1"),
    ],
)
def test_parameter_messages(field: str, value: object, message: str) -> None:
    with pytest.raises(ValueError) as err:
        SafetyParams(**{field: value})  # type: ignore[arg-type]
    assert str(err.value) == f"safety.{field}: {message}"


def test_parameter_boundaries_are_accepted() -> None:
    SafetyParams(stale_periods=1, coast_periods=0, recover_frames=1, init_frames=1)
    SafetyParams(stale_periods=1_000_000_000, coast_periods=1_000_000_000)
    SafetyParams(jitter_tolerance=0.0, jump_margin=0.0, frozen_frames=0)
    SafetyParams(frozen_frames=2, fault_burst=1, max_transitions=1)


# -- 5. the jump check widens with the lost frames ---------------------------------------


@pytest.mark.parametrize("lost", [0, 1, 2, 5])
def test_jump_reach_is_max_speed_times_one_plus_lost_periods(lost: int) -> None:
    """Reach = max_speed (1 + lost) period + margin, exactly (no margin here hides it)."""
    p = SafetyParams(max_speed=4.0, jump_margin=0.0)
    reach = 4.0 * (1 + lost) * P
    inside, beyond = reach * (1 - 1e-9), reach * (1 + 1e-9)
    check = Plausibility(p)
    assert check.check(0.0, 0.0) is None
    assert check.check(inside, 0.0, lost=lost, v_cmd=1.0) is None
    check = Plausibility(p)
    check.check(0.0, 0.0)
    assert check.check(0.0, -beyond, lost=lost, v_cmd=1.0) == "jump"


def test_jump_margin_and_negative_lost() -> None:
    p = SafetyParams(max_speed=4.0, jump_margin=0.15)
    check = Plausibility(p)
    check.check(1.0, 1.0)
    # 0.3 m after 3 lost frames: 4 * 4 * 0.01 + 0.15 = 0.31 reach
    assert check.check(1.3, 1.0, lost=3) is None
    # the same step with no loss is a jump (reach 0.19)
    fresh = Plausibility(p)
    fresh.check(1.0, 1.0)
    assert fresh.check(1.3, 1.0, lost=0) == "jump"
    # a negative lost count (corrupt) is taken as 0
    neg = Plausibility(p)
    neg.check(1.0, 1.0)
    assert neg.check(1.0, 1.0 + 0.19 * 1.001, lost=-3) == "jump"
    neg2 = Plausibility(p)
    neg2.check(1.0, 1.0)
    assert neg2.check(1.0, 1.0 + 0.19 * 0.999, lost=-3) is None


def test_jump_is_measured_as_a_distance() -> None:
    p = SafetyParams(max_speed=4.0, jump_margin=0.0)  # reach 0.04 m
    check = Plausibility(p)
    check.check(0.0, 0.0)
    # 0.03 m on each axis: 0.0424 m apart, a jump, though each axis is within reach
    assert check.check(0.03, 0.03) == "jump"
    check.check(0.0, 0.0)  # relocated back (a jump too); now from the origin
    assert check.check(0.0, 0.0399) is None


def test_frozen_needs_frozen_frames_identical_while_moving() -> None:
    p = SafetyParams(frozen_frames=3, moving_speed=0.5)
    check = Plausibility(p)
    assert check.check(1.0, 1.0, v_cmd=0.5) is None  # the first: no reference
    assert check.check(1.0, 1.0, v_cmd=-0.5) is None  # 2 identical (moving backwards too)
    assert check.check(1.0, 1.0, v_cmd=0.5) == "frozen"  # 3 identical
    slow = Plausibility(p)
    for _ in range(5):
        assert slow.check(1.0, 1.0, v_cmd=0.4999) is None  # below moving_speed: fine
    nan_cmd = Plausibility(p)
    for _ in range(5):
        assert nan_cmd.check(1.0, 1.0, v_cmd=math.nan) is None
    off = Plausibility(SafetyParams(frozen_frames=0))
    for _ in range(50):
        assert off.check(1.0, 1.0, v_cmd=2.0) is None


def test_frozen_count_restarts_on_a_change_and_after_a_jump() -> None:
    p = SafetyParams(frozen_frames=3)
    check = Plausibility(p)
    check.check(1.0, 1.0, v_cmd=1.0)
    check.check(1.0, 1.0, v_cmd=1.0)
    assert check.check(1.001, 1.0, v_cmd=1.0) is None  # moved: count restarts
    assert check.check(1.001, 1.0, v_cmd=1.0) is None
    assert check.check(1.001, 1.0, v_cmd=1.0) == "frozen"
    # latched until the value changes; then the count starts from zero
    assert check.check(1.001, 1.0, v_cmd=1.0) == "frozen"
    assert check.check(1.002, 1.0, v_cmd=1.0) is None
    assert check.check(1.002, 1.0, v_cmd=1.0) is None
    assert check.check(1.002, 1.0, v_cmd=1.0) == "frozen"
    jumpy = Plausibility(p)
    jumpy.check(0.0, 0.0, v_cmd=1.0)
    jumpy.check(0.0, 0.0, v_cmd=1.0)
    assert jumpy.check(5.0, 0.0, v_cmd=1.0) == "jump"
    assert jumpy.check(5.0, 0.0, v_cmd=1.0) is None  # the count restarted at the jump
    assert jumpy.check(5.0, 0.0, v_cmd=1.0) == "frozen"


def test_non_finite_positions_keep_the_reference() -> None:
    check = Plausibility(SafetyParams(jump_margin=0.0))
    check.check(0.0, 0.0)
    assert check.check(0.0, math.inf) == "non_finite"
    assert check.check(math.nan, 0.0) == "non_finite"
    # the reference is still the origin: 0.039 m from it is fine
    assert check.check(0.039, 0.0) is None


# -- backoff -----------------------------------------------------------------------------


def test_backoff_defaults_and_exact_delays() -> None:
    b = Backoff()
    assert (b.initial, b.factor, b.maximum) == (0.05, 2.0, 2.0)
    assert [b.delay(n) for n in (-1, 0, 1, 2, 5, 6, 7)] == [0.05, 0.05, 0.1, 0.2, 1.6, 2.0, 2.0]
    b3 = Backoff(initial=0.1, factor=3.0, maximum=1.0)
    assert [b3.delay(n) for n in range(4)] == pytest.approx([0.1, 0.3, 0.9, 1.0])
    assert b3.delay(3) == 1.0 and b3.delay(10**12) == 1.0
    assert isinstance(Backoff(initial=1, factor=1, maximum=1).delay(3), float)
    Backoff(initial=0.5, factor=1.0, maximum=0.5)  # boundaries accepted
    for name in ("initial", "factor", "maximum"):
        with pytest.raises(ValueError, match=rf"^backoff\.{name}:"):
            Backoff(**{name: 0.0})
    with pytest.raises(ValueError, match=r"^backoff\.factor: must be >= 1, got 0\.5$"):
        Backoff(factor=0.5)
    with pytest.raises(
        ValueError, match=r"^backoff\.maximum: must be >= initial \(1\.0\), got 0\.5$"
    ):
        Backoff(initial=1.0, maximum=0.5)


# -- found by mutation testing: each count restarts where the table says ---------------


def _safe_stop_after(monitor: SafetyMonitor, n: int) -> None:
    """``n`` valid frames (k = 0 .. n-1), then bus-off half a period later: SAFE_STOP."""
    _tracking(monitor, n)
    monitor.on_transport_fault((n - 0.5) * P, "bus_off")
    assert monitor.state is SAFE_STOP
    assert monitor.transitions[-1].reason == "transport: bus_off"


def test_a_rejected_frame_between_on_time_frames_restarts_the_recovery_count() -> None:
    monitor = SafetyMonitor(SafetyParams(recover_frames=3))
    _safe_stop_after(monitor, 3)
    assert monitor.on_position(3 * P, True) is SAFE_STOP  # streak 1
    assert monitor.on_position(4 * P, True) is SAFE_STOP  # streak 2
    monitor.on_position(4.5 * P, False)  # a corrupt frame in between: streak 0
    got = [monitor.on_position(k * P, True) for k in (5, 6, 7)]  # on time w.r.t. 4 P
    assert got == [SAFE_STOP, SAFE_STOP, TRACKING]


def test_an_implausible_frame_between_on_time_frames_restarts_the_count() -> None:
    monitor = SafetyMonitor(SafetyParams(recover_frames=2))
    _tracking(monitor, 3)
    assert monitor.on_implausible(2.5 * P, "jump") is SAFE_STOP
    tr = monitor.transitions[-1]
    assert (tr.t, tr.reason) == (2.5 * P, "implausible position: jump")
    assert monitor.on_position(3 * P, True) is SAFE_STOP  # on time, but the count restarted
    assert monitor.on_position(4 * P, True) is TRACKING


def test_fault_burst_window_is_inclusive() -> None:
    """Exactly representable times: the last of the burst exactly ``window`` after the first."""
    p = SafetyParams(stale_periods=2, coast_periods=2, fault_burst=3)
    monitor = SafetyMonitor(p, 0.25)
    monitor.on_position(0.0, True)
    monitor.on_position(0.25, True)
    for t in (1.0, 1.25):
        monitor.on_transport_fault(t, "tx_full")
    assert monitor.on_transport_fault(1.5, "tx_full") is SAFE_STOP  # 1.5 - 1.0 == 0.5 s


def test_jump_reach_is_inclusive() -> None:
    p = SafetyParams(max_speed=4.0, jump_margin=0.0)  # reach exactly 1 m
    check = Plausibility(p, 0.25)
    check.check(0.0, 0.0)
    assert check.check(1.0, 0.0) is None
    assert check.check(2.0 + 1e-9, 0.0) == "jump"


def test_reset_forgets_the_frozen_count_and_the_latch() -> None:
    check = Plausibility(SafetyParams(frozen_frames=3))
    for _ in range(3):
        check.check(1.0, 1.0, v_cmd=1.0)
    assert check.check(1.0, 1.0, v_cmd=1.0) == "frozen"  # latched
    check.reset()
    assert check.check(1.0, 1.0, v_cmd=1.0) is None  # no reference
    assert check.check(1.0, 1.0, v_cmd=1.0) is None  # 2 identical
    assert check.check(1.0, 1.0, v_cmd=1.0) == "frozen"  # 3 identical


def test_a_position_without_a_commanded_speed_is_standing_still() -> None:
    check = Plausibility(SafetyParams(frozen_frames=3))
    assert all(check.check(1.0, 1.0) is None for _ in range(10))


def test_ready_drives_reported_again_are_no_fault() -> None:
    monitor = SafetyMonitor()
    monitor.require_drives()
    monitor.on_drives(0.0, True)
    monitor.on_position(0.0, True)
    assert monitor.on_drives(0.005, True) is TRACKING
    monitor.on_position(P, False)
    assert monitor.on_drives(0.015, True) is DEGRADED
    assert monitor.drive_faults == {}


def test_drive_fault_counts_recoveries_and_restarts_the_count() -> None:
    p = SafetyParams(drive_recovery_interval=0.001, recover_frames=3)
    monitor = SafetyMonitor(p)
    monitor.require_drives()
    monitor.on_drives(0.0, True)
    _tracking(monitor, 6)
    monitor.on_drive_fault(5.5 * P, "FL traction (node 1): emcy: EMCY 0x2310")
    monitor.on_drive_fault(5.6 * P, "FR traction (node 3): emcy: EMCY 0x2310")
    assert monitor.drive_faults == {"emcy": 2}
    assert not monitor.request_recovery(5.6 * P + 0.0005)
    assert not monitor.request_recovery(5.6 * P + 0.0009)
    assert monitor.recoveries_refused == 2
    assert monitor.request_recovery(5.6 * P + 0.001)
    assert monitor.drive_latched is False and monitor.recoveries == 1
    monitor.on_drives(5.8 * P, True)
    # three valid frames after the fault, on time from the last one before it
    got = [monitor.on_position(k * P, True) for k in (6, 7, 8)]
    assert got == [SAFE_STOP, SAFE_STOP, TRACKING]
    monitor.on_drive_fault(8.5 * P, "x: fault_bit: y")
    assert monitor.request_recovery(8.5 * P + 0.001) and monitor.recoveries == 2


def test_a_fresh_monitor_reports_no_latch_and_readiness_without_a_backend() -> None:
    monitor = SafetyMonitor()
    assert monitor.drive_latched is False
    _tracking(monitor, 2)
    # no backend required: the drives count as ready, so "not ready" is a fault too
    assert monitor.on_drives(0.015, False) is SAFE_STOP
    assert monitor.transitions[-1].reason == "drive: drives not ready"


def test_stale_boundary_exact_and_the_reported_age() -> None:
    p = SafetyParams(stale_periods=2, coast_periods=2)
    monitor = SafetyMonitor(p, 0.25)
    monitor.on_position(0.0, True)
    limit = 2 * 0.25 * (1.0 + 1e-9)
    assert monitor.on_tick(limit) is DEGRADED  # exactly at the limit: not yet stale
    assert monitor.on_tick(0.75) is SAFE_STOP
    assert monitor.transitions[-1].reason == "sensor stale: 750.0 ms"


def test_frozen_frames_message_names_the_field() -> None:
    with pytest.raises(ValueError, match=r"^safety\.frozen_frames: must be an integer >= 0"):
        SafetyParams(frozen_frames=-1)


def test_drive_recovery_policy_values() -> None:
    assert SafetyParams(drive_recovery="auto").drive_recovery == "auto"
    assert SafetyParams(drive_recovery="manual").drive_recovery == "manual"
    with pytest.raises(ValueError) as err:
        SafetyParams(drive_recovery="sometimes")
    assert str(err.value) == "safety.drive_recovery: must be manual or auto, got 'sometimes'"
