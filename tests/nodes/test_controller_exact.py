"""The controller node's outputs pinned frame by frame (issue 16: mutation testing).

What the node sends besides the wheel commands (status and heartbeat: when, and what they
say), its counters and summary, the exit brake, and the timer's decisions, each checked
against the specification (module docstring of :mod:`hilbridge.nodes.controller`, the DBC's
cycle times, design.md "Controller time base") on a node driven through
:meth:`ControllerNode.handle` / :meth:`ControllerNode.on_timer` with a clock the test sets.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest

from hilbridge.codec import (
    NODE_CONTROLLER,
    POSITION_QUALITY_INVALID,
    Codec,
    ControllerStatusFrame,
    HeartbeatFrame,
    PositionFrame,
    WheelCommandFrame,
)
from hilbridge.core.params import ControllerParams
from hilbridge.core.safety import ControllerState, SafetyParams
from hilbridge.nodes.controller import ControllerNode
from hilbridge.sdnotify import SystemdNotifier
from hilbridge.timing import ManualClock

PERIOD = 0.01


class Rig:
    """A controller node on a manual clock, the robot's codec, and every frame it sent."""

    def __init__(self, bus: can.BusABC, *, lockstep: bool, **kw: Any) -> None:
        self.clock = ManualClock()
        self.sent: list[can.Message] = []
        kw.setdefault("notifier", SystemdNotifier(None))
        self.node = ControllerNode(
            bus,
            kw.pop("params", ControllerParams()),
            kw.pop("safety", None),
            lockstep=lockstep,
            record=True,
            listeners=[self._listen],
            clock=self.clock,
            **kw,
        )
        self.robot = Codec()
        self.reader = Codec()

    def _listen(self, msg: can.Message) -> None:
        if not msg.is_rx:
            self.sent.append(msg)

    def position(
        self, counter: int, x: float, y: float, at: float | None = None, *, valid: bool = True
    ) -> None:
        """The robot's position frame with E2E counter ``counter``, received at ``at``."""
        if at is not None:
            self.clock.t = at
        frame = PositionFrame(x, y) if valid else PositionFrame(x, y, POSITION_QUALITY_INVALID)
        msg = self.robot.encode(frame, counter=counter % 16).message
        msg.timestamp = self.clock.t
        self.node.handle(msg)

    def decoded(self, since: int = 0) -> list[object]:
        """The frames sent from index ``since`` on, decoded one by one (counters reset)."""
        out = []
        for m in self.sent[since:]:
            self.reader.reset_counters()
            out.append(self.reader.decode(m))
        return out

    def of(self, kind: type, since: int = 0) -> list[Any]:
        return [f for f in self.decoded(since) if isinstance(f, kind)]


@pytest.fixture
def rig(make_bus: Callable[[], can.BusABC]) -> Iterator[Callable[..., Rig]]:
    def make(**kw: Any) -> Rig:
        return Rig(make_bus(), **kw)

    yield make


def _xy(k: int) -> tuple[float, float]:
    """A plausible path near the paper's start (3, 1): about 1 cm per period."""
    return 3.0 + 0.01 * k, 1.0 - 0.005 * k


# -- status and heartbeat -----------------------------------------------------------------


def test_status_every_second_tick_and_at_each_state_change(rig: Callable[..., Rig]) -> None:
    """The DBC: ControllerStatus every 2nd tick (HilTickDivider 2), and at once when the
    safety state changes; Heartbeat_Controller every 100 ms (10 ticks at 100 Hz)."""
    r = rig(lockstep=True)
    per_tick: list[list[object]] = []
    for k in range(21):
        n = len(r.sent)
        r.position(k, *_xy(k))
        per_tick.append(r.decoded(n))

    def ticks_with(kind: type) -> list[int]:
        return [i for i, fs in enumerate(per_tick) if any(isinstance(f, kind) for f in fs)]

    # tick i is the node's (i + 1)-th: a status when (i + 1) % 2 == 0, and at tick 0,
    # where the state changes INIT -> TRACKING (init_frames = 1)
    assert ticks_with(ControllerStatusFrame) == [0, 1, 3, 5, 7, 9, 11, 13, 15, 17, 19]
    assert ticks_with(HeartbeatFrame) == [9, 19]
    # every tick: four wheel commands, then (if due) the status, then the heartbeat
    for fs in per_tick:
        assert [type(f) for f in fs[:4]] == [WheelCommandFrame] * 4
    assert r.node.state is ControllerState.TRACKING


def test_status_says_state_error_estimates_latency_and_overruns(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True, budget=1e-9)  # every tick overruns its (tiny) budget
    for k in range(6):
        r.position(k, *_xy(k))
    status = r.of(ControllerStatusFrame)[-1]  # sent at tick 6, in TRACKING
    out = r.node.last_out
    assert out is not None
    assert status.state is ControllerState.TRACKING
    assert status.error == pytest.approx(math.hypot(out.e_x, out.e_y), abs=1e-3)
    assert status.p3_hat == pytest.approx(out.p3_hat, abs=1e-3)
    assert status.p4_hat == pytest.approx(out.p4_hat, abs=1e-3)
    assert status.overruns == 6 == r.node.stats.overruns
    # the latency of the tick in ms (the stats hold seconds)
    assert status.latency_ms == pytest.approx(min(r.node.stats.last * 1e3, 40.95), abs=0.011)


def test_heartbeat_counts_alive_and_says_the_state(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True)
    for k in range(40):
        r.position(k, *_xy(k))
    beats = r.of(HeartbeatFrame)
    assert [b.alive for b in beats] == [1, 2, 3, 4]
    assert all(b.node == NODE_CONTROLLER for b in beats)
    assert [b.state for b in beats] == [int(ControllerState.TRACKING)] * 4


