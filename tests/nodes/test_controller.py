"""The controller node in the HIL loop: controller loss, sensor loss, recovery, bad frames."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from hilbridge.codec import Codec, PositionFrame, Rejection, WheelCommandFrame, default_dbc_path
from hilbridge.core.drive import DriveParams, RobotParams
from hilbridge.core.params import ControllerParams
from hilbridge.core.safety import ControllerState, SafetyParams
from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.robot import RobotNode

PERIOD = 0.01


class ControllerThread:
    """A controller node running in a thread with its own stop event."""

    def __init__(self, node: ControllerNode) -> None:
        self.node = node
        self.stop = threading.Event()
        self.thread = threading.Thread(target=node.run, args=(self.stop,), daemon=True)
        self.thread.start()

    def join(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5.0)
        assert not self.thread.is_alive()


def _lockstep_pair(
    make_bus: Callable[[], can.BusABC], drive: DriveParams, **robot_kw: object
) -> tuple[RobotNode, ControllerThread]:
    robot = RobotNode(
        make_bus(),
        RobotParams(),
        drive,
        lockstep=True,
        lockstep_timeout=0.5,
        record=True,
        **robot_kw,  # type: ignore[arg-type]
    )
    ctl = ControllerThread(
        ControllerNode(
            make_bus(), ControllerParams(), lockstep=True, brake_on_exit=False, record=True
        )
    )
    return robot, ctl


def test_controller_loss_stops_drives_within_timeout_plus_ramp(
    make_bus: Callable[[], can.BusABC],
) -> None:
    drive = DriveParams(brake_decel=5.0, watchdog_periods=3)
    robot, ctl = _lockstep_pair(make_bus, drive)
    try:
        stop = threading.Event()
        for _ in range(300):
            robot.step_lockstep(stop)
        assert robot.lockstep_timeouts == 0
        ctl.join()  # the controller dies without a word (no brake on exit)
        t_loss = robot.t  # its last commands answered the frame at t - period
        speeds_at_loss = [abs(d.speed) for d in robot.drives]
        assert max(speeds_at_loss) > 0.5
        ramp = max(speeds_at_loss) / drive.brake_decel
        bound = t_loss + drive.watchdog_periods * PERIOD + ramp + 2 * PERIOD
        k_zero = None
        for _ in range(round((bound - t_loss) / PERIOD) + 10):
            robot.step_lockstep(stop)
            if k_zero is None and all(d.speed == 0.0 for d in robot.drives):
                k_zero = robot.k
        assert k_zero is not None, [d.speed for d in robot.drives]
        assert k_zero * PERIOD <= bound
        assert all(d.watchdog for d in robot.drives) and robot.watchdog_trips == 4
        # not before the watchdog timeout: the wheels kept their speed for 3 periods
        first = next(s for s in robot.samples if any(s.watchdog))
        assert first.t >= t_loss + (drive.watchdog_periods - 1) * PERIOD

        # a new controller takes over: the drives resume, the controller tracks
        ctl2 = ControllerThread(
            ControllerNode(make_bus(), ControllerParams(), lockstep=True, brake_on_exit=False)
        )
        try:
            for _ in range(100):
                robot.step_lockstep(stop)
            assert not any(d.watchdog for d in robot.drives)
            assert all(d.running for d in robot.drives)
            assert max(abs(d.speed) for d in robot.drives) > 0.5
            assert ctl2.node.state is ControllerState.TRACKING
        finally:
            ctl2.join()
    finally:
        if ctl.thread.is_alive():
            ctl.join()


def test_sensor_without_fix_safe_stop_and_recovery(make_bus: Callable[[], can.BusABC]) -> None:
    """Deterministic (lockstep): a sensor reporting 'no fix' -> SAFE_STOP within N periods."""
    robot, ctl = _lockstep_pair(make_bus, DriveParams())
    node = ctl.node
    sp = node.safety_params
    try:
        stop = threading.Event()
        for _ in range(200):
            robot.step_lockstep(stop)
        assert node.state is ControllerState.TRACKING
        k_fault = robot.k
        robot.sensor_fault = "invalid"
        for _ in range(sp.stale_periods + 3):
            robot.step_lockstep(stop)
        safe = [tr for tr in node.safety.transitions if tr.to_state is ControllerState.SAFE_STOP]
        assert len(safe) == 1, node.safety.transitions
        # the last valid frame was k_fault - 1; SAFE_STOP once it is > N periods old
        assert safe[0].t - (k_fault - 1) * PERIOD <= (sp.stale_periods + 1) * PERIOD + 1e-9
        last = node.ticks[-1]
        assert last.action == "stop" and all(w.speed == 0.0 for w in last.out.wheels)
        robot.sensor_fault = None
        for _ in range(sp.recover_frames + 2):
            robot.step_lockstep(stop)
        assert node.state is ControllerState.TRACKING
        assert robot.watchdog_trips == 0  # zero commands kept coming: no drive timed out
    finally:
        ctl.join()


def test_silent_sensor_real_time_safe_stop_zero_commands(
    make_bus: Callable[[], can.BusABC],
) -> None:
    """Real time: the sensor falls silent -> SAFE_STOP within N periods, zero commands."""
    robot = RobotNode(make_bus(), lockstep=False, record=True)
    node = ControllerNode(make_bus(), ControllerParams(), lockstep=False, record=True)
    sp = node.safety_params
    ctl = ControllerThread(node)
    marks: dict[str, float] = {}
    end_state: list[ControllerState] = []

    def script(r: RobotNode) -> None:
        # (">=": on a loaded machine the robot may miss the deadline of any one frame)
        if r.k >= 60 and "silent" not in marks:
            r.sensor_fault = "silent"
            marks["silent"] = time.monotonic()
        elif r.k >= 90 and "back" not in marks:
            r.sensor_fault = None
            marks["back"] = time.monotonic()
        elif r.k >= 129 and not end_state:
            end_state.append(node.state)

    try:
        robot.run(duration=1.3, on_period=script)
    finally:
        ctl.join()
    safe = [tr for tr in node.safety.transitions if tr.to_state is ControllerState.SAFE_STOP]
    assert safe, node.safety.transitions
    stop_tr = min(safe, key=lambda tr: abs(tr.t - marks["silent"]))
    # the last frame was sent ~one period before the silence began (on a loaded machine the
    # timer may be late by a few ms: allow 2 periods of scheduling slack)
    assert stop_tr.t - marks["silent"] <= (sp.stale_periods + 2) * PERIOD
    stops = [k for k in node.ticks if k.action == "stop"]
    assert stops and all(w.speed == 0.0 for k in stops for w in k.out.wheels)
    # recovered after the sensor came back (before the robot ended)
    assert end_state == [ControllerState.TRACKING]


def test_bad_frames_are_counted_not_fatal(make_bus: Callable[[], can.BusABC]) -> None:
    node = ControllerNode(make_bus(), ControllerParams(), lockstep=True)
    rogue = make_bus()
    rogue_codec = Codec()
    good = rogue_codec.encode(PositionFrame(3.0, 1.0)).message
    corrupt = can.Message(
        arbitration_id=good.arbitration_id,
        data=bytes([good.data[0] ^ 0x10]) + good.data[1:],
        is_extended_id=False,
    )
    for msg in (
        good,
        corrupt,
        can.Message(arbitration_id=0x7FF, data=b"\x00", is_extended_id=False),
        can.Message(arbitration_id=good.arbitration_id, data=b"\x01\x02", is_extended_id=False),
        can.Message(arbitration_id=0x123456, data=b"", is_extended_id=True),
        can.Message(is_error_frame=True),
    ):
        rogue.send(msg)
    commands = []
    replies = []
    for _ in range(6):
        assert node.poll(timeout=1.0)
    while (reply := rogue.recv(0.05)) is not None:
        item = rogue_codec.decode(reply)
        replies.append(item)
        if isinstance(item, WheelCommandFrame):
            commands.append(item)
    assert node.endpoint.rejected == 5
    assert set(node.codec.rejections) == {"crc", "unknown_id", "dlc", "error_frame"}
    assert node.position_rejected == 2  # the corrupt one and the short one
    assert len(commands) == 4 and all(math.isfinite(c.speed) for c in commands)
    assert not any(isinstance(c, Rejection) for c in commands)
    # every frame the controller sent decodes (commands holds only frames, by construction)
    assert len(replies) >= 4 and not any(isinstance(r, Rejection) for r in replies)


def test_listener_sees_tx_and_rx(make_bus: Callable[[], can.BusABC]) -> None:
    seen: list[can.Message] = []
    robot = RobotNode(make_bus(), lockstep=True, lockstep_timeout=0.2, listeners=[seen.append])
    ctl = ControllerThread(ControllerNode(make_bus(), ControllerParams(), lockstep=True))
    try:
        stop = threading.Event()
        for _ in range(3):
            robot.step_lockstep(stop)
    finally:
        ctl.join()
    assert any(not m.is_rx for m in seen) and any(m.is_rx for m in seen)
    codec = Codec()
    assert {m.arbitration_id for m in seen if m.is_rx} >= set(codec.command_ids.values())
    assert codec.position_id in {m.arbitration_id for m in seen if not m.is_rx}


def test_safety_params_period_default_follows_rate(make_bus: Callable[[], can.BusABC]) -> None:
    node = ControllerNode(make_bus(), ControllerParams(rate_hz=50.0))
    assert node.safety_params == SafetyParams()
    assert node.safety.sensor_period == 0.02 and node.plausibility.sensor_period == 0.02


class _DyingBus(can.BusABC):
    """Delegates to a real bus until ``die()``; then every call fails like a downed link."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        self.dead = False
        super().__init__(channel="dying")

    def die(self) -> None:
        self.dead = True

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.dead:
            raise can.CanOperationError("Network is down", error_code=100)
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.dead:
            raise can.CanOperationError("Network is down", error_code=100)
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def test_bus_failure_safe_stop_reopen_and_recover(make_bus: Callable[[], can.BusABC]) -> None:
    from hilbridge.core.safety import Backoff
    from hilbridge.transport import ReopeningBus

    dying = _DyingBus(make_bus())
    reopened: list[can.BusABC] = []

    def reopen() -> can.BusABC:
        if not dying.dead:
            return dying  # the first open
        reopened.append(make_bus())
        return reopened[-1]

    bus = ReopeningBus(reopen, Backoff(initial=0.01, maximum=0.02))
    node = ControllerNode(
        bus,
        ControllerParams(),
        lockstep=True,
        brake_on_exit=False,
        record=True,
    )
    robot = RobotNode(make_bus(), lockstep=True, lockstep_timeout=0.3)
    ctl = ControllerThread(node)
    try:
        stop = threading.Event()
        for _ in range(100):
            robot.step_lockstep(stop)
        assert node.state is ControllerState.TRACKING
        dying.die()
        for _ in range(5):  # frames go unanswered while the controller reopens
            robot.step_lockstep(stop)
        for _ in range(100):
            robot.step_lockstep(stop)
        reasons = [tr.reason for tr in node.safety.transitions]
        assert "transport: interface_down" in reasons
        assert node.reopens == 1 and len(reopened) == 1
        assert node.state is ControllerState.TRACKING
        assert all(d.running for d in robot.drives)
    finally:
        ctl.join()
        bus.shutdown()
        dying.shutdown()


