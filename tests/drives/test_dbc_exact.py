"""The ``dbc`` backend field by field (issue 16): its bus plan read from dbc/hilbridge.dbc by
cantools, its feedback states, its defaults (no brake unless asked, straight wheels before
the first command), its own saturation count."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import can
import cantools
import pytest

from hilbridge.codec import Codec, DriveStatusFrame, DriveUnit, WheelCommandFrame
from hilbridge.core.drive import DriveParams, DriveUnitModel
from hilbridge.drives.base import Traffic
from hilbridge.drives.config import DrivesConfig
from hilbridge.drives.dbc import DbcDrives, DbcTwin

DBC = Path(__file__).resolve().parents[2] / "dbc" / "hilbridge.dbc"


def _decoded(sent: list[can.Message]) -> list[WheelCommandFrame]:
    robot = Codec()
    robot.reset_counters()
    frames = [robot.decode(m) for m in sent]
    assert all(isinstance(f, WheelCommandFrame) for f in frames), frames
    return frames  # type: ignore[return-value]


def test_traffic_is_the_dbcs_drive_frames() -> None:
    db = cantools.database.load_file(str(DBC), strict=True)
    want = []
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        if m.name.startswith(("WheelCmd_", "DriveStatus_")):
            attrs = m.dbc.attributes
            divider = int(attrs["HilTickDivider"].value) if "HilTickDivider" in attrs else 0
            cycle = m.cycle_time or 0
            want.append(Traffic(m.name, m.frame_id, m.length, cycle, divider, m.is_extended_frame))
    assert len(want) == 8 and {t.frame_id for t in want} == {
        *range(0x101, 0x105),
        *range(0x120, 0x124),
    }
    d = DbcDrives(DrivesConfig(), lambda m: None)
    assert d.traffic(100.0) == want
    assert [t.cycle_time_ms for t in want] == [10] * 4 + [20] * 4  # the DBC's GenMsgCycleTime


def test_config_and_handle() -> None:
    cfg = DrivesConfig()
    codec = Codec()
    for d in (DbcDrives(cfg, lambda m: None), DbcDrives.for_node(cfg, lambda m: None, codec)):
        assert d.config is cfg
        # nothing of ours to take: DriveStatus frames are the node's codec's (observe)
        msg = can.Message(arbitration_id=0x120, data=bytes(5), is_extended_id=False)
        assert d.handle(msg, 0.0) is False
    assert DbcDrives.for_node(cfg, lambda m: None, codec).codec is codec  # type: ignore[attr-defined]


def test_no_brake_unless_asked_and_straight_wheels_before_any_command() -> None:
    sent: list[can.Message] = []
    d = DbcDrives(DrivesConfig(), sent.append)
    d.quick_stop(0.0)  # before any command: speed 0, brake, wheels straight (0 rad)
    assert [(f.speed, f.angle, f.brake) for f in _decoded(sent)] == [(0.0, 0.0, True)] * 4
    sent.clear()
    d.command(0.01, [(0.5, 0.25)] * 4)  # brake not given: released
    assert [(f.speed, f.angle, f.brake) for f in _decoded(sent)] == [(0.5, 0.25, False)] * 4


def test_saturation_counted_without_a_node_counter() -> None:
    sent: list[can.Message] = []
    d = DbcDrives(DrivesConfig(), sent.append)
    d.command(0.0, [(99.0, 0.0), (0.0, 0.0), (0.0, 9.0), (0.0, 0.0)])
    assert isinstance(d.saturated, Counter) and sum(d.saturated.values()) == 2
    assert len(sent) == 4


def test_feedback_states_of_each_status() -> None:
    d = DbcDrives(DrivesConfig(), lambda m: None)
    assert {a.state for a in d.feedback()} == {"no status"}
    d.observe(DriveStatusFrame(DriveUnit.FL, 0.5, 0.125, True, False, False, False), 0.0)
    d.observe(DriveStatusFrame(DriveUnit.FR, 0.0, 0.0, False, False, False, False), 0.0)
    d.observe(DriveStatusFrame(DriveUnit.RL, 0.0, 0.0, False, True, False, False), 0.0)
    d.observe(DriveStatusFrame(DriveUnit.RR, 0.0, 0.0, True, True, False, True), 0.0)
    d.observe("not a status frame", 0.0)  # other frames are ignored
    got = [(a.axis, a.ready, a.state) for a in d.feedback()]
    assert got == [
        ("FL traction", True, "enabled"),
        ("FL steering", True, "enabled"),
        ("FR traction", False, "disabled"),
        ("FR steering", False, "disabled"),
        ("RL traction", False, "watchdog"),
        ("RL steering", False, "watchdog"),
        ("RR traction", False, "fault"),  # fault before watchdog
        ("RR steering", False, "fault"),
    ]
    assert [a.value for a in d.feedback()[:2]] == [0.5, 0.125]
    assert not math.isnan(d.feedback()[2].value)


def _status(unit: int, watchdog: bool = False, fault: bool = False) -> DriveStatusFrame:
    return DriveStatusFrame(DriveUnit(unit), 0.0, 0.0, not fault, watchdog, False, fault)


def test_status_timeout_is_the_heartbeat_loss_at_least_three_status_periods(
    tmp_path: Path,
) -> None:
    """DriveStatus every HilTickDivider = 2 sensor periods (dbc/hilbridge.dbc); without one,
    every GenMsgCycleTime (20 ms) in sensor periods."""
    quick = DrivesConfig(drive_heartbeat_ms=10, heartbeat_loss_ms=20)
    send = lambda m: None  # noqa: E731
    assert DbcDrives(quick, send).status_timeout == pytest.approx(3 * 2 * 0.01)  # 100 Hz
    assert DbcDrives(quick, send, period=0.05).status_timeout == pytest.approx(0.3)
    assert DbcDrives.for_node(quick, send, Codec(), period=0.05).status_timeout == pytest.approx(
        0.3
    )  # type: ignore[attr-defined]
    assert DbcDrives(DrivesConfig(), send, period=0.01).status_timeout == pytest.approx(0.15)
    assert DbcDrives(quick, send, period=0.005).status_timeout == pytest.approx(0.03)
    text = DBC.read_text()
    line = f'BA_ "HilTickDivider" BO_ {0x120} 2;\n'
    assert line in text
    other = tmp_path / "no-divider.dbc"
    other.write_text(text.replace(line, ""))
    d = DbcDrives(quick, send, Codec(other), period=0.005)
    assert d.status_timeout == pytest.approx(3 * 4 * 0.005)  # 20 ms = 4 periods


def test_a_silent_wheel_is_lost_counted_from_the_first_status_of_any() -> None:
    d = DbcDrives(DrivesConfig(), lambda m: None, period=0.01)  # status_timeout 0.15 s

    def command(now: float, wheels: list[tuple[float, float]], brake: bool = False) -> None:
        # (2393efe: the check is the node's tick after the commands, at the tick's time)
        d.command(now, wheels, brake)
        d.tick(now)

    command(0.0, [(0.5, 0.0)] * 4)
    d.observe(_status(0), 0.25)  # the first status: FL
    command(0.3, [(0.5, 0.0)] * 4)
    d.observe(_status(0), 0.35)
    command(0.4, [(0.5, 0.0)] * 4)  # 150 ms after the first status: not yet
    assert d.poll_faults() == []
    command(0.25 + 0.15 + 1 / 512, [(0.5, 0.0)] * 4, brake=True)  # braking: not checked
    assert d.poll_faults() == []
    now = 0.25 + 0.15 + 1 / 512
    command(now, [(0.5, 0.0)] * 4)
    faults = [(f.t, f.axis, f.kind, f.detail) for f in d.poll_faults()]
    assert faults == [
        (now, f"{u} drive unit", "heartbeat", f"DriveStatus_{u} missing for 152 ms")
        for u in ("FR", "RL", "RR")
    ]
    command(1.35, [(0.5, 0.0)] * 4)  # FL's last status 1 s ago
    assert [(f.axis, f.detail) for f in d.poll_faults()] == [
        ("FL drive unit", "DriveStatus_FL missing for 1000 ms")
    ]


def test_only_a_status_after_the_first_command_arms_the_watchdog_check() -> None:
    """A robot whose units tripped before this controller started (or report from before its
    first command) does not stop it: a wheel acknowledges with Watchdog clear after the
    controller's first command, and only then does a Watchdog set while driving count."""
    d = DbcDrives(DrivesConfig(), lambda m: None, period=0.01)
    for u in range(4):
        d.observe(_status(u), 0.0)  # clear, but before any command
    d.command(0.01, [(0.5, 0.0)] * 4)
    d.observe(_status(1, watchdog=True), 0.02)
    assert d.poll_faults() == []
    d.observe(_status(1), 0.03)  # acknowledged
    d.command(0.04, [(0.5, 0.0)] * 4)
    d.observe(_status(1, watchdog=True), 0.05)
    assert [(f.t, f.axis, f.kind) for f in d.poll_faults()] == [(0.05, "FR drive unit", "watchdog")]


