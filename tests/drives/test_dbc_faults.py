"""The ``dbc`` protocol's feedback closes the safety loop (issue 12 item 4).

A ``DriveStatus`` with ``Fault`` set, one with ``Watchdog`` set while the controller drives
the wheels (once the wheel has acknowledged its commands), or a wheel's status missing for
``status_timeout`` put the controller into SAFE_STOP, latched until an explicit,
rate-limited recovery, with the reason named. The start-up rule (drives/dbc.py): a robot
whose watchdogs tripped before this controller started does not stop it.
"""

from __future__ import annotations

from collections.abc import Callable

import can
import pytest

from hilbridge.codec import (
    Codec,
    ControllerStatusFrame,
    DriveStatusFrame,
    DriveUnit,
    PositionFrame,
    WheelCommandFrame,
)
from hilbridge.core.safety import ControllerState, SafetyParams
from hilbridge.drives.config import DrivesConfig
from hilbridge.drives.dbc import DbcDrives
from hilbridge.faults import FaultRule, FaultyBus
from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.robot import RobotNode
from hilbridge.sdnotify import SystemdNotifier

P = 0.01
FR = DriveUnit.FR


def _status(unit: DriveUnit, *, watchdog: bool = False, fault: bool = False) -> DriveStatusFrame:
    # our units set Fault together with Watchdog for a watchdog trip (core/drive.py)
    return DriveStatusFrame(unit, 0.5, 0.0, not (watchdog or fault), watchdog, False, fault)


def _all(drives: DbcDrives, now: float, **bits: bool) -> None:
    for u in DriveUnit:
        drives.observe(_status(u, **bits), now)


WHEELS = [(0.5, 0.0)] * 4


# -- the backend alone ------------------------------------------------------------------
def test_watchdog_set_before_the_first_commands_does_not_count() -> None:
    drives = DbcDrives(DrivesConfig(), lambda msg: None)
    _all(drives, 0.0, watchdog=True, fault=True)  # tripped before we started
    drives.command(0.0, WHEELS)  # tracking
    _all(drives, 0.0, watchdog=True, fault=True)  # sent before our commands arrived
    drives.command(0.01, WHEELS)
    assert drives.poll_faults() == [] and drives.ready
    _all(drives, 0.02)  # acknowledged: clear
    drives.command(0.02, WHEELS)
    drives.observe(_status(DriveUnit.FL), 0.04)
    assert drives.poll_faults() == []
    drives.observe(_status(FR, watchdog=True, fault=True), 0.04)  # the trip: this frame
    faults = drives.poll_faults()
    assert [str(f) for f in faults] == [
        "FR drive unit: watchdog: DriveStatus_FR Watchdog set while driving: commands lost"
    ]
    assert faults[0].t == 0.04 and not drives.ready
    drives.observe(_status(FR, watchdog=True, fault=True), 0.06)
    assert drives.poll_faults() == []  # once per wheel until a recovery


def test_watchdog_of_a_wheel_that_never_acknowledged_or_while_braking_does_not_count() -> None:
    drives = DbcDrives(DrivesConfig(), lambda msg: None)
    drives.command(0.0, WHEELS)
    _all(drives, 0.0)  # acknowledged, all four
    drives.command(0.01, WHEELS, brake=True)  # SAFE_STOP elsewhere: braking
    _all(drives, 0.02, watchdog=True, fault=True)  # (a bus that was off)
    assert drives.poll_faults() == []
    drives.command(0.03, WHEELS)  # driving again
    drives.observe(_status(DriveUnit.RR, watchdog=True, fault=True), 0.04)
    assert [f.axis for f in drives.poll_faults()] == ["RR drive unit"]
    # a new backend whose FL never reported clear: its watchdog does not count
    fresh = DbcDrives(DrivesConfig(), lambda msg: None)
    fresh.command(0.0, WHEELS)
    fresh.observe(_status(DriveUnit.FL, watchdog=True), 0.5)
    assert fresh.poll_faults() == []