@pytest.mark.parametrize("duration", [math.nan, -math.inf])
def test_nodes_refuse_a_nan_duration(make_bus: Callable[[], can.BusABC], duration: float) -> None:
    robot = RobotNode(make_bus(), codec=Codec())
    with pytest.raises(ValueError, match="duration"):
        robot.run(duration=duration)
    controller = ControllerNode(make_bus(), codec=Codec(), notifier=None)
    if math.isnan(duration):  # -inf just ends at once
        with pytest.raises(ValueError, match="duration"):
            controller.run(duration=duration)
    with pytest.raises(ValueError, match="budget"):
        ControllerNode(make_bus(), codec=Codec(), budget=math.nan)


def test_status_and_heartbeat_periods_come_from_the_dbc(
    make_bus: Callable[[], can.BusABC], tmp_path: Path
) -> None:
    dbc = tmp_path / "slow-heartbeat.dbc"
    text = default_dbc_path().read_text()
    text = text.replace('"GenMsgCycleTime" BO_ 1665 100;', '"GenMsgCycleTime" BO_ 1665 200;')
    text = text.replace('"GenMsgCycleTime" BO_ 1666 100;', '"GenMsgCycleTime" BO_ 1666 200;')
    dbc.write_text(text)
    c = ControllerNode(make_bus(), codec=Codec(dbc))
    r = RobotNode(make_bus(), codec=Codec(dbc))
    assert (c._status_every, c._hb_every) == (2, 20)  # HilTickDivider 2; 200 ms at 100 Hz
    assert (r.twin.status_every, r._hb_every) == (2, 20)  # type: ignore[attr-defined]
    c50 = ControllerNode(make_bus(), ControllerParams(rate_hz=50.0), codec=Codec())
    assert (c50._status_every, c50._hb_every) == (2, 5)  # the DBC's 100 ms at 50 Hz


@pytest.mark.parametrize("lockstep", [True, False])
def test_overrun_warnings_only_where_there_are_deadlines(
    make_bus: Callable[[], can.BusABC], caplog: pytest.LogCaptureFixture, lockstep: bool
) -> None:
    """Issue 13: "overrun: tick took 65 ms, budget 5 ms" was printed in lockstep, which has
    no deadlines. Overruns are still counted there (the summary shows them)."""
    node = ControllerNode(make_bus(), ControllerParams(), lockstep=lockstep, budget=1e-9)
    sender = Codec()
    with caplog.at_level("WARNING"):
        for k in range(3):
            node.handle(sender.encode(PositionFrame(3.0 + 0.01 * k, 1.0)).message, t_rx=k * PERIOD)
    warned = [r for r in caplog.records if r.getMessage().startswith("overrun:")]
    assert node.stats.overruns == 3
    assert bool(warned) is not lockstep
