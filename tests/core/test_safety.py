"""Safety state machine: table-driven transitions, actions, parameters, plausibility, backoff."""

from __future__ import annotations

import math

import pytest

from hilbridge.core.params import ParameterError
from hilbridge.core.safety import (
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


def frames(k0: int, k1: int, ok: bool = True) -> list[tuple]:
    """Position frames at sensor periods k0..k1-1."""
    return [("pos", k * P, ok) for k in range(k0, k1)]


def apply(monitor: SafetyMonitor, event: tuple) -> ControllerState:
    kind = event[0]
    if kind == "pos":
        return monitor.on_position(event[1], event[2])
    if kind == "tick":
        return monitor.on_tick(event[1])
    if kind == "fault":
        return monitor.on_transport_fault(event[1], event[2])
    if kind == "implausible":
        return monitor.on_implausible(event[1], event[2])
    raise AssertionError(kind)


# (name, events, expected final state, expected action, expected transition (from, to) list)
CASES = [
    ("start", [], INIT, Action.STOP, []),
    ("first valid frame tracks", frames(0, 1), TRACKING, Action.TRACK, [(INIT, TRACKING)]),
    ("rejected frames keep INIT", frames(0, 5, ok=False), INIT, Action.STOP, []),
    ("INIT never goes stale", [("tick", 1.0)], INIT, Action.STOP, []),
    (
        "frame on time stays TRACKING",
        [*frames(0, 3), ("tick", 2 * P + 1.4 * P)],
        TRACKING,
        Action.TRACK,
        [(INIT, TRACKING)],
    ),
    (
        "late frame degrades and coasts",
        [*frames(0, 3), ("tick", 2 * P + 1.6 * P)],
        DEGRADED,
        Action.COAST,
        [(INIT, TRACKING), (TRACKING, DEGRADED)],
    ),
    (
        "rejected frame degrades",
        [*frames(0, 3), ("pos", 3 * P, False)],
        DEGRADED,
        Action.COAST,
        [(INIT, TRACKING), (TRACKING, DEGRADED)],
    ),
    (
        "valid frame after degradation tracks again",
        [*frames(0, 3), ("pos", 3 * P, False), ("pos", 4 * P, True)],
        TRACKING,
        Action.TRACK,
        [(INIT, TRACKING), (TRACKING, DEGRADED), (DEGRADED, TRACKING)],
    ),
    (
        "stale sensor stops after stale_periods",
        [*frames(0, 3), ("tick", 2 * P + 3.01 * P)],
        SAFE_STOP,
        Action.STOP,
        [(INIT, TRACKING), (TRACKING, SAFE_STOP)],
    ),
    (
        "degraded then stale",
        [*frames(0, 3), ("tick", 3.6 * P), ("tick", 4.6 * P), ("tick", 5.1 * P)],
        SAFE_STOP,
        Action.STOP,
        [(INIT, TRACKING), (TRACKING, DEGRADED), (DEGRADED, SAFE_STOP)],
    ),
    (
        "exactly stale_periods late is not yet stale",
        [*frames(0, 3), ("tick", 2 * P + 3 * P)],
        DEGRADED,
        Action.COAST,
        [(INIT, TRACKING), (TRACKING, DEGRADED)],
    ),
    (
        "recovery needs recover_frames consecutive frames",
        [*frames(0, 3), ("tick", 0.1), *frames(20, 24)],
        SAFE_STOP,
        Action.STOP,
        [(INIT, TRACKING), (TRACKING, SAFE_STOP)],
    ),
    (
        "recovery after recover_frames",
        [*frames(0, 3), ("tick", 0.1), *frames(20, 25)],
        TRACKING,
        Action.TRACK,
        [(INIT, TRACKING), (TRACKING, SAFE_STOP), (SAFE_STOP, TRACKING)],
    ),
    (
        "a rejected frame restarts the recovery count",
        [*frames(0, 3), ("tick", 0.1), *frames(20, 24), ("pos", 0.24, False), *frames(25, 29)],
        SAFE_STOP,
        Action.STOP,
        [(INIT, TRACKING), (TRACKING, SAFE_STOP)],
    ),
    (
        "a gap restarts the recovery count",
        [*frames(0, 3), ("tick", 0.1), *frames(20, 23), *frames(25, 29)],
        SAFE_STOP,
        Action.STOP,
        [(INIT, TRACKING), (TRACKING, SAFE_STOP)],
    ),
    (
        "bus-off stops at once",
        [*frames(0, 3), ("fault", 0.025, "bus_off")],
        SAFE_STOP,
        Action.STOP,
        [(INIT, TRACKING), (TRACKING, SAFE_STOP)],
    ),
    (
        "an unknown transport fault stops",
        [*frames(0, 3), ("fault", 0.025, "something new")],
        SAFE_STOP,
        Action.STOP,
        [(INIT, TRACKING), (TRACKING, SAFE_STOP)],
    ),
    (
        "a single TX-full is only counted",
        [*frames(0, 3), ("fault", 0.025, "tx_full")],
        TRACKING,
        Action.TRACK,
        [(INIT, TRACKING)],
    ),
    (
        "a burst of send failures stops",
        [*frames(0, 3), *[("fault", 0.025 + i * 1e-3, "send_failed") for i in range(5)]],
        SAFE_STOP,
        Action.STOP,
        [(INIT, TRACKING), (TRACKING, SAFE_STOP)],
    ),
    (
        "spread-out send failures are only counted",
        [*[e for k in range(10) for e in (("pos", k * P, True), ("fault", k * P, "tx_full"))]],
        TRACKING,
        Action.TRACK,
        [(INIT, TRACKING)],
    ),
    (
        "implausible position stops",
        [*frames(0, 3), ("implausible", 0.03, "jump")],
        SAFE_STOP,
        Action.STOP,
        [(INIT, TRACKING), (TRACKING, SAFE_STOP)],
    ),
    (
        "recovery after a transport fault",
        [*frames(0, 3), ("fault", 0.025, "bus_off"), *frames(3, 8)],
        TRACKING,
        Action.TRACK,
        [(INIT, TRACKING), (TRACKING, SAFE_STOP), (SAFE_STOP, TRACKING)],
    ),
    (
        "non-finite time stops",
        [*frames(0, 3), ("tick", math.nan)],
        SAFE_STOP,
        Action.STOP,
        [(INIT, TRACKING), (TRACKING, SAFE_STOP)],
    ),
    (
        "a clock stepping back is not stale",
        [*frames(0, 3), ("tick", -5.0)],
        TRACKING,
        Action.TRACK,
        [(INIT, TRACKING)],
    ),
]


@pytest.mark.parametrize(
    ("events", "state", "action", "transitions"),
    [c[1:] for c in CASES],
    ids=[c[0] for c in CASES],
)
def test_transition_table(
    events: list[tuple], state: ControllerState, action: Action, transitions: list[tuple]
) -> None:
    monitor = SafetyMonitor(SafetyParams())
    for event in events:
        assert apply(monitor, event) is monitor.state
    assert monitor.state is state
    assert monitor.action is action
    assert [(tr.from_state, tr.to_state) for tr in monitor.transitions] == transitions


def test_degraded_coasts_then_stops_before_safe_stop() -> None:
    monitor = SafetyMonitor(SafetyParams(stale_periods=4, coast_periods=1))
    for event in frames(0, 3):
        apply(monitor, event)
    seen = []
    for age in (1.6, 2.6, 3.6, 4.1):
        monitor.on_tick(2 * P + age * P)
        seen.append((monitor.state, monitor.action, monitor.missed_periods))
    assert seen == [
        (DEGRADED, Action.COAST, 1),
        (DEGRADED, Action.STOP, 2),
        (DEGRADED, Action.STOP, 3),
        (SAFE_STOP, Action.STOP, 3),
    ]


def test_sensor_loss_stops_within_three_periods() -> None:
    """Brief: zero-speed commands within 3 sensor periods of the last frame."""
    monitor = SafetyMonitor(SafetyParams())
    for event in frames(0, 10):
        apply(monitor, event)
    last = 9 * P
    tick = 0.001  # a fast timer: the first tick that sees the loss
    n = 0
    while monitor.action is not Action.STOP:
        n += 1
        monitor.on_tick(last + n * tick)
    assert n * tick <= 3 * P + tick + 1e-12
    assert monitor.state is SAFE_STOP


def test_transitions_are_bounded_and_reasons_named() -> None:
    monitor = SafetyMonitor(SafetyParams(max_transitions=10))
    for k in range(100):
        monitor.on_position(k * P, k % 2 == 0)
    assert len(monitor.transitions) == 10
    assert monitor.transitions_dropped == 100 - 10  # INIT->TRACKING, then one per frame
    assert {tr.reason for tr in monitor.transitions} == {"position rejected", "position recovered"}
    assert monitor.frames_ok == 50 and monitor.frames_rejected == 50


def test_counters() -> None:
    monitor = SafetyMonitor()
    monitor.on_transport_fault(0.0, "tx_full")
    monitor.on_transport_fault(1.0, "tx_full")
    monitor.on_implausible(1.0, "frozen")
    assert monitor.transport_faults == {"tx_full": 2}
    assert monitor.implausible == {"frozen": 1}


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("stale_periods", 0),
        ("stale_periods", 2.5),
        ("coast_periods", -1),
        ("coast_periods", 4),  # > stale_periods (3)
        ("recover_frames", 0),
        ("init_frames", 0),
        ("jitter_tolerance", 1.0),
        ("jitter_tolerance", -0.1),
        ("fault_burst", 0),
        ("max_speed", 0.0),
        ("jump_margin", math.nan),
        ("frozen_frames", 1),
        ("moving_speed", -1.0),
        ("max_transitions", 0),
    ],
)
def test_params_validated(field: str, value: object) -> None:
    with pytest.raises(ParameterError) as err:
        SafetyParams(**{field: value})  # type: ignore[arg-type]
    assert str(err.value).startswith(f"safety.{field}:")