# --------------------------------------------------------------------- the robot's twin


def _dbc_twin(**kw: object) -> tuple[DbcTwin, list[can.Message], list[DriveUnitModel]]:
    sent: list[can.Message] = []
    models = [DriveUnitModel(DriveParams(), 0.01) for _ in range(4)]
    return DbcTwin(DrivesConfig(), sent.append, models, **kw), sent, models  # type: ignore[arg-type]


def test_twin_takes_the_nodes_codec_counter_and_period() -> None:
    cfg, codec, sat = DrivesConfig(), Codec(), Counter[str]()
    models = [DriveUnitModel(DriveParams(), 0.01) for _ in range(4)]
    twin = DbcTwin.for_node(cfg, lambda m: None, models, codec, sat, 0.05)
    assert isinstance(twin, DbcTwin) and twin.config is cfg
    assert twin.codec is codec and twin.saturated is sat and twin.period == 0.05
    alone, _, _ = _dbc_twin()
    assert isinstance(alone.codec, Codec) and alone.codec is not codec
    assert alone.saturated == Counter() and alone.period == 0.01 and alone.status_every == 2
    assert [alone.setpoint(u) for u in range(4)] == [(0.0, 0.0, False)] * 4  # before any


def test_twin_status_frames_carry_the_models_state() -> None:
    sat: Counter[str] = Counter()
    twin, sent, models = _dbc_twin(saturated=sat)
    for u, m in enumerate(models):
        m.command(0.0, 0.5 * (u + 1), 0.1 * (u + 1), enable=u != 1)
        m.advance(0.0, 0.01)
    models[3].command(0.0, 99.0, 0.0)  # beyond speed_max: the limit flag
    models[3].advance(0.0, 0.01)
    twin.tick(0.02)  # k = 2: a status period
    got = [Codec().decode(m) for m in sent]
    assert [type(f).__name__ for f in got] == ["DriveStatusFrame"] * 4
    for f, m in zip(got, models, strict=True):
        st = m.state
        assert (f.speed, f.angle) == pytest.approx((st.speed, st.angle), abs=1e-3)  # type: ignore[union-attr]
        assert (f.enabled, f.watchdog, f.limit, f.fault) == (
            st.enabled,
            st.watchdog,
            st.limit,
            False,
        )  # type: ignore[union-attr]
    assert got[3].limit and not got[1].enabled and got[0].enabled  # type: ignore[union-attr]
    assert got[2].speed != 0 and got[2].angle != 0  # type: ignore[union-attr]
    sent.clear()
    twin.tick(0.03)  # k = 3: none
    assert sent == [] and sat == Counter()
    models[0].speed = 50.0  # beyond the DBC's +-10 m/s: saturated, counted
    twin.tick(0.04)
    assert sum(sat.values()) == 1