def test_heartbeat_alive_wraps_at_256(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True)
    r.node._hb_alive = 254
    for k in range(30):
        r.position(k, *_xy(k))
    assert [b.alive for b in r.of(HeartbeatFrame)] == [255, 0, 1]


def test_init_timer_advertises_heartbeat_and_neutral_status(rig: Callable[..., Rig]) -> None:
    """Before the first position: the timer sends a heartbeat and a status of INIT with no
    error and the observer's initial estimates (p3 = 0, p4 = 1), and no wheel command."""
    r = rig(lockstep=False)
    r.node.on_timer()
    frames = r.decoded()
    assert [type(f) for f in frames] == [HeartbeatFrame, ControllerStatusFrame]
    beat, status = frames
    assert beat.state == int(ControllerState.INIT) and beat.alive == 1
    assert status.state is ControllerState.INIT
    assert (status.error, status.p3_hat, status.p4_hat) == (0.0, 0.0, 1.0)
    assert status.latency_ms == 0.0 and status.overruns == 0
    assert r.node.timer_ticks == 1 and r.node.k is None


# -- counters, summary, exit -----------------------------------------------------------------


def test_summary_counts_ticks_coasts_stops_and_safe_stops(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False)
    for k in range(6):
        r.position(k, *_xy(k), at=k * PERIOD)
    # silence: timer ticks 1.5 periods after the last frame, then every period
    for i in range(5):
        r.clock.t = 5 * PERIOD + (1.6 + i) * PERIOD
        r.node.on_timer()
    s = r.node.summary()
    actions = [t.action for t in r.node.ticks]
    assert actions == ["track"] * 6 + ["coast", "coast", "stop", "stop", "stop"]
    assert (s["ticks"], s["coasts"], s["stops"]) == (6, 2, 3)
    assert s["state"] == "SAFE_STOP" and s["safe_stops"] == 1
    assert [(tr["from"], tr["to"]) for tr in s["transitions"]] == [
        ("INIT", "TRACKING"),
        ("TRACKING", "DEGRADED"),
        ("DEGRADED", "SAFE_STOP"),
    ]
    tr = s["transitions"][-1]
    # at the third timer deadline (1.5 periods after frame 5, then one period apart)
    assert tr["t"] == pytest.approx(5 * PERIOD + 1.5 * PERIOD * (1 + 1e-6) + 2 * PERIOD)
    assert tr["reason"].startswith("sensor stale")
    assert s["sensor_time_s"] == pytest.approx(5 * PERIOD)
    assert s["node"] == "controller" and s["controller"] == "smc"
    assert s["stopped_by"] is None
    assert s["position_rejected"] == 0 and s["invalid_fixes"] == 0 and s["late_frames"] == 0
    assert s["reopens"] == 0
    assert s["drives"]["protocol"] == "dbc" and s["drives"]["ready"] is True
    assert s["drives"]["frames_rx"] == 0 and s["drives"]["faults"] == []
    # real time: the sensor's arrival jitter (its figures: next test)
    assert {"arrival_jitter_p50_ms", "arrival_jitter_p99_ms", "arrival_jitter_max_ms"} <= set(s)


def test_lockstep_summary_has_no_arrival_jitter(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True)
    r.position(0, *_xy(0))
    assert not any(key.startswith("arrival_jitter") for key in r.node.summary())


def test_arrival_jitter_is_the_distance_from_the_expected_arrival(rig: Callable[..., Rig]) -> None:
    """|inter-arrival - step * period|: a frame 3 ms late, the next on time again."""
    r = rig(lockstep=False)
    node = r.node
    for k, t_rx in ((0, 0.0), (1, 0.013), (2, 0.020), (4, 0.040)):
        r.clock.t = t_rx
        msg = r.robot.encode(PositionFrame(*_xy(k)), counter=k).message
        msg.timestamp = t_rx
        node.handle(msg, t_rx=t_rx)
    # samples: |0.013 - 0.010|, |0.007 - 0.010|, |0.020 - 2 * 0.010|
    assert node.arrival.summary().max_ms == pytest.approx(3.0, abs=1e-6)
    assert node.arrival.count == 3
    a, s = node.arrival.summary(), node.summary()
    assert (s["arrival_jitter_p50_ms"], s["arrival_jitter_p99_ms"], s["arrival_jitter_max_ms"]) == (
        a.p50_ms,
        a.p99_ms,
        a.max_ms,
    )
    assert s["arrival_jitter_p50_ms"] == pytest.approx(3.0, abs=1e-6)  # samples 3, 3, 0 ms


def test_invalid_fix_is_counted_and_coasts(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True)
    for k in range(6):
        r.position(k, *_xy(k))
    r.position(6, *_xy(6), valid=False)
    assert r.node.invalid_fixes == 1 and r.node.summary()["invalid_fixes"] == 1
    tick = r.node.ticks[-1]
    assert tick.action == "coast" and tick.t == pytest.approx(6 * PERIOD)
    assert r.node.state is ControllerState.DEGRADED


def test_bad_position_frames_are_counted_and_take_a_period_in_lockstep(
    rig: Callable[..., Rig],
) -> None:
    """A rejected position frame is one sensor period of lockstep time (no fix in it): after
    more than ``stale_periods`` periods of them the monitor stops."""
    r = rig(lockstep=True)
    for k in range(6):
        r.position(k, *_xy(k))
    good = r.robot.encode(PositionFrame(*_xy(6)), counter=6).message
    bad = can.Message(
        arbitration_id=good.arbitration_id, data=bytes([good.data[0] ^ 1]) + good.data[1:]
    )
    for i in range(4):
        r.node.handle(bad)
        assert r.node._now_ls == pytest.approx((6 + i) * PERIOD)
        assert r.node.state is (ControllerState.DEGRADED if i < 3 else ControllerState.SAFE_STOP)
    assert r.node.position_rejected == 4 == r.node.summary()["position_rejected"]
    stop = r.node.safety.transitions[-1]
    assert stop.t == pytest.approx(9 * PERIOD)


