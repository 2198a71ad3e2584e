"""The controller and the virtual robot with real-drive protocols (CiA 402, ODrive) in lockstep:
start-up of all eight axes, tracking, each injected fault -> SAFE_STOP with a quick stop of
the other axes, no silent re-enable, explicit recovery, and the drives stopping a robot whose
controller died."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import can
import pytest

from hilbridge.core.safety import ControllerState
from hilbridge.core.trajectory import make_trajectory
from hilbridge.drives.config import DrivesConfig
from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.robot import RobotNode
from hilbridge.sdnotify import SystemdNotifier

P = 0.01


class Pair:
    """A lockstep controller (worker thread) and robot (this thread) on the virtual bus."""

    def __init__(self, make_bus: Callable[[], can.BusABC], drives: DrivesConfig, **safety: Any):
        from hilbridge.core.safety import SafetyParams

        self.controller = ControllerNode(
            make_bus(),
            safety=SafetyParams(**safety),
            lockstep=True,
            lockstep_timeout=60.0,  # the machine's speed must not matter (lockstep)
            notifier=SystemdNotifier(None),
            brake_on_exit=False,  # a stop of its thread is a crash: no last frames
            drives=drives,
        )
        self.robot = RobotNode(
            make_bus(),
            lockstep=True,
            lockstep_timeout=2.0,
            wait_for_controller=60.0,
            record=True,
            reference=make_trajectory(self.controller.params.trajectory),
            drives=drives,
        )
        self.c_stop = threading.Event()
        self.errors: list[BaseException] = []

    def run(
        self, seconds: float, on_period: Callable[[RobotNode], None] | None = None
    ) -> dict[str, Any]:
        def main() -> None:
            try:
                self.controller.run(self.c_stop)
            except BaseException as exc:  # noqa: BLE001 - re-raised below
                self.errors.append(exc)

        worker = threading.Thread(target=main, daemon=True)
        worker.start()
        try:
            summary = self.robot.run(threading.Event(), duration=seconds, on_period=on_period)
        finally:
            self.c_stop.set()
            worker.join(30)
        if self.errors:
            raise self.errors[0]
        if self.controller.drives is not None:
            self.controller.drives.close()
        return summary


@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["cia402", "odrive"])
def test_eight_axes_start_then_the_robot_tracks(
    make_bus: Callable[[], can.BusABC], protocol: str
) -> None:
    pair = Pair(make_bus, DrivesConfig(protocol=protocol))
    r = pair.run(12.0)
    c = pair.controller.summary()
    assert c["drives"]["ready"] and c["drives"]["faults"] == []
    assert [t["to"] for t in c["transitions"]] == ["TRACKING"]  # INIT -> TRACKING, once
    assert c["transitions"][0]["t"] == 0.0  # the robot started once every axis was ready
    assert all(a["ready"] for a in c["drives"]["axes"]) and len(c["drives"]["axes"]) == 8
    assert r["lockstep_timeouts"] == 0 and r["commands_rx"] >= 4 * r["periods"]
    assert r["rms_ss"] < 0.02  # tracking (dbc: ~4 mm with the default noise)
    assert c["rejected"] == 0 and r["rejected"] == 0  # no drive frame reached the codec
    if protocol == "cia402":
        assert all(a["state"] == "OPERATION ENABLED" for a in c["drives"]["axes"])


FAULTS = [
    ("cia402", "emcy", "emcy", 0.02),
    ("cia402", "fault_bit", "fault_bit", 0.02),
    ("cia402", "power_cycle", "power_cycle", 0.02),
    ("cia402", "silent", "heartbeat", 0.15 + 0.05 + 0.02),
    ("odrive", "axis_error", "axis_error", 0.05 + 0.02),
    ("odrive", "power_cycle", "left_enabled", 0.05 + 0.02),
    ("odrive", "silent", "heartbeat", 0.15 + 0.05 + 0.02),
    # our own units (DbcTwin): the next status (every 2 periods), or the status timeout
    ("dbc", "fault_bit", "fault_bit", 0.02 + 0.01),
    ("dbc", "silent", "heartbeat", 0.15 + 0.02 + 0.01),
]


@pytest.mark.slow
@pytest.mark.parametrize(("protocol", "fault", "kind", "limit"), FAULTS)
def test_injected_fault_safe_stop_within_the_configured_time(
    make_bus: Callable[[], can.BusABC], protocol: str, fault: str, kind: str, limit: float
) -> None:
    pair = Pair(make_bus, DrivesConfig(protocol=protocol))
    t_fault: list[float] = []

    def on_period(robot: RobotNode) -> None:
        if robot.k == 300:
            assert robot.twin is not None
            # the controller's clock is the time of the last position frame: (k - 1) P
            t_fault.append(robot.t - P)
            robot.twin.inject(fault, "FR", "traction", robot.t)

    r = pair.run(5.0, on_period)
    c = pair.controller
    stops = [t for t in c.safety.transitions if t.to_state is ControllerState.SAFE_STOP]
    assert len(stops) == 1, c.safety.transitions
    dt = stops[0].t - t_fault[0]
    assert 0 <= dt <= limit + 1e-9, (dt, stops[0].reason)
    if protocol == "dbc":
        assert f"FR drive unit: {kind}: DriveStatus_FR" in stops[0].reason
    else:
        assert (
            f"FR traction (node {3 if protocol == 'cia402' else 0x12}): {kind}" in stops[0].reason
        )
    assert c.safety.state is ControllerState.SAFE_STOP  # latched: no silent recovery
    assert c.safety.drive_latched and not c.drives.ready  # type: ignore[union-attr]
    # every wheel stands still at the end: the quick stop of all the other axes
    assert all(abs(s) < 1e-6 for s in r["drives"]["speeds"]), r["drives"]["speeds"]
    if protocol == "cia402":
        twin = pair.robot.twin
        others = [ax.dev.state.value for ax in twin.axes if ax.unit != "FR"]  # type: ignore[attr-defined]
        assert set(others) == {"QUICK STOP ACTIVE"}
    if fault == "power_cycle":
        ax = pair.robot.twin.axes[2]  # type: ignore[union-attr]
        # state lost and not re-enabled
        assert (ax.dev.state.value if protocol == "cia402" else ax.state) in (
            "SWITCH ON DISABLED",
            1,
        )


@pytest.mark.slow
def test_recovery_is_explicit_and_rate_limited(make_bus: Callable[[], can.BusABC]) -> None:
    pair = Pair(make_bus, DrivesConfig(protocol="cia402"), drive_recovery_interval=1.0)
    c = pair.controller
    asked: list[tuple[float, bool]] = []

    def on_period(robot: RobotNode) -> None:
        if robot.k == 200:
            robot.twin.inject("emcy", "RL", "steering", robot.t)  # type: ignore[union-attr]
        if robot.k == 250:  # 0.5 s after the fault: refused
            asked.append((robot.t, c.recover_drives()))
        if robot.k == 350:  # 1.5 s after: granted, the drives start again
            asked.append((robot.t, c.recover_drives()))

    # 5 s: the restarted drives are tracking again ~3.7 s in (the run shows it at 3.66 s)
    pair.run(5.0, on_period)
    assert [ok for _, ok in asked] == [False, True]
    states = [(t.to_state.name, round(t.t, 2)) for t in c.safety.transitions]
    assert states[0] == ("TRACKING", 0.0) and states[1][0] == "SAFE_STOP"
    assert states[2][0] == "TRACKING" and states[2][1] > 3.5  # after the restart, tracking
    assert c.safety.recoveries == 1 and c.safety.recoveries_refused == 1


def test_recovery_requested_from_outside_the_loop(make_bus: Callable[[], can.BusABC]) -> None:
    """request_drive_recovery (what SIGUSR1 calls) is served by the controller's own loop."""
    pair = Pair(make_bus, DrivesConfig(protocol="odrive"), drive_recovery_interval=1.0)
    c = pair.controller

    def on_period(robot: RobotNode) -> None:
        if robot.k == 200:
            robot.twin.inject("axis_error", "FL", "traction", robot.t)  # type: ignore[union-attr]
        if robot.k == 250:  # too early: refused
            c.request_drive_recovery()
        if robot.k == 350:
            c.request_drive_recovery()

    pair.run(5.0, on_period)
    assert c.safety.recoveries == 1 and c.safety.recoveries_refused == 1
    assert [t.to_state.name for t in c.safety.transitions][:3] == [
        "TRACKING",
        "SAFE_STOP",
        "TRACKING",
    ]