def test_fault_bit_counts_at_once_in_any_state() -> None:
    drives = DbcDrives(DrivesConfig(), lambda msg: None)
    drives.observe(_status(DriveUnit.RL, fault=True), 0.0)  # before any command
    assert [(f.t, f.axis, f.kind) for f in drives.poll_faults()] == [
        (0.0, "RL drive unit", "fault_bit")
    ]
    drives.observe(_status(DriveUnit.RL, fault=True), 0.02)
    assert drives.poll_faults() == []  # raised once
    drives.recover(0.5)
    assert drives.ready
    drives.observe(_status(DriveUnit.RL, fault=True), 0.52)  # still faulted: again
    assert [f.kind for f in drives.poll_faults()] == ["fault_bit"] and not drives.ready


def test_status_timeout_is_heartbeat_loss_and_at_least_three_status_periods() -> None:
    assert DbcDrives(DrivesConfig(), lambda m: None, period=P).status_timeout == 0.15
    # 20 Hz: a status every 2 x 50 ms, so 3 of them (the config's 150 ms would be 1.5)
    assert DbcDrives(DrivesConfig(), lambda m: None, period=0.05).status_timeout == pytest.approx(
        0.3, abs=1e-12
    )
    slow = DrivesConfig(heartbeat_loss_ms=400)
    assert DbcDrives(slow, lambda m: None, period=0.05).status_timeout == 0.4


def test_missing_status_counts_while_driving_from_the_first_status() -> None:
    drives = DbcDrives(DrivesConfig(), lambda msg: None, period=P)

    def tick(t: float, brake: bool = False) -> None:  # what the node does per tick
        drives.command(t, WHEELS, brake)
        drives.tick(t)

    tick(0.0)
    tick(5.0)  # no status ever: nothing to time out
    assert drives.poll_faults() == []
    _all(drives, 5.0)
    for t in (5.02, 5.04):
        for u in (DriveUnit.FL, DriveUnit.RL, DriveUnit.RR):  # FR falls silent after 5.0
            drives.observe(_status(u), t)
    tick(5.15)  # 150 ms: not more than the timeout
    tick(5.16, brake=True)  # braking: not counted
    assert drives.poll_faults() == []
    tick(5.16)
    faults = drives.poll_faults()
    # (FL/RL/RR: 120 ms since 5.04, within the timeout)
    assert [str(f) for f in faults] == [
        "FR drive unit: heartbeat: DriveStatus_FR missing for 160 ms"
    ]
    tick(5.3)
    assert [f.axis for f in drives.poll_faults()] == [
        f"{u} drive unit" for u in ("FL", "RL", "RR")
    ]  # FR raised once; the others now lost too


# -- the controller node -----------------------------------------------------------------
class _Feed:
    """A lockstep controller fed by hand: the robot's frames through its own codec."""

    def __init__(self, make_bus: Callable[[], can.BusABC], **safety: object) -> None:
        self.sent: list[can.Message] = []
        self.ctrl = ControllerNode(
            make_bus(),
            safety=SafetyParams(**safety),  # type: ignore[arg-type]
            lockstep=True,
            brake_on_exit=False,
            notifier=SystemdNotifier(None),
            listeners=[self.sent.append],
        )
        self.robot = Codec()
        self.k = 0

    def frame(self, frame: object) -> None:
        self.ctrl.handle(self.robot.encode(frame).message)  # type: ignore[arg-type]

    def period(self, silent: tuple[DriveUnit, ...] = (), **bits: object) -> None:
        """Position k, then (k even) the statuses but ``silent``'s; ``bits``: unit name ->
        dict of bits."""
        self.frame(PositionFrame(0.1 * self.k * P, 0.0))
        if self.k % 2 == 0:
            for u in DriveUnit:
                if u not in silent:
                    self.frame(_status(u, **bits.get(u.name, {})))  # type: ignore[arg-type]
        self.k += 1

    def commands(self) -> list[WheelCommandFrame]:
        dec = Codec()
        out = [dec.decode(m) for m in self.sent if not m.is_rx]
        return [f for f in out if isinstance(f, WheelCommandFrame)]