def test_twin_fault_bit_stops_the_wheel_at_once() -> None:
    twin, sent, models = _dbc_twin()
    m = models[2]
    m.command(0.0, 1.0, 0.3)
    twin.inject("fault_bit", "RL", now=0.5)
    assert (m.cmd_speed, m.cmd_angle, m.enable, m.last_command) == (0.0, 0.3, False, 0.5)
    twin.inject("fault_bit", "RR")  # now defaults to 0
    assert (models[3].cmd_speed, models[3].enable, models[3].last_command) == (0.0, False, 0.0)
    twin.tick(0.0)
    got = [Codec().decode(msg) for msg in sent]
    assert [(f.fault, f.enabled) for f in got] == [(False, False)] * 2 + [(True, False)] * 2  # type: ignore[union-attr]


@pytest.mark.parametrize(("attr", "want"), [("1", 1), (None, 2)])
def test_status_every_without_a_cycle(tmp_path: Path, attr: str | None, want: int) -> None:
    """HilTickDivider 1: every period; neither a divider nor a cycle time: every 2."""
    text = DBC.read_text()
    div = 'BA_ "HilTickDivider" BO_ 288 2;\n'
    cyc = 'BA_ "GenMsgCycleTime" BO_ 288 20;\n'
    text = text.replace(div, f'BA_ "HilTickDivider" BO_ 288 {attr};\n' if attr else "")
    if attr is None:
        text = text.replace(cyc, "")
    path = tmp_path / "other.dbc"
    path.write_text(text)
    twin, _, _ = _dbc_twin(codec=Codec(path), period=0.01)
    assert twin.status_every == want