@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["cia402", "odrive"])
def test_dead_controller_every_drive_at_zero_within_consumer_time_plus_ramp(
    make_bus: Callable[[], can.BusABC], protocol: str
) -> None:
    consumer = 0.1
    pair = Pair(make_bus, DrivesConfig(protocol=protocol, consumer_ms=round(consumer * 1e3)))
    killed: list[float] = []

    def on_period(robot: RobotNode) -> None:
        if robot.k == 500:
            killed.append(robot.t)
            pair.c_stop.set()  # the controller dies: not one more frame

    # 1 s after the kill: the bound below is ~0.6 s (they stand still ~0.55 s after it)
    r = pair.run(6.0, on_period)
    samples = pair.robot.samples
    t_kill = killed[0]
    v0 = max(abs(s) for s in samples[500].speeds)
    zero = next(s.t for s in samples if s.t > t_kill and all(abs(v) < 1e-9 for v in s.speeds))
    ramp = v0 / pair.robot.drive_params.brake_decel
    took = zero - t_kill
    # the last controller frame (heartbeat or set-point) is at most one master heartbeat
    # period before the kill; detection on the drive's next tick; then the ramp
    assert took <= consumer + ramp + 0.05 + 2 * P + 1e-9, (took, consumer, ramp)
    assert took >= consumer - 0.05 - 1e-9  # nothing else stopped them before (no watchdog)
    assert r["watchdog_trips"] == 0  # the drives' own mechanism, not the model's watchdog
    print(
        f"{protocol}: stopped {took * 1e3:.0f} ms after the kill (consumer "
        f"{consumer * 1e3:.0f} ms + ramp {ramp * 1e3:.0f} ms from {v0:.2f} m/s)"
    )