def test_node_watchdog_at_start_up_tracks_then_a_trip_stops_at_its_frame(
    make_bus: Callable[[], can.BusABC],
) -> None:
    feed = _Feed(make_bus, drive_recovery_interval=1.0)
    c = feed.ctrl
    tripped = {u.name: {"watchdog": True, "fault": True} for u in DriveUnit}
    for u in DriveUnit:  # statuses of a robot whose last controller died, before ours
        feed.frame(_status(u, watchdog=True, fault=True))
    feed.period(**tripped)  # k = 0: tracking, and still the old statuses
    feed.period()
    feed.period(**tripped)  # k = 2: (a late one) still not acknowledged
    assert c.state is ControllerState.TRACKING
    for _ in range(3, 20):
        feed.period()
    assert c.state is ControllerState.TRACKING and c.safety.transitions[-1].reason == "sensor valid"
    # k = 20: FR's watchdog trips: SAFE_STOP at that status frame
    feed.frame(PositionFrame(0.1 * 20 * P, 0.0))
    feed.k = 21
    n_before = len(feed.commands())
    feed.frame(_status(DriveUnit.FL))
    assert c.state is ControllerState.TRACKING
    feed.frame(_status(FR, watchdog=True, fault=True))
    assert c.state is ControllerState.SAFE_STOP
    stop = c.safety.transitions[-1]
    assert stop.t == pytest.approx(20 * P, abs=1e-12)
    assert stop.reason == (
        "drive: FR drive unit: watchdog: DriveStatus_FR Watchdog set while driving: commands lost"
    )
    # the quick stop went out at once: zero speed with the brake on all four
    quick = feed.commands()[n_before:]
    assert [(f.unit, f.speed, f.brake) for f in quick] == [(u, 0.0, True) for u in DriveUnit]
    # latched: valid positions alone never leave it; recovery explicit and rate limited
    for _ in range(10):
        feed.period()
    assert c.state is ControllerState.SAFE_STOP and c.safety.drive_latched
    assert not c.recover_drives()  # 0.1 s after the fault: refused
    for _ in range(90):
        feed.period()
    assert c.recover_drives()  # 1.0 s after: granted
    assert c.state is ControllerState.SAFE_STOP  # until the next valid position
    feed.period()  # (the valid positions since the fault are more than recover_frames)
    assert c.state is ControllerState.TRACKING
    s = c.summary()
    assert s["safe_stops"] == 1 and s["drives"]["fault_counts"] == {"watchdog": 1}
    assert s["drives"]["recoveries"] == 1 and s["drives"]["recoveries_refused"] == 1
    assert s["drives"]["faults"] == [
        "FR drive unit: watchdog: DriveStatus_FR Watchdog set while driving: commands lost"
    ]
    assert [t["reason"] for t in s["transitions"]][-2:] == [
        stop.reason,
        "recovered: 101 valid frames",
    ]
    dec = Codec()
    states = [
        f.state
        for m in feed.sent
        if not m.is_rx and isinstance(f := dec.decode(m), ControllerStatusFrame)
    ]
    assert ControllerState.SAFE_STOP in states  # the status frame shows it


def test_node_missing_status_stops_and_auto_recovery_is_rate_limited(
    make_bus: Callable[[], can.BusABC],
) -> None:
    feed = _Feed(make_bus, drive_recovery="auto", drive_recovery_interval=0.5)
    c = feed.ctrl
    for _ in range(10):
        feed.period()
    stop_k = None
    while feed.k < 100:  # RL's statuses stop after k = 8 (0.08 s); the others go on
        k = feed.k
        feed.period(silent=(DriveUnit.RL,))
        if stop_k is None and c.state is ControllerState.SAFE_STOP:
            stop_k = k
    assert stop_k == 24  # the first tick more than 0.15 s after 0.08 s
    stop = c.safety.transitions[1]
    assert stop.t == pytest.approx(0.24, abs=1e-12)
    assert stop.reason == "drive: RL drive unit: heartbeat: DriveStatus_RL missing for 160 ms"
    while feed.k < 160:  # RL reports again
        feed.period()
    got = [(t.to_state.name, round(t.t, 2)) for t in c.safety.transitions]
    # "auto": a recovery 0.5 s after each fault; the streak of valid positions is long, so
    # TRACKING at the next frame, whose commands find RL still silent (0.75 s): lost again,
    # never a silent re-enable; 0.5 s later RL reports: tracking
    assert got == [
        ("TRACKING", 0.0),
        ("SAFE_STOP", 0.24),
        ("TRACKING", 0.75),
        ("SAFE_STOP", 0.75),
        ("TRACKING", 1.26),
    ]
    assert c.safety.recoveries == 2 and c.safety.recoveries_refused == 0
    assert c.safety.drive_faults == {"heartbeat": 2}