@pytest.mark.parametrize("period", [0.0, math.inf, -0.01])
def test_sensor_period_validated(period: float) -> None:
    with pytest.raises(ParameterError, match=r"^safety\.sensor_period:"):
        SafetyMonitor(SafetyParams(), period)
    with pytest.raises(ParameterError, match=r"^safety\.sensor_period:"):
        Plausibility(SafetyParams(), period)


def test_plausibility_jump_and_reacquire() -> None:
    check = Plausibility(SafetyParams())
    assert check.check(0.0, 0.0) is None
    assert check.check(0.02, 0.0, v_cmd=2.0) is None
    assert check.check(0.52, 0.0, v_cmd=2.0) == "jump"
    # later frames are compared with the jumped one: a relocalised sensor is re-acquired
    assert check.check(0.54, 0.0, v_cmd=2.0) is None
    # a frame that follows lost ones may move further
    assert check.check(0.54 + 0.1, 0.0, lost=3, v_cmd=2.0) is None
    assert check.check(math.nan, 0.0) == "non_finite"


def test_plausibility_frozen_only_while_moving() -> None:
    params = SafetyParams(frozen_frames=5)
    check = Plausibility(params)
    # robot commanded to stand still: identical positions are fine
    assert all(check.check(1.0, 2.0, v_cmd=0.0) is None for _ in range(20))
    results = [check.check(1.0, 2.0, v_cmd=1.0) for _ in range(6)]
    # five identical positions in a row (the stationary one before and four while moving)
    assert results == [None, None, None, "frozen", "frozen", "frozen"]
    # latched: still frozen when the robot has been stopped, until the value changes
    assert check.check(1.0, 2.0, v_cmd=0.0) == "frozen"
    assert check.check(1.01, 2.0, v_cmd=0.0) is None  # moving again
    assert check.check(1.01, 2.0, v_cmd=0.0) is None
    check.reset()
    assert check.check(50.0, 50.0) is None  # no reference after reset


def test_backoff() -> None:
    b = Backoff(initial=0.05, factor=2.0, maximum=1.0)
    delays = [b.delay(n) for n in range(8)]
    assert delays == [0.05, 0.1, 0.2, 0.4, 0.8, 1.0, 1.0, 1.0]
    assert b.delay(10**9) == 1.0
    assert Backoff(factor=1.0).delay(5) == 0.05
    with pytest.raises(ParameterError, match=r"^backoff\.maximum:"):
        Backoff(initial=1.0, maximum=0.5)
    with pytest.raises(ParameterError, match=r"^backoff\.factor:"):
        Backoff(factor=0.5)
