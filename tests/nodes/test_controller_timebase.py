"""The controller node's time base, pinned to design.md ("Controller time base"): issue 16.

``t`` given to the core is ``k / rate`` with ``k`` advancing by ``1 + lost`` per accepted
position frame, ``lost`` from the E2E counter; a frame for a period the timer has already
coasted over is dropped and counted; the jump check is told how many frames were lost.
The node is driven frame by frame through :meth:`ControllerNode.handle` with a clock the
test sets, so every expected value is exact.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import can
import pytest

from hilbridge.codec import Codec, PositionFrame
from hilbridge.core.params import ControllerParams
from hilbridge.core.pipeline import ControllerCore
from hilbridge.core.safety import ControllerState, SafetyParams
from hilbridge.nodes.controller import ControllerNode
from hilbridge.sdnotify import SystemdNotifier
from hilbridge.timing import ManualClock

PERIOD = 0.01


class Rig:
    """A controller node, the robot's codec to encode its input, and what it sent."""

    def __init__(
        self, bus: can.BusABC, *, lockstep: bool, safety: SafetyParams | None = None
    ) -> None:
        self.clock = ManualClock()
        self.sent: list[can.Message] = []
        self.node = ControllerNode(
            bus,
            ControllerParams(),
            safety,
            lockstep=lockstep,
            record=True,
            listeners=[self._listen],
            notifier=SystemdNotifier(None),
            clock=self.clock,
        )
        self.robot = Codec()
        self.commands = frozenset(self.node.codec.command_ids.values())

    def _listen(self, msg: can.Message) -> None:
        if msg.arbitration_id in self.commands:
            self.sent.append(msg)

    def position(self, counter: int, x: float, y: float, at: float | None = None) -> None:
        """The robot's position frame with E2E counter ``counter``, received at ``at``."""
        if at is not None:
            self.clock.t = at
        msg = self.robot.encode(PositionFrame(x, y), counter=counter % 16).message
        self.node.handle(msg)

    @property
    def times(self) -> list[float]:
        return [tick.t for tick in self.node.ticks]


@pytest.fixture
def rig(make_bus: Callable[[], can.BusABC]) -> Iterator[Callable[..., Rig]]:
    def make(**kw: object) -> Rig:
        return Rig(make_bus(), **kw)  # type: ignore[arg-type]

    yield make


def _xy(k: int) -> tuple[float, float]:
    """A plausible path near the paper's start (3, 1): 1 cm per period."""
    return 3.0 + 0.01 * k, 1.0 - 0.005 * k


# -- 2. the time index after lost frames -------------------------------------------------


@pytest.mark.parametrize("lockstep", [True, False])
def test_time_index_advances_by_one_plus_lost(rig: Callable[..., Rig], lockstep: bool) -> None:
    """Counters 0 1 2 4 5 7 (frames 3 and 6 lost): the core runs at k = 0 1 2 4 5 7."""
    r = rig(lockstep=lockstep)
    ks = [0, 1, 2, 4, 5, 7, 8]
    for k in ks:
        r.position(k, *_xy(k), at=k * PERIOD)
    assert r.node.k == 8 and r.node.k_core == 8
    assert r.times == [k * PERIOD for k in ks]
    assert r.node.codec.lost_frames == 2
    assert len(r.sent) == 4 * len(ks)
    # a bare core stepped at k * period with the decoded positions gives the same outputs
    core = ControllerCore(ControllerParams())
    want = [
        core.step(k * PERIOD, t.x_meas, t.y_meas) for k, t in zip(ks, r.node.ticks, strict=True)
    ]
    assert [tick.out for tick in r.node.ticks] == want
    got_xy = [c for t in r.node.ticks for c in (t.x_meas, t.y_meas)]
    assert got_xy == pytest.approx([c for k in ks for c in _xy(k)], abs=1e-3)
    summary = r.node.summary()
    assert summary["sensor_time_s"] == pytest.approx(8 * PERIOD)
    assert summary["ticks"] == len(ks) and summary["late_frames"] == 0


def test_time_index_across_the_counter_wrap(rig: Callable[..., Rig]) -> None:
    """Counters ... 14 15 1 (0 lost across the wrap): k advances by 2 at the wrap."""
    r = rig(lockstep=True)
    ks = [*range(13), 14, 15, 17, 18]  # frames 13 and 16 (counter 0) lost
    for k in ks:
        r.position(k, *_xy(k))
    assert r.times == [k * PERIOD for k in ks]
    assert r.node.state is ControllerState.TRACKING