def test_exit_commands_brake_at_the_last_sensor_time(rig: Callable[..., Rig]) -> None:
    """Zero speed with brake, steering held at the last angles, then a status frame."""
    r = rig(lockstep=True)
    for k in range(7):
        r.position(k, *_xy(k))
    last = r.node.last_out
    assert last is not None
    n = len(r.sent)
    r.node.exit_commands()
    frames = r.decoded(n)
    assert [type(f) for f in frames] == [WheelCommandFrame] * 4 + [ControllerStatusFrame]
    for f, w in zip(frames[:4], last.wheels, strict=True):
        assert f.brake and f.speed == 0.0
        assert f.angle == pytest.approx(w.angle, abs=1e-3)
    status = frames[4]
    assert status.error == pytest.approx(math.hypot(last.e_x, last.e_y), abs=1e-3)


def test_exit_commands_send_nothing_before_the_first_position(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True)
    r.node.exit_commands()
    assert r.sent == []


# -- the timer -------------------------------------------------------------------------------


def test_lockstep_timer_runs_the_sensor_out_of_time(rig: Callable[..., Rig]) -> None:
    """Lockstep: the wall-clock timeout means "stale": the safety clock jumps
    ``stale_periods + 1`` periods and the monitor stops at once."""
    r = rig(lockstep=True)
    for k in range(6):
        r.position(k, *_xy(k))
    r.node.on_timer()
    assert r.node._now_ls == pytest.approx((5 + 3 + 1) * PERIOD)
    stop = r.node.safety.transitions[-1]
    assert stop.to_state is ControllerState.SAFE_STOP and stop.t == pytest.approx(9 * PERIOD)
    tick = r.node.ticks[-1]
    assert tick.action == "stop" and tick.t == pytest.approx(5 * PERIOD)


def test_a_late_timer_makes_one_tick_at_its_last_deadline(rig: Callable[..., Rig]) -> None:
    """A node that slept through deadlines makes one tick, at the last deadline more than
    half a period before now, then the next deadline is a period after it."""
    sp = SafetyParams(stale_periods=10, coast_periods=10)
    r = rig(lockstep=False, safety=sp)
    for k in range(6):
        r.position(k, *_xy(k), at=k * PERIOD)
    first = 5 * PERIOD + 1.5 * PERIOD * (1 + 1e-6)  # the deadline after frame 5
    assert r.node._deadline == pytest.approx(first)
    # woken 3.7 periods after that deadline: the ticks of deadlines +0..+3 are due; the
    # last one more than half a period before now is +3 (now - it = 0.7 periods)
    r.clock.t = first + 3.7 * PERIOD
    r.node.on_timer()
    assert r.node.safety.transitions[-1].t == pytest.approx(first + 3 * PERIOD)
    assert r.node._deadline == pytest.approx(first + 4 * PERIOD)
    assert r.node.timer_ticks == 1
    # woken 1.4 periods after that one: behind < 1.5 periods, the tick is the deadline's
    r.clock.t = first + 5.4 * PERIOD
    r.node.on_timer()
    assert r.node._deadline == pytest.approx(first + 5 * PERIOD)
    # exactly 1.5 periods behind: the last deadline half a period before (+1)
    r.clock.t = first + 5 * PERIOD + 1.5 * PERIOD
    r.node.on_timer()
    assert r.node._deadline == pytest.approx(first + 7 * PERIOD)


def test_timer_skip_names_the_deadline(rig: Callable[..., Rig]) -> None:
    """``skip`` (the re-run's reconstruction): that many deadlines after the next one,
    whatever the clock says; a negative skip is the next one."""
    sp = SafetyParams(stale_periods=10, coast_periods=10)
    r = rig(lockstep=False, safety=sp)
    for k in range(6):
        r.position(k, *_xy(k), at=k * PERIOD)
    first = r.node._deadline
    assert first is not None
    r.clock.t = first + 9 * PERIOD  # ignored
    r.node.on_timer(skip=2)
    assert r.node._deadline == pytest.approx(first + 3 * PERIOD)
    r.node.on_timer(skip=-4)
    assert r.node._deadline == pytest.approx(first + 4 * PERIOD)


def test_timer_coasts_on_the_next_sensor_index(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False)
    for k in range(6):
        r.position(k, *_xy(k), at=k * PERIOD)
    r.clock.t = 5 * PERIOD + 1.6 * PERIOD
    r.node.on_timer()
    tick = r.node.ticks[-1]
    assert tick.action == "coast" and tick.t == pytest.approx(6 * PERIOD)
    assert r.node.k_core == 6 and r.node.k == 5
    assert math.isnan(tick.x_meas) and math.isnan(tick.y_meas)
    assert len(r.of(WheelCommandFrame)) == 4 * 7


# -- transport faults, the tick history ------------------------------------------------------


@pytest.mark.parametrize("reason", ["bus_off", "interface_down"])
def test_a_bus_outage_forgets_the_last_position(rig: Callable[..., Rig], reason: str) -> None:
    """Frames missed while the bus was down are not counted as lost: the first position
    after the outage is not judged against the last one before it (no "jump")."""
    r = rig(lockstep=True)
    for k in range(6):
        r.position(k, *_xy(k))
    r.node._on_transport_fault(reason, OSError(reason))
    assert r.node.state is ControllerState.SAFE_STOP
    for k in range(6, 11):
        r.position(k, 5.0 + 0.01 * k, 2.0)  # the robot moved 2 m meanwhile
    assert r.node.safety.implausible == {}
    assert r.node.state is ControllerState.TRACKING  # recover_frames = 5 valid frames after it


