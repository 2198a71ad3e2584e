"""Drive events in the safety table: each transition at the exact event, latched faults,
explicit rate-limited recovery."""

from __future__ import annotations

import math

import pytest

from hilbridge.core.params import ParameterError
from hilbridge.core.safety import Action, ControllerState, SafetyMonitor, SafetyParams

S = ControllerState
P = 0.01


def _tracking(**kw: object) -> SafetyMonitor:
    m = SafetyMonitor(SafetyParams(**kw), P)  # type: ignore[arg-type]
    m.require_drives()
    m.on_drives(0.0, True)
    m.on_position(0.0, True)
    assert m.state is S.TRACKING
    return m


def test_init_waits_for_the_drives() -> None:
    m = SafetyMonitor(SafetyParams(), P)
    m.require_drives()
    for k in range(5):
        assert m.on_position(k * P, True) is S.INIT  # valid positions, drives not ready
    assert m.action is Action.STOP
    m.on_drives(0.05, True)
    assert m.state is S.INIT  # readiness alone does not track: the next position does
    assert m.on_position(0.05, True) is S.TRACKING
    assert m.transitions[-1].reason == "sensor valid"


def test_without_drives_nothing_changes() -> None:
    m = SafetyMonitor(SafetyParams(), P)
    assert m.on_position(0.0, True) is S.TRACKING  # as before: no drive backend, no gate


@pytest.mark.parametrize("state_before", ["tracking", "degraded"])
def test_drive_fault_stops_at_once(state_before: str) -> None:
    m = _tracking()
    if state_before == "degraded":
        m.on_position(P, False)
        assert m.state is S.DEGRADED
    m.on_drive_fault(0.02, "FR traction (node 3): emcy: EMCY 0x2310")
    assert m.state is S.SAFE_STOP and m.action is Action.STOP
    tr = m.transitions[-1]
    assert tr.t == 0.02 and tr.reason == "drive: FR traction (node 3): emcy: EMCY 0x2310"
    assert m.drive_faults["emcy"] == 1 and m.drive_latched


def test_drives_no_longer_ready_is_a_fault() -> None:
    m = _tracking()
    m.on_position(P, True)
    m.on_drives(0.015, False)
    assert m.state is S.SAFE_STOP and m.transitions[-1].t == 0.015
    assert m.transitions[-1].reason == "drive: drives not ready"


def test_latched_until_an_explicit_rate_limited_recovery() -> None:
    m = _tracking(drive_recovery_interval=1.0, recover_frames=3)
    m.on_drive_fault(0.1, "x: heartbeat: none for 160 ms")
    t = 0.1
    for _ in range(200):  # 2 s of valid positions: a latched fault is not left by them
        t += P
        m.on_position(t, True)
    assert m.state is S.SAFE_STOP
    m2 = _tracking(drive_recovery_interval=1.0, recover_frames=3)
    m2.on_drive_fault(0.1, "x: emcy: y")
    assert not m2.request_recovery(1.0999)  # before the interval: refused, counted
    assert m2.recoveries_refused == 1 and m2.drive_latched
    assert m2.request_recovery(1.1)  # exactly the interval after the fault
    assert m2.recoveries == 1 and not m2.drive_latched
    # drives must be ready again, then recover_frames valid positions
    for k in range(5):
        assert m2.on_position(1.1 + k * P, True) is S.SAFE_STOP
    m2.on_drives(1.2, True)
    assert m2.on_position(1.21, True) is S.SAFE_STOP  # streak 1
    assert m2.on_position(1.22, True) is S.SAFE_STOP  # streak 2
    assert m2.on_position(1.23, True) is S.TRACKING  # streak 3 = recover_frames
    # a second fault soon after: the next recovery waits an interval from the last one
    m2.on_drive_fault(1.5, "x: fault_bit: y")
    assert not m2.request_recovery(2.4) and m2.request_recovery(2.5)


def test_nothing_to_recover_is_refused() -> None:
    m = _tracking()
    assert not m.request_recovery(100.0) and m.recoveries_refused == 1


def test_non_finite_time_stops() -> None:
    m = _tracking()
    m.on_drive_fault(math.nan, "x: emcy: y")
    assert m.state is S.SAFE_STOP


def test_params() -> None:
    with pytest.raises(ParameterError, match="safety.drive_recovery"):
        SafetyParams(drive_recovery="sometimes")
    with pytest.raises(ParameterError, match="safety.drive_recovery_interval"):
        SafetyParams(drive_recovery_interval=0)
