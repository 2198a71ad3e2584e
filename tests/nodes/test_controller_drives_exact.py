"""The controller node and its drive backend, call by call (issue 16: mutation testing).

A recording backend (the :class:`hilbridge.drives.base.Drives` interface, with a start-up)
stands in for CiA 402 / ODrive, so that every call the node makes is seen with its time:
the drive service (start-up ticks, faults -> SAFE_STOP and a quick stop of every axis,
readiness into the safety table, the ``auto`` recovery policy), explicit recovery (rate
limited, served at the next service when asked from a signal handler), the dispatch of the
drives' frames before the codec, and the service cadence of :meth:`ControllerNode.poll`
(lockstep: every poll; real time: at most every ``service_interval``). The real protocols'
lockstep runs are in tests/nodes/test_controller_drives.py.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import can
import pytest

import hilbridge.nodes.controller as controller_module
from hilbridge.codec import Codec, HeartbeatFrame, PositionFrame
from hilbridge.core.params import ControllerParams
from hilbridge.core.safety import ControllerState, SafetyParams
from hilbridge.drives.base import AxisFeedback, Drives, IdUse, Traffic
from hilbridge.drives.config import DrivesConfig
from hilbridge.nodes.controller import ControllerNode
from hilbridge.sdnotify import SystemdNotifier
from hilbridge.timing import ManualClock

PERIOD = 0.01
DRIVE_ID = 0x581  # a frame of the fake drives (not in the DBC's blocks)
SETPOINT_ID = 0x201


class FakeDrives(Drives):
    """Records every call; ``is_ready`` and queued faults are set by the test."""

    name = "fake"
    startup = True
    service_interval = 0.005

    def __init__(self, config: DrivesConfig, send: Callable[[can.Message], None]) -> None:
        super().__init__(config, send)
        self.calls: list[tuple[Any, ...]] = []
        self.is_ready = False

    def receive_ids(self) -> frozenset[int]:
        return frozenset({DRIVE_ID})

    def handle(self, msg: can.Message, now: float) -> bool:
        self.calls.append(("handle", now, bytes(msg.data)))
        if msg.data[:1] == b"\xff":  # the test's "fault" frame
            self._fault(now, "FL traction (node 1)", "emcy", "0x2310")
        return True

    def tick(self, now: float) -> None:
        self.calls.append(("tick", now))

    def command(
        self, now: float, wheels: Sequence[tuple[float, float]], brake: bool = False
    ) -> None:
        self.calls.append(("command", now, tuple(wheels), brake))

    def quick_stop(self, now: float) -> None:
        self.calls.append(("quick_stop", now))

    @property
    def ready(self) -> bool:
        return self.is_ready

    def feedback(self) -> list[AxisFeedback]:
        return [AxisFeedback("FL traction", self.is_ready, 0.5, "enabled")]

    def recover(self, now: float) -> None:
        self.calls.append(("recover", now))

    def setpoint_ids(self) -> dict[int, tuple[int, str]]:
        return {SETPOINT_ID: (0, "fake")}

    def sent_ids(self) -> frozenset[int]:
        return frozenset({SETPOINT_ID})

    def assume_ready(self, now: float) -> None:
        self.calls.append(("assume_ready", now))
        self.is_ready = True

    def id_uses(self) -> list[IdUse]:
        return []

    def traffic(self, rate_hz: float) -> list[Traffic]:
        return []

    def named(self, name: str) -> list[tuple[Any, ...]]:
        return [c for c in self.calls if c[0] == name]


class Rig:
    def __init__(self, bus: can.BusABC, *, lockstep: bool, safety: SafetyParams | None = None):
        self.clock = ManualClock()
        self.sent: list[can.Message] = []
        self.node = ControllerNode(
            bus,
            ControllerParams(),
            safety,
            lockstep=lockstep,
            listeners=[lambda m: self.sent.append(m) if not m.is_rx else None],
            notifier=SystemdNotifier(None),
            clock=self.clock,
            record=True,
            budget=math.inf,  # no overrun warnings: nothing here is timed
        )
        drives = self.node.drives
        assert isinstance(drives, FakeDrives)
        self.drives = drives
        self.robot = Codec()

    def position(self, counter: int, at: float | None = None) -> None:
        if at is not None:
            self.clock.t = at
        msg = self.robot.encode(
            PositionFrame(3.0 + 0.01 * counter, 1.0), counter=counter % 16
        ).message
        msg.timestamp = self.clock.t
        self.node.handle(msg)

    def ready(self) -> None:
        """The axes are up; a drive service tells the safety table."""
        self.drives.is_ready = True
        self.node.poll(0.0)

    def drive_frame(self, data: bytes = b"\x00", at: float | None = None) -> None:
        if at is not None:
            self.clock.t = at
        self.node.handle(can.Message(arbitration_id=DRIVE_ID, data=data, is_extended_id=False))


@pytest.fixture
def rig(
    make_bus: Callable[[], can.BusABC], monkeypatch: pytest.MonkeyPatch
) -> Iterator[Callable[..., Rig]]:
    def fake_open(
        config: DrivesConfig, send: Any, codec: Codec, saturated: Any = None, period: Any = None
    ) -> Drives:
        return FakeDrives(config, send)

    monkeypatch.setattr(controller_module, "open_drives", fake_open)

    def make(**kw: Any) -> Rig:
        return Rig(make_bus(), **kw)

    yield make


def test_init_waits_for_the_drives(rig: Callable[..., Rig]) -> None:
    """A backend with a start-up: no heartbeat and no tracking until its axes are ready."""
    r = rig(lockstep=True)
    assert r.node.safety.drive_latched is False
    r.node.on_timer()
    assert r.sent == []  # not ready: the INIT timer advertises nothing
    for k in range(3):
        r.position(k)
    assert r.node.state is ControllerState.INIT
    assert [t.action for t in r.node.ticks] == ["stop"] * 3
    r.drives.is_ready = True
    r.node.poll(0.0)  # lockstep: every poll services the drives
    r.position(3)
    assert r.node.state is ControllerState.TRACKING
    assert r.node.ticks[-1].action == "track"


def test_lockstep_drive_clock_stands_at_zero_until_the_first_position(
    rig: Callable[..., Rig],
) -> None:
    r = rig(lockstep=True)
    r.clock.t = 7.0
    r.node.on_timer()
    r.node.on_timer()  # the lockstep INIT timer (its safety clock moves on)
    r.node.poll(0.0)
    assert r.drives.named("tick") == [("tick", 0.0)]
    r.ready()
    assert r.drives.named("tick") == [("tick", 0.0)] * 2
    r.position(0)
    r.position(1)
    r.node.poll(0.0)
    assert r.drives.named("tick")[-1] == ("tick", pytest.approx(PERIOD))
    # commands carry the drives' clock (sensor time in lockstep) and the brake of a stop
    cmds = r.drives.named("command")
    assert [c[1] for c in cmds] == [0.0, pytest.approx(PERIOD)]
    assert [c[3] for c in cmds] == [False, False]


def test_commands_go_through_the_backend_with_the_stop_brake(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False)
    r.ready()
    for k in range(3):
        r.position(k, at=k * PERIOD)
    out = r.node.last_out
    assert out is not None
    now, wheels, brake = r.drives.named("command")[-1][1:]
    assert now == pytest.approx(2 * PERIOD) and brake is False
    assert wheels == tuple((w.speed, w.angle) for w in out.wheels)
    r.node.exit_commands()
    assert r.drives.named("command")[-1][3] is True  # the exit brake
    assert all(w[0] == 0.0 for w in r.drives.named("command")[-1][2])


def test_a_drive_fault_stops_at_once_and_quick_stops_every_axis(rig: Callable[..., Rig]) -> None:
    """A drive frame with a fault is served at once (real time too): SAFE_STOP latched,
    reason and count per kind, one quick stop."""
    r = rig(lockstep=False)
    r.ready()
    for k in range(3):
        r.position(k, at=k * PERIOD)
    assert r.node.state is ControllerState.TRACKING
    served = len(r.drives.named("tick"))
    r.drive_frame(b"\x00", at=0.021)  # no fault: real time serves it at the next poll only
    assert len(r.drives.named("tick")) == served
    r.drive_frame(b"\xff", at=0.022)
    assert r.node.drive_frames == 2
    assert r.drives.named("handle") == [
        ("handle", pytest.approx(0.021), b"\x00"),
        ("handle", pytest.approx(0.022), b"\xff"),
    ]
    assert r.drives.named("tick")[served:] == [("tick", pytest.approx(0.022))]
    assert r.drives.named("quick_stop") == [("quick_stop", pytest.approx(0.022))]
    stop = r.node.safety.transitions[-1]
    assert stop.to_state is ControllerState.SAFE_STOP
    assert stop.reason == "drive: FL traction (node 1): emcy: 0x2310"
    assert stop.t == pytest.approx(0.022)
    assert dict(r.node.safety.drive_faults) == {"emcy": 1}
    assert r.node.safety.drive_latched
    s = r.node.summary()["drives"]
    assert s["protocol"] == "fake" and s["frames_rx"] == 2
    assert s["faults"] == ["FL traction (node 1): emcy: 0x2310"]
    assert s["fault_counts"] == {"emcy": 1}
    assert s["axes"] == [{"axis": "FL traction", "ready": True, "value": 0.5, "state": "enabled"}]
    # a drive frame is the backend's: the codec never sees it
    assert r.node.codec.rejections == {} and r.node.other_frames == 0
    # without faults a service does not quick-stop
    r.node.poll(0.0)
    assert len(r.drives.named("quick_stop")) == 1


def test_lockstep_serves_the_drives_on_every_drive_frame(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True)
    r.drive_frame()
    r.drive_frame()
    assert len(r.drives.named("tick")) == 2


def test_drives_no_longer_ready_is_a_drive_fault(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True)
    r.ready()
    r.node.poll(0.0)
    for k in range(3):
        r.position(k)
    r.drives.is_ready = False
    r.node.poll(0.0)
    stop = r.node.safety.transitions[-1]
    assert stop.to_state is ControllerState.SAFE_STOP and stop.reason == "drive: drives not ready"


def test_recovery_is_rate_limited_and_restarts_the_drives(
    rig: Callable[..., Rig], caplog: pytest.LogCaptureFixture
) -> None:
    sp = SafetyParams(drive_recovery_interval=1.0)
    r = rig(lockstep=False, safety=sp)
    r.ready()
    r.position(0, at=0.0)
    r.drive_frame(b"\xff", at=0.5)
    assert r.node.safety.drive_latched
    r.clock.t = 1.2  # 0.7 s after the fault: refused
    assert r.node.recover_drives() is False
    assert r.drives.named("recover") == [] and r.node.safety.recoveries_refused == 1
    r.clock.t = 1.5  # 1 s after the fault: granted
    with caplog.at_level("WARNING", logger="hilbridge.nodes.controller"):
        assert r.node.recover_drives() is True
    assert [m.getMessage() for m in caplog.records] == [
        "controller: drive recovery requested at 1.500 s"  # the journal says when
    ]
    assert r.drives.named("recover") == [("recover", pytest.approx(1.5))]
    assert not r.node.safety.drive_latched
    s = r.node.summary()["drives"]
    assert (s["recoveries"], s["recoveries_refused"]) == (1, 1)


def test_a_requested_recovery_is_served_at_the_next_drive_service(
    rig: Callable[..., Rig],
) -> None:
    """request_drive_recovery() (SIGUSR1) only sets a flag: the next service recovers,
    once; the one after it does not ask again."""
    sp = SafetyParams(drive_recovery_interval=1.0)
    r = rig(lockstep=False, safety=sp)
    r.ready()
    r.position(0, at=0.0)
    r.drive_frame(b"\xff", at=0.5)
    r.clock.t = 2.0
    r.node.request_drive_recovery()
    assert r.drives.named("recover") == []  # nothing yet
    r.node.poll(0.0)
    assert r.drives.named("recover") == [("recover", pytest.approx(2.0))]
    r.clock.t = 4.0
    r.node.poll(0.0)
    assert len(r.drives.named("recover")) == 1
    assert r.node.safety.recoveries == 1 and r.node.safety.recoveries_refused == 0


def test_auto_recovery_policy_recovers_once_due(rig: Callable[..., Rig]) -> None:
    sp = SafetyParams(drive_recovery="auto", drive_recovery_interval=1.0)
    r = rig(lockstep=False, safety=sp)
    r.ready()
    r.position(0, at=0.0)
    r.drive_frame(b"\xff", at=0.5)
    r.clock.t = 1.4
    r.node.poll(0.0)
    assert r.drives.named("recover") == []
    r.clock.t = 1.5
    r.node.poll(0.0)
    assert r.drives.named("recover") == [("recover", pytest.approx(1.5))]


def test_manual_policy_never_recovers_by_itself(rig: Callable[..., Rig]) -> None:
    sp = SafetyParams(drive_recovery_interval=1.0)
    r = rig(lockstep=False, safety=sp)
    r.ready()
    r.position(0, at=0.0)
    r.drive_frame(b"\xff", at=0.5)
    r.clock.t = 10.0
    r.node.poll(0.0)
    assert r.drives.named("recover") == [] and r.node.safety.drive_latched


def test_real_time_services_the_drives_at_most_every_interval(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False)
    ticks = r.drives.named
    for t in (0.0, 0.0, 0.001, 0.0049, 0.005, 0.005, 0.0051, 0.0099, 0.0101):
        r.clock.t = t
        r.node.poll(0.0)
    assert [c[1] for c in ticks("tick")] == [0.0, 0.005, pytest.approx(0.0101)]


def test_real_time_poll_waits_no_longer_than_the_next_drive_service(
    rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    r = rig(lockstep=False)
    waits: list[float | None] = []
    monkeypatch.setattr(r.node.endpoint, "recv_message", lambda t=None: waits.append(t))
    r.clock.t = 0.0
    r.node.poll(1.0)  # services at 0 (and the INIT timer is due: no wait)
    r.clock.t = 0.002
    r.node.poll(1.0)  # the next service is due at 5 ms
    r.clock.t = 0.004
    r.node.poll(1.0)
    assert waits == [0.0, pytest.approx(0.003), pytest.approx(0.001)]


def test_assume_drives_ready_for_a_rerun(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True)
    r.node.assume_drives_ready()
    assert r.drives.named("assume_ready") == [("assume_ready", 0.0)]
    r.position(0)
    assert r.node.state is ControllerState.TRACKING


def test_init_heartbeat_once_the_drives_are_ready(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False)
    r.ready()
    r.node.on_timer()
    reader = Codec()
    assert any(isinstance(reader.decode(m), HeartbeatFrame) for m in r.sent)


class LoopFreeDrives(FakeDrives):
    """A backend the loop does not service (``service_interval`` inf, as ``dbc``): its
    faults are found on the commands it sends and on the frames it observes."""

    startup = False
    service_interval = math.inf

    def __init__(self, config: DrivesConfig, send: Callable[[can.Message], None]) -> None:
        super().__init__(config, send)
        self.is_ready = True
        self.fail_next_command = False
        self.observed: list[tuple[object, float]] = []

    def command(
        self, now: float, wheels: Sequence[tuple[float, float]], brake: bool = False
    ) -> None:
        super().command(now, wheels, brake)
        if self.fail_next_command:
            self.fail_next_command = False
            self._fault(now, "FR drive unit", "watchdog", "tripped")

    def observe(self, frame: object, now: float) -> None:
        self.observed.append((frame, now))
        if getattr(frame, "fault", False):
            self._fault(now, "RL drive unit", "fault_bit", "set")


@pytest.fixture
def loop_free(
    make_bus: Callable[[], can.BusABC], monkeypatch: pytest.MonkeyPatch
) -> Iterator[Callable[..., Rig]]:
    def fake_open(
        config: DrivesConfig, send: Any, codec: Codec, saturated: Any = None, period: Any = None
    ) -> Drives:
        return LoopFreeDrives(config, send)

    monkeypatch.setattr(controller_module, "open_drives", fake_open)

    def make(**kw: Any) -> Rig:
        return Rig(make_bus(), **kw)

    yield make


def test_a_loop_free_backend_is_never_ticked_by_poll(loop_free: Callable[..., Rig]) -> None:
    r = loop_free(lockstep=False)
    for t in (0.0, 0.01, 0.02):
        r.clock.t = t
        r.node.poll(0.0)
    assert r.drives.named("tick") == []


def test_a_fault_found_on_the_commands_stops_after_that_tick(
    loop_free: Callable[..., Rig],
) -> None:
    r = loop_free(lockstep=True)
    for k in range(3):
        r.position(k)
    # (behaviour change, 2393efe: ticked once after each tick's commands, at the tick's
    # time; not serviced: nothing else)
    assert r.drives.named("tick") == [("tick", pytest.approx(k * PERIOD)) for k in range(3)]
    r.drives.fail_next_command = True
    r.position(3)
    assert r.node.state is ControllerState.SAFE_STOP
    assert r.node.safety.transitions[-1].reason == "drive: FR drive unit: watchdog: tripped"
    assert r.drives.named("quick_stop") == [("quick_stop", pytest.approx(3 * PERIOD))]
    # latched: serviced after every tick (a recovery may come due): the tick's own tick
    # and the service's
    n = len(r.drives.named("tick"))
    r.position(4)
    assert len(r.drives.named("tick")) == n + 2


def test_a_fault_seen_in_an_observed_frame_stops_at_once(loop_free: Callable[..., Rig]) -> None:
    from hilbridge.codec import DriveStatusFrame, DriveUnit

    r = loop_free(lockstep=False)
    for k in range(3):
        r.position(k, at=k * PERIOD)
    ok = DriveStatusFrame(DriveUnit.RL, 0.0, 0.0, True, False, False, False)
    bad = DriveStatusFrame(DriveUnit.RL, 0.0, 0.0, True, False, False, True)
    r.clock.t = 0.025
    r.node.handle(r.robot.encode(ok).message)
    # (behaviour change, 2393efe: one tick per controller tick, at its time; none per frame)
    ticks = [now for _, now in r.drives.named("tick")]
    assert r.node.state is ControllerState.TRACKING
    assert ticks == [pytest.approx(k * PERIOD) for k in range(3)]
    r.clock.t = 0.027
    r.node.handle(r.robot.encode(bad).message)
    assert [now for _, now in r.drives.observed] == [pytest.approx(0.025), pytest.approx(0.027)]
    assert r.node.state is ControllerState.SAFE_STOP
    assert r.node.safety.transitions[-1].t == pytest.approx(0.027)
    assert r.drives.named("quick_stop") == [("quick_stop", pytest.approx(0.027))]


def test_a_recovery_asked_of_a_loop_free_backend_is_served_by_poll(
    loop_free: Callable[..., Rig],
) -> None:
    sp = SafetyParams(drive_recovery_interval=1.0)
    r = loop_free(lockstep=False, safety=sp)
    r.position(0, at=0.0)
    r.drives.fail_next_command = True
    r.position(1, at=PERIOD)
    assert r.node.safety.drive_latched
    r.clock.t = 2.0
    r.node.request_drive_recovery()
    r.node.poll(0.0)  # no frame, no tick: served all the same
    assert r.drives.named("recover") == [("recover", pytest.approx(2.0))]
    assert not r.node.safety.drive_latched


def test_summary_lists_the_last_50_drive_faults(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True)
    for i in range(60):
        r.drive_frame(b"\xff", at=float(i))
    s = r.node.summary()["drives"]
    assert len(r.drives.fault_log) == 60
    assert s["faults"] == [str(f) for f in r.drives.fault_log[-50:]]
    assert s["fault_counts"] == {"emcy": 60}