def test_other_transport_faults_keep_the_jump_check(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True)
    for k in range(6):
        r.position(k, *_xy(k))
    r.node._on_transport_fault("tx_full", OSError("tx_full"))
    assert r.node.safety.transport_faults["tx_full"] == 1
    r.position(6, 5.0, 2.0)
    assert r.node.safety.implausible == {"jump": 1}


def test_an_error_frame_is_a_transport_fault_at_its_event_time(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False, safety=SafetyParams(fault_burst=2))
    for k in range(3):
        r.position(k, *_xy(k), at=k * PERIOD)
    for t in (0.021, 0.024):
        r.clock.t = t
        err = can.Message(is_error_frame=True, timestamp=t)
        r.node.handle(err)
    assert r.node.safety.transport_faults["error_frame"] == 2
    stop = r.node.safety.transitions[-1]
    assert stop.to_state is ControllerState.SAFE_STOP and stop.t == pytest.approx(0.024)
    assert r.node.position_rejected == 0 and r.node.other_frames == 0


def test_other_frames_are_counted(rig: Callable[..., Rig]) -> None:
    from hilbridge.codec import DriveStatusFrame, DriveUnit

    r = rig(lockstep=True)
    status = r.robot.encode(
        DriveStatusFrame(DriveUnit.FL, 0.0, 0.0, True, False, False, False)
    ).message
    r.node.handle(status)
    r.node.handle(status)
    assert r.node.other_frames == 2 and r.node.position_rejected == 0


def test_the_history_holds_each_tick_as_acted_on(rig: Callable[..., Rig]) -> None:
    """Every row read back (:attr:`ControllerNode.ticks`) is the tick's output, state,
    action and measurement, a stop on a position frame included (not saturated)."""
    r = rig(lockstep=True)
    outs, states, meas = [], [], []
    path = [_xy(k) for k in range(6)] + [(5.0, 2.0), (5.0, 2.0)]  # a jump: stop
    for k, (x, y) in enumerate(path):
        r.position(k, x, y)
        outs.append(r.node.last_out)
        states.append(int(r.node.state))
        meas.append((x, y))
    ticks = r.node.ticks
    assert [t.out for t in ticks] == outs
    assert [t.state for t in ticks] == states
    assert [t.action for t in ticks] == ["track"] * 6 + ["stop", "stop"]
    got = [c for t in ticks for c in (t.x_meas, t.y_meas)]
    assert got == pytest.approx([c for xy in meas for c in xy], abs=1e-3)
    assert {o.saturated for o in outs} == {True, False}  # (both kinds of row checked)


# -- run(): why it ends ----------------------------------------------------------------------


class Notes:
    """A notifier that records what the node tells systemd."""

    watchdog_interval = None

    def __init__(self) -> None:
        self.said: list[tuple[str, ...]] = []

    def ready(self) -> None:
        self.said.append(("ready",))

    def status(self, text: str) -> None:
        self.said.append(("status", text))

    def stopping(self) -> None:
        self.said.append(("stopping",))

    def watchdog(self) -> None:
        self.said.append(("watchdog",))


STEP = 1 / 16  # s of node clock per poll (a binary fraction: sums are exact)


def _scripted_polls(
    r: Rig, monkeypatch: pytest.MonkeyPatch, *, frames: bool, limit: int = 40
) -> list[str | None]:
    """Replace poll(): each one lets STEP pass on the node clock and (``frames``) hands the
    node the next position frame. After ``limit`` polls it sets the stop event (a run that
    does not end otherwise ends as "stop"). Returns ``stopped_by`` as seen in each poll."""
    seen: list[str | None] = []
    node = r.node

    def poll(timeout: float | None = None) -> bool:
        assert timeout == 0.1  # the loop wakes at least every 0.1 s to see the stop event
        seen.append(node.stopped_by)
        r.clock.t += STEP
        if frames:
            k = len(seen) - 1
            r.position(k, *_xy(k))
        if len(seen) >= limit:
            assert node._stop is not None
            node._stop.set()
        return frames

    monkeypatch.setattr(node, "poll", poll)
    return seen