def test_lockstep_pair_watchdog_at_start_up_tracks_then_a_trip_stops_at_its_frame(
    make_bus: Callable[[], can.BusABC],
) -> None:
    """The start-up rule and the trip on the real robot node, one thread, lockstep."""
    ctrl = ControllerNode(
        make_bus(), lockstep=True, brake_on_exit=False, notifier=SystemdNotifier(None)
    )
    robot_t = [0.0]
    drop = FaultRule("drop", ids=frozenset({Codec().command_ids[FR]}), start=1.0, stop=1.05)
    robot_bus = FaultyBus(make_bus(), [drop], clock=lambda: robot_t[0], t0=0.0)
    robot = RobotNode(robot_bus, lockstep=True, record=True)
    for d in robot.drives:  # the robot's previous controller died: every watchdog tripped
        d.command(-1.0, 0.0, 0.0)
        assert d.check_watchdog(0.0)
    seen: list[DriveStatusFrame] = []
    dec = Codec()
    ctrl.endpoint.listeners.append(
        lambda m: seen.append(f) if isinstance(f := dec.decode(m), DriveStatusFrame) else None
    )
    try:
        for _ in range(150):
            robot_t[0] = robot.t
            robot.publish()
            while ctrl.poll(0):
                pass
            robot.collect(0.0)
            robot.advance()
    finally:
        robot_bus.shutdown()
    # the first statuses the controller saw after tracking began were the tripped ones
    assert ctrl.safety.transitions[0].to_state is ControllerState.TRACKING
    assert seen[0].watchdog and seen[0].fault
    assert robot.samples[0].watchdog == (True,) * 4 and not any(robot.samples[1].watchdog)
    trip = [round(s.t / P) for s in robot.samples[1:] if s.watchdog[1]]
    assert trip[0] > 100  # FR tripped after its commands were dropped from 1.0 s
    k_status = next(k for k in trip if k % 2 == 0)  # the first DriveStatus_FR showing it
    stops = [t for t in ctrl.safety.transitions if t.to_state is ControllerState.SAFE_STOP]
    assert len(stops) == 1 and "FR drive unit: watchdog" in stops[0].reason
    assert stops[0].t == pytest.approx(k_status * P, abs=1e-12)  # the first status showing it
    assert ctrl.state is ControllerState.SAFE_STOP and ctrl.safety.drive_latched


def test_node_that_stalled_with_statuses_in_its_queue_does_not_judge_them_late(
    make_bus: Callable[[], can.BusABC],
) -> None:
    """Real time: the status timeout is judged at each tick's own time (its position frame's
    event time), not when a node that stalled 0.3 s reads the frames queued meanwhile (the
    old check at command time, on the node's clock, lost all four units; seen in the VM)."""
    from hilbridge.timing import ManualClock

    clock = ManualClock(50.0)
    ctrl = ControllerNode(
        make_bus(),
        clock=clock,
        timestamps=True,
        notifier=SystemdNotifier(None),
        brake_on_exit=False,
    )
    robot = Codec()

    def frame(f: object, t: float) -> None:
        msg = robot.encode(f).message  # type: ignore[arg-type]
        msg.timestamp = 1000.0 + t  # the bus's receive stamp
        ctrl.handle(msg, timer_first=None)

    def period(k: int) -> None:
        frame(PositionFrame(0.001 * k, 0.0), k * P)
        if k % 2 == 0:
            for u in DriveUnit:
                frame(_status(u), k * P + 1e-4)

    for k in range(50):  # handled as they come
        clock.t = 50.0 + k * P + 2e-4
        period(k)
    clock.t = 50.0 + 0.8  # the node stalled: 0.3 s of frames wait in its queue
    for k in range(50, 80):
        period(k)
    assert ctrl.safety.drive_faults == {} and ctrl.drives.ready
    assert [t.to_state for t in ctrl.safety.transitions] == [ControllerState.TRACKING]