def test_lockstep_safety_clock_is_sensor_time(rig: Callable[..., Rig]) -> None:
    """In lockstep the monitor sees k * period, whatever the wall clock says."""
    r = rig(lockstep=True)
    for k in (0, 1, 2):
        r.position(k, *_xy(k), at=100.0 + 7 * k)  # a wall clock far from sensor time
    r.position(6, *_xy(6), at=100.5)  # 3 lost: 4 periods since k = 2 -> stale
    stop = r.node.safety.transitions[-1]
    assert stop.to_state is ControllerState.SAFE_STOP
    assert stop.t == pytest.approx(6 * PERIOD)
    assert stop.reason.startswith("sensor stale: 40.0 ms")


# -- 4. a late frame for a coasted period is dropped and counted --------------------------


def test_late_frame_for_a_coasted_period_is_dropped(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False)
    for k in (0, 1, 2):
        r.position(k, *_xy(k), at=k * PERIOD)
    assert len(r.sent) == 12
    # frame 3 is late: the timer ticks (1.5 periods after frame 2) and coasts over k = 3
    r.clock.t = 2 * PERIOD + 1.6 * PERIOD
    r.node.on_timer()
    assert r.node.state is ControllerState.DEGRADED
    assert r.times == [0.0, PERIOD, 2 * PERIOD, 3 * PERIOD]
    assert [tick.action for tick in r.node.ticks] == ["track"] * 3 + ["coast"]
    assert len(r.sent) == 16
    # then frame 3 arrives: too late to use, no tick, no commands
    r.position(3, *_xy(3), at=3.7 * PERIOD)
    assert r.node.late_frames == 1
    assert len(r.sent) == 16 and len(r.node.ticks) == 4
    assert r.node.k == 3 and r.node.k_core == 3
    # frame 4 is on time again and tracks at k = 4
    r.position(4, *_xy(4), at=4 * PERIOD)
    assert r.times[-1] == 4 * PERIOD and r.node.ticks[-1].action == "track"
    assert len(r.sent) == 20 and r.node.late_frames == 1
    assert r.node.summary()["late_frames"] == 1
    assert r.node.state is ControllerState.TRACKING


def test_timer_coasts_one_period_ahead_then_holds_when_stopped(rig: Callable[..., Rig]) -> None:
    r = rig(lockstep=False)
    for k in (0, 1, 2):
        r.position(k, *_xy(k), at=k * PERIOD)
    r.clock.t = 3.6 * PERIOD
    r.node.on_timer()  # coast k = 3
    r.clock.t = 4.6 * PERIOD
    r.node.on_timer()  # coast k = 4
    r.clock.t = 5.6 * PERIOD  # 3.6 periods since the last frame: stale -> stop
    r.node.on_timer()
    assert [tick.action for tick in r.node.ticks][3:] == ["coast", "coast", "stop"]
    assert r.times[3:] == [3 * PERIOD, 4 * PERIOD, 4 * PERIOD]  # a stop holds the time
    assert r.node.state is ControllerState.SAFE_STOP
    assert r.node.timer_ticks == 3
    # brake on the stop tick only
    brakes = [r.node.codec.decode(m) for m in r.sent[-4:]]
    assert all(f.brake and f.speed == 0.0 for f in brakes)  # type: ignore[union-attr]
    assert len(brakes) == 4


# -- 5. the jump check is told how many frames were lost ---------------------------------


def test_jump_check_gets_the_lost_count(rig: Callable[..., Rig]) -> None:
    """After 3 lost frames the robot may have moved 4 periods' worth (no margin here)."""
    sp = SafetyParams(stale_periods=10, coast_periods=10, max_speed=4.0, jump_margin=0.0)
    r = rig(lockstep=True, safety=sp)
    for k in (0, 1, 2):
        r.position(k, 3.0 + 0.03 * k, 1.0)  # 3 cm per period: within 4 cm
    # counter 6: 3 lost; 12 cm in 4 periods is within 4 m/s * 4 * 10 ms = 16 cm
    r.position(6, 3.06 + 0.12, 1.0)
    assert r.node.safety.implausible == {}
    assert r.node.state is ControllerState.TRACKING
    # counter 7: no loss; another 12 cm in one period is a jump
    r.position(7, 3.18 + 0.12, 1.0)
    assert r.node.safety.implausible == {"jump": 1}
    assert r.node.state is ControllerState.SAFE_STOP