def test_lockstep_run_ends_at_the_sensor_time_of_duration(
    rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    r = rig(lockstep=True)
    seen = _scripted_polls(r, monkeypatch, frames=True)
    out = r.node.run(duration=0.05)  # 5 periods: ends once k * period >= 0.05
    assert r.node.k == 5 and len(seen) == 6
    assert out["stopped_by"] == "duration" == r.node.stopped_by
    assert out["ticks"] == 6 and out["sensor_time_s"] == pytest.approx(0.05)


def test_lockstep_run_ends_after_duration_of_silence(
    rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    """No position frame for ``duration`` of wall time: a robot that never came."""
    r = rig(lockstep=True)
    r.clock.t = 100.0
    seen = _scripted_polls(r, monkeypatch, frames=False)
    out = r.node.run(duration=0.25)
    assert len(seen) == 4 and r.clock.t == 100.25  # 4 * STEP, exactly
    assert out["stopped_by"] == "duration"


def test_real_time_run_ends_after_duration_of_wall_time(
    rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    r = rig(lockstep=False)
    r.clock.t = 100.0
    seen = _scripted_polls(r, monkeypatch, frames=False)
    out = r.node.run(duration=0.25)
    assert len(seen) == 4 and r.clock.t == 100.25
    assert out["stopped_by"] == "duration"


def test_run_ends_after_max_ticks_positions(
    rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    r = rig(lockstep=True)
    seen = _scripted_polls(r, monkeypatch, frames=True)
    out = r.node.run(max_ticks=3)
    assert len(seen) == 3 and r.node.k == 2
    assert out["stopped_by"] == "max_ticks" and out["ticks"] == 3


def test_run_ends_on_the_stop_event_and_says_so(
    rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Only the stop event ends it (a "stop"); ``stopped_by`` is None while running, also
    on a second run; the exit brake follows."""
    r = rig(lockstep=True)
    seen = _scripted_polls(r, monkeypatch, frames=True, limit=3)
    out = r.node.run()
    assert out["stopped_by"] == "stop" and len(seen) == 3
    assert seen == [None, None, None]
    n = len(r.sent)
    seen.clear()
    assert r.node._stop is not None
    r.node._stop.clear()
    r.node.run(r.node._stop)
    assert seen == [None, None, None] and r.node.stopped_by == "stop"
    assert len(r.sent) > n


def test_run_tells_systemd_ready_waiting_and_stopping(
    rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    notes = Notes()
    r = rig(lockstep=True, notifier=notes)
    _scripted_polls(r, monkeypatch, frames=False, limit=1)
    r.node.run()
    assert notes.said == [("ready",), ("status", "waiting for position frames"), ("stopping",)]


def test_a_run_being_stopped_makes_no_timer_tick(rig: Callable[..., Rig]) -> None:
    """The stop event set while poll() waits: the run is ending, not the sensor: no tick
    (no degraded state, no coast or stop commands from the timer)."""
    r = rig(lockstep=False)
    stop = __import__("threading").Event()

    def recv(timeout: float | None = None) -> None:
        stop.set()
        return None

    r.node.endpoint.recv_message = recv  # type: ignore[method-assign]
    out = r.node.run(stop)
    assert out["stopped_by"] == "stop"
    assert r.node.timer_ticks == 0 and r.sent == []


@pytest.mark.parametrize("duration", [math.nan])
def test_a_nan_duration_is_refused_with_its_field(rig: Callable[..., Rig], duration: float) -> None:
    r = rig(lockstep=True)
    with pytest.raises(ValueError) as info:
        r.node.run(duration=duration)
    assert str(info.value) == "duration: must be a number of seconds or None, got nan"


# -- real time: event times from the bus timestamps ------------------------------------------

TS0 = 1000.0  # the bus's clock at the node clock's 0 (another epoch: wall time)


def _stamped(r: Rig, k: int, ts: float, now: float, **handle_kw: Any) -> None:
    """Position frame ``k``, stamped ``ts`` by the bus, read at node clock ``now``."""
    r.clock.t = now
    msg = r.robot.encode(PositionFrame(*_xy(k)), counter=k % 16).message
    msg.timestamp = ts
    r.node.handle(msg, **handle_kw)


def test_a_paused_controller_sees_when_each_frame_arrived(rig: Callable[..., Rig]) -> None:
    """Frames 3..6 arrive on time but are read together, 4 periods late: their event
    times are their bus timestamps (no stale sensor, no timer tick), mapped onto the
    node's clock; the reading lag may creep up by 1e-3 s per s only."""
    r = rig(lockstep=False, timestamps=True)
    for k in range(3):
        _stamped(r, k, TS0 + k * PERIOD, k * PERIOD)
    for k in range(3, 7):
        _stamped(r, k, TS0 + k * PERIOD, 0.1)
    node = r.node
    assert node.state is ControllerState.TRACKING and len(node.safety.transitions) == 1
    assert [t.t for t in node.ticks] == pytest.approx([k * PERIOD for k in range(7)])
    deadline = 6 * PERIOD + 1.5 * PERIOD * (1 + 1e-6)
    assert node._deadline == pytest.approx(deadline, abs=1e-12)
    lag = 1e-3 * (0.1 - 2 * PERIOD)  # crept up since the last on-time frame (read at 0.02)
    assert node._lag == pytest.approx(lag, abs=1e-12)
    assert node.next_timer == pytest.approx(deadline + lag + 2e-4, abs=1e-12)
    # a tick at that deadline: its safety time is the deadline, not the node clock
    r.clock.t = node.next_timer
    node.on_timer()
    assert node.ticks[-1].action == "coast"
    assert node.safety.transitions[-1].t == pytest.approx(deadline, abs=1e-12)


def test_the_lag_follows_a_bus_clock_that_runs_fast_at_once(rig: Callable[..., Rig]) -> None:
    """A frame read sooner than the lag says (the bus clock gained): the lag drops to it."""
    r = rig(lockstep=False, timestamps=True)
    _stamped(r, 0, TS0, 0.0)
    _stamped(r, 1, TS0 + PERIOD + 0.002, PERIOD)  # stamped 2 ms "later" than read
    assert r.node._lag == pytest.approx(-0.002, abs=1e-12)
    assert r.node.ticks[-1].t == PERIOD  # (the sensor index comes from the counter)
    assert r.node._deadline == pytest.approx(PERIOD + 0.002 + 0.015 * (1 + 1e-6), abs=1e-12)


def test_the_lag_allowance_never_goes_negative(rig: Callable[..., Rig]) -> None:
    """A frame read at an earlier node time than the last one (a clock stepped back) with
    a larger lag: the allowance is 0, not negative (the lag stays)."""
    r = rig(lockstep=False, timestamps=True)
    _stamped(r, 0, TS0, 1.0)
    _stamped(r, 1, TS0 - 0.5, 0.9)  # lag 0.4 > 0; allowance 1e-3 * max(0.9 - 1.0, 0) = 0
    assert r.node._lag == 0.0


@pytest.mark.parametrize("ts", [0.0, math.inf, math.nan])
def test_a_frame_without_a_usable_timestamp_is_timed_by_the_node_clock(
    rig: Callable[..., Rig], ts: float
) -> None:
    r = rig(lockstep=False, timestamps=True)
    _stamped(r, 0, TS0, 0.0)
    _stamped(r, 1, TS0 + PERIOD, PERIOD + 0.003)  # lag 3 ms: 1e-3 * 13 ms allowed
    lag = r.node._lag
    assert lag == pytest.approx(1e-3 * (PERIOD + 0.003), abs=1e-12)
    _stamped(r, 2, ts, 0.05)  # no timestamp: node clock 0.05 minus the lag
    assert r.node._deadline == pytest.approx(0.05 - lag + 0.015 * (1 + 1e-6), abs=1e-12)
    assert r.node._lag == lag  # unchanged


def test_without_timestamps_the_node_clock_times_the_frames(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False, timestamps=False)
    _stamped(r, 0, TS0, 0.0)
    _stamped(r, 1, TS0 + PERIOD, 0.5)
    assert r.node._lag == math.inf
    assert r.node._deadline == pytest.approx(0.5 + 0.015 * (1 + 1e-6), abs=1e-12)
    assert r.node.next_timer == pytest.approx(0.5 + 0.015 * (1 + 1e-6) + 2e-4, abs=1e-12)


def test_a_frame_after_its_deadline_comes_after_the_timers_tick(rig: Callable[..., Rig]) -> None:
    """handle(timer_first=None), what poll() and the re-run do: a frame whose event time
    is at or after the deadline was preceded by the timer's tick (a coast)."""
    r = rig(lockstep=False, timestamps=True)
    for k in range(3):
        _stamped(r, k, TS0 + k * PERIOD, k * PERIOD)
    deadline = r.node._deadline
    assert deadline is not None
    _stamped(r, 3, TS0 + deadline, 0.2, timer_first=None)  # at the deadline exactly
    assert [t.action for t in r.node.ticks][3:] == ["coast"]  # k = 3 coasted: frame 3 late
    assert r.node.late_frames == 1 and r.node.timer_ticks == 1


def test_a_frame_before_its_deadline_needs_no_tick(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False, timestamps=True)
    for k in range(3):
        _stamped(r, k, TS0 + k * PERIOD, k * PERIOD)
    deadline = r.node._deadline
    assert deadline is not None
    _stamped(r, 3, TS0 + deadline - 1e-6, 0.2, timer_first=None)
    assert [t.action for t in r.node.ticks][3:] == ["track"] and r.node.timer_ticks == 0


@pytest.mark.parametrize("first", [True, False])
def test_timer_first_forces_or_forbids_the_tick(rig: Callable[..., Rig], first: bool) -> None:
    r = rig(lockstep=False, timestamps=True)
    for k in range(3):
        _stamped(r, k, TS0 + k * PERIOD, k * PERIOD)
    _stamped(r, 4, TS0 + 4 * PERIOD, 4 * PERIOD, timer_first=first)
    assert r.node.timer_ticks == int(first)
    assert [t.action for t in r.node.ticks][3:] == (["coast", "track"] if first else ["track"])


def test_timer_first_before_any_position_makes_no_tick(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False, timestamps=True)
    _stamped(r, 0, TS0, 0.0, timer_first=True)  # no deadline yet: nothing was due
    assert r.node.timer_ticks == 0 and [t.action for t in r.node.ticks] == ["track"]


# -- poll(): the timer ---------------------------------------------------------------------------


def test_poll_makes_the_init_heartbeat_every_100_ms(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False)
    for t in (0.0, 0.05, 0.0999, 0.1, 0.15, 0.2):
        r.clock.t = t
        assert r.node.poll(0.0) is False
    beats = r.of(HeartbeatFrame)
    assert len(beats) == 3 and r.node.timer_ticks == 3
    assert r.node.next_timer == pytest.approx(0.3)


def test_poll_ticks_at_the_deadline_then_every_period(
    rig: Callable[..., Rig], make_bus: Callable[[], can.BusABC]
) -> None:
    r = rig(lockstep=False, timestamps=False)
    for k in range(3):
        r.position(k, *_xy(k), at=k * PERIOD)
    first = r.node.next_timer
    assert first == pytest.approx(2 * PERIOD + 0.015 * (1 + 1e-6) + 2e-4)
    r.clock.t = first - 1e-6
    r.node.poll(0.0)
    assert r.node.timer_ticks == 0
    r.clock.t = first
    r.node.poll(0.0)
    assert r.node.timer_ticks == 1 and r.node.ticks[-1].action == "coast"
    assert r.node.next_timer == pytest.approx(first + PERIOD)


def test_poll_hands_a_queued_frame_to_handle(
    rig: Callable[..., Rig], make_bus: Callable[[], can.BusABC]
) -> None:
    r = rig(lockstep=True)
    sender = make_bus()
    sender.send(r.robot.encode(PositionFrame(*_xy(0))).message)
    assert r.node.poll(1.0) is True
    assert r.node.k == 0 and len(r.of(WheelCommandFrame)) == 4
    assert r.node.poll(0.0) is False


def test_lockstep_timer_is_due_lockstep_timeout_after_the_last_frame(
    rig: Callable[..., Rig],
) -> None:
    r = rig(lockstep=True, lockstep_timeout=0.3)
    r.position(0, *_xy(0), at=5.0)
    assert r.node.next_timer == pytest.approx(5.3)
    r.clock.t = 5.2999
    r.node.poll(0.0)
    assert r.node.timer_ticks == 0
    r.clock.t = 5.3
    r.node.poll(0.0)
    assert r.node.timer_ticks == 1 and r.node.state is ControllerState.SAFE_STOP
    assert r.node.next_timer == pytest.approx(5.6)  # the next one from this tick


def test_reopens_are_the_buses(make_bus: Callable[[], can.BusABC]) -> None:
    """A ReopeningBus counts its reopens; the node reports them (0 for other buses)."""
    bus = make_bus()
    node = ControllerNode(bus, notifier=SystemdNotifier(None))
    assert node.reopens == 0
    bus.reopens = 3  # type: ignore[attr-defined]  # what transport.ReopeningBus keeps
    assert node.reopens == 3 and node.summary()["reopens"] == 3


def test_a_rejected_position_frame_is_timed_by_its_bus_timestamp(rig: Callable[..., Rig]) -> None:
    """Real time: a corrupt position frame read late degrades the monitor at the time it
    arrived (its event time), not when it was read."""
    r = rig(lockstep=False, timestamps=True)
    for k in range(3):
        _stamped(r, k, TS0 + k * PERIOD, k * PERIOD)
    good = r.robot.encode(PositionFrame(*_xy(3)), counter=3).message
    bad = can.Message(
        arbitration_id=good.arbitration_id,
        data=bytes([good.data[0] ^ 1]) + good.data[1:],
        timestamp=TS0 + 3 * PERIOD,
    )
    r.clock.t = 0.05  # read 20 ms late
    r.node.handle(bad)
    assert r.node.position_rejected == 1
    tr = r.node.safety.transitions[-1]
    assert (tr.to_state, tr.reason) == (ControllerState.DEGRADED, "position rejected")
    assert tr.t == pytest.approx(3 * PERIOD, abs=1e-12)


def test_a_sensor_back_from_a_silence_it_did_not_count(rig: Callable[..., Rig]) -> None:
    """Real time: the sensor was silent 5 periods but its counter did not count them (10
    follows 9). The first frame after it keeps its index; the second confirms the slip and
    k moves on by the 5 whole periods the frames keep arriving late (design.md)."""
    r = rig(lockstep=False, timestamps=True)
    for k in range(10):
        _stamped(r, k, TS0 + k * PERIOD, k * PERIOD)
    for j, k in enumerate((10, 11, 12)):
        _stamped(r, k, TS0 + (15 + j) * PERIOD, (15 + j) * PERIOD)
    assert [round(t.t / PERIOD, 9) for t in r.node.ticks][9:] == [9, 10, 16, 17]
    assert r.node.k == 17 and r.node.k_core == 17


def test_a_frame_that_came_in_as_the_wait_ended_is_handled(
    rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Real time, after the first position: a receive that timed out is tried once more
    without waiting (a frame may have arrived as the wait ended): handled, no timer tick."""
    r = rig(lockstep=False, timestamps=False)
    r.position(0, *_xy(0), at=0.0)
    late = r.robot.encode(PositionFrame(*_xy(1)), counter=1).message
    answers: list[can.Message | None] = [None, late]
    waits: list[float | None] = []

    def recv(timeout: float | None = None) -> can.Message | None:
        waits.append(timeout)
        return answers.pop(0) if answers else None

    monkeypatch.setattr(r.node.endpoint, "recv_message", recv)
    r.clock.t = PERIOD
    assert r.node.poll(0.05) is True
    assert waits[1] == 0.0 and r.node.k == 1 and r.node.timer_ticks == 0


def test_latency_is_recorded_per_position_tick_and_quiet_gc_after_every_tick(
    rig: Callable[..., Rig],
) -> None:
    """Latency: from the position frame's reception to the last command sent, one sample
    per position tick (a timer tick has no frame to measure from); the garbage
    collector's quiet point after every tick's frames."""
    import time

    class Gc:
        calls = 0

        def quiet_point(self) -> None:
            Gc.calls += 1

    r = rig(lockstep=False, quiet_gc=Gc(), budget=math.inf)  # (no timing judged here)
    for k in range(4):
        r.clock.t = k * PERIOD
        msg = r.robot.encode(PositionFrame(*_xy(k)), counter=k).message
        before = time.perf_counter()
        r.node.handle(msg, t_rx=before)
        assert 0.0 <= r.node.stats.last <= time.perf_counter() - before
    r.clock.t = 3 * PERIOD + 1.6 * PERIOD
    r.node.on_timer()
    assert r.node.stats.count == 4
    assert Gc.calls == 5


def test_summary_before_any_position(rig: Callable[..., Rig]) -> None:
    s = rig(lockstep=True).node.summary()
    assert s["sensor_time_s"] == 0.0 and s["state"] == "INIT" and s["ticks"] == 0
    assert s["transitions"] == [] and s["safe_stops"] == 0


def test_summary_lists_the_last_50_transitions(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=True)
    k = 0
    for _ in range(30):  # a valid frame (TRACKING), then one without a fix (DEGRADED)
        r.position(k, *_xy(k))
        r.position(k + 1, *_xy(k + 1), valid=False)
        k += 2
    trs = r.node.safety.transitions
    assert len(trs) == 60
    listed = r.node.summary()["transitions"]
    assert listed == [
        {"t": tr.t, "from": tr.from_state.name, "to": tr.to_state.name, "reason": tr.reason}
        for tr in trs[-50:]
    ]


class Kicks:
    """A notifier that records systemd watchdog kicks (WATCHDOG_USEC = 2 s)."""

    watchdog_interval = 2.0

    def __init__(self, clock: ManualClock) -> None:
        self.clock = clock
        self.at: list[float] = []

    def ready(self) -> None: ...
    def status(self, text: str) -> None: ...
    def stopping(self) -> None: ...

    def watchdog(self) -> None:
        self.at.append(self.clock.t)


def test_watchdog_kicked_every_half_interval(make_bus: Callable[[], can.BusABC]) -> None:
    clock = ManualClock(100.0)
    kicks = Kicks(clock)
    node = ControllerNode(make_bus(), notifier=kicks, clock=clock)
    for i in range(13):
        clock.t = 100.0 + 0.25 * i
        node.poll(0.0)
    assert kicks.at == [100.0, 101.0, 102.0, 103.0]  # at exactly half the interval


def test_a_notifier_without_a_watchdog_is_never_kicked(make_bus: Callable[[], can.BusABC]) -> None:
    class Plain:
        def ready(self) -> None: ...
        def status(self, text: str) -> None: ...
        def stopping(self) -> None: ...

    clock = ManualClock(0.0)
    node = ControllerNode(make_bus(), notifier=Plain(), clock=clock)
    for i in range(3):
        clock.t = 0.5 * i
        assert node.poll(0.0) is False


def test_poll_waits_at_most_its_timeout_else_until_the_timer(
    rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    r = rig(lockstep=False, timestamps=False)
    r.position(0, *_xy(0), at=0.0)
    waits: list[float | None] = []
    monkeypatch.setattr(r.node.endpoint, "recv_message", lambda t=None: waits.append(t))
    due = r.node.next_timer
    r.node.poll(0.005)
    r.node.poll(None)
    r.node.poll(1.0)
    assert waits[0::2] == [0.005, pytest.approx(due), pytest.approx(due)]
    assert waits[1::2] == [0.0, 0.0, 0.0]  # (each time one more look, without waiting)


def test_a_timer_exactly_one_and_a_half_periods_late_takes_the_later_deadline(
    rig: Callable[..., Rig],
) -> None:
    """The boundary of "the last deadline more than half a period before now": woken 1.5
    periods after a deadline, the tick is the next one's (binary fractions: exact)."""
    r = rig(lockstep=False, params=ControllerParams(rate_hz=64.0))
    p = 1 / 64
    for k in range(3):
        r.position(k, *_xy(k), at=k * p)
    r.node._deadline = 1.0  # (a deadline on a binary fraction)
    r.node.on_timer(1.0 + 1.5 * p)
    assert r.node._deadline == 1.0 + 2 * p
    assert r.node.safety.transitions[-1].t == 1.0 + p


def test_poll_on_a_dead_bus_waits_a_bounded_time_and_reports_no_message(
    rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The bus failed: poll neither spins nor blocks for ever: it waits its timeout (at most
    a period), on the run's stop event when there is one, and processed no message."""
    import threading

    import hilbridge.nodes.controller as controller_module

    r = rig(lockstep=False)
    r.node.endpoint.down = True  # (what a failed receive sets)
    monkeypatch.setattr(r.node.endpoint, "recv_message", lambda t=None: None)
    slept: list[float] = []
    monkeypatch.setattr(controller_module.time, "sleep", slept.append)
    r.node._next_timer = 10.0  # (the INIT timer far away)
    assert r.node.poll(0.003) is False
    assert r.node.poll(None) is False
    assert slept == [0.003, PERIOD]

    class Stop(threading.Event):
        waited: list[float | None] = []

        def wait(self, timeout: float | None = None) -> bool:
            Stop.waited.append(timeout)
            return False

    r.node._stop = Stop()
    assert r.node.poll(0.004) is False
    assert r.node.poll(None) is False
    assert Stop.waited == [0.004, PERIOD] and slept == [0.003, PERIOD]


def test_poll_makes_the_timers_tick_before_a_frame_that_came_after_its_deadline(
    rig: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    r = rig(lockstep=False, timestamps=True)
    for k in range(3):
        _stamped(r, k, TS0 + k * PERIOD, k * PERIOD)
    deadline = r.node._deadline
    assert deadline is not None
    late = r.robot.encode(PositionFrame(*_xy(4)), counter=4).message
    late.timestamp = TS0 + deadline + 0.001
    queue = [late]
    monkeypatch.setattr(
        r.node.endpoint, "recv_message", lambda t=None: queue.pop() if queue else None
    )
    r.clock.t = deadline - 0.001  # read before the timer's wake-up: poll decides by event time
    assert r.node.poll(0.0) is True
    assert [t.action for t in r.node.ticks][3:] == ["coast", "track"]
    assert r.node.timer_ticks == 1


def test_a_counter_wrap_is_unwrapped_by_the_time_between_the_frames(
    rig: Callable[..., Rig],
) -> None:
    """Real time: 20 frames lost (the counter wrapped: 5 -> 10 is 5 or 21 periods); the
    21 periods between the frames' timestamps say which: k = 26."""
    r = rig(
        lockstep=False, timestamps=True, safety=SafetyParams(stale_periods=30, coast_periods=30)
    )
    for k in range(6):
        _stamped(r, k, TS0 + k * PERIOD, k * PERIOD)
    _stamped(r, 26, TS0 + 26 * PERIOD, 26 * PERIOD)
    assert r.node.k == 26 and r.node.ticks[-1].t == pytest.approx(26 * PERIOD)
    _stamped(r, 27, TS0 + 27 * PERIOD, 27 * PERIOD)
    assert r.node.k == 27


def test_on_position_without_an_event_time_uses_the_node_clock(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False)
    for k in range(3):
        r.clock.t = 5.0 + k * PERIOD
        r.node.on_position(PositionFrame(*_xy(k), counter=k), t_rx=0.0)
    assert r.node.k == 2 and r.node.safety.transitions[0].t == 5.0
    assert r.node._last_event == pytest.approx(5.0 + 2 * PERIOD)


def test_no_frame_lost_is_a_reach_of_one_period(rig: Callable[..., Rig]) -> None:
    """The jump check's reach is (1 + lost) periods at max_speed: 4 cm without a loss, so
    a 6 cm step is a jump (clear of any rounding)."""
    sp = SafetyParams(stale_periods=10, coast_periods=10, max_speed=4.0, jump_margin=0.0)
    r = rig(lockstep=True, safety=sp)
    for k in range(3):
        r.position(k, 3.0 + 0.03 * k, 1.0)
    r.position(3, 3.06 + 0.06, 1.0)
    assert r.node.safety.implausible == {"jump": 1}
