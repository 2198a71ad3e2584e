"""hilbridge.rerun pinned value by value (issue 16: mutation testing).

The sidecar readers (time base, DBC check, errors naming the field), the controller's view
of a log (which copy of a twin frame is kept, which frames are the controller's), the
mismatch record (its JSON and text), and the re-run's verdicts and counters on small logs
built here by a controller node fed frame by frame (no robot process, no clock).
"""

from __future__ import annotations

from typing import Any

import can
import pytest

from hilbridge.codec import NODE_CONTROLLER, Codec, PositionFrame
from hilbridge.core.params import ControllerParams
from hilbridge.core.safety import SafetyParams
from hilbridge.logs import dbc_sha256
from hilbridge.nodes.controller import ControllerNode
from hilbridge.rerun import (
    DbcMismatchError,
    FrameDiff,
    RerunError,
    RerunSetup,
    TimingDecision,
    check_dbc,
    controller_view,
    rerun,
    setup_from_sidecar,
    sidecar_timing,
    single_view,
)
from hilbridge.sdnotify import SystemdNotifier
from hilbridge.timing import ManualClock
from hilbridge.transport import open_bus

PERIOD = 0.01
_runs = iter(range(10**6))


def _xy(k: int) -> tuple[float, float]:
    return 3.0 + 0.01 * k, 1.0 - 0.005 * k


def record(
    n: int,
    *,
    lockstep: bool = True,
    exit_brake: bool = False,
    params: ControllerParams | None = None,
) -> list[can.Message]:
    """A log as candump would hold it: n position frames a period apart, each followed by
    the controller's commands, status and heartbeat (a real node, handed each frame)."""
    clock = ManualClock()
    log: list[can.Message] = []
    bus = open_bus(interface="virtual", channel=f"rerun-exact-{next(_runs)}")
    try:
        node = ControllerNode(
            bus,
            params if params is not None else ControllerParams(),
            lockstep=lockstep,
            notifier=SystemdNotifier(None),
            clock=clock,
            timestamps=False,
            listeners=[lambda m: None if m.is_rx else log.append(_rx(m, clock.t + 1e-4))],
        )
        robot = Codec()
        for k in range(n):
            clock.t = k * PERIOD
            msg = robot.encode(PositionFrame(*_xy(k)), counter=k % 16).message
            msg.timestamp = clock.t
            log.append(_rx(msg, clock.t))
            node.handle(msg)
        if exit_brake:
            clock.t = n * PERIOD
            node.exit_commands()
    finally:
        bus.shutdown()
    return log


def _rx(m: can.Message, t: float) -> can.Message:
    return can.Message(
        timestamp=t,
        arbitration_id=m.arbitration_id,
        data=bytes(m.data),
        is_extended_id=m.is_extended_id,
        is_error_frame=m.is_error_frame,
        is_rx=True,
    )


def lockstep_setup() -> RerunSetup:
    return RerunSetup(ControllerParams(), SafetyParams(), lockstep=True, source="test")


def command_indices(log: list[can.Message]) -> list[int]:
    ids = set(Codec().command_ids.values())
    return [i for i, m in enumerate(log) if m.arbitration_id in ids]


# -- the sidecar ------------------------------------------------------------------------------


def test_no_sidecar_reruns_with_the_defaults_in_real_time() -> None:
    s = setup_from_sidecar(None)
    assert s == RerunSetup(ControllerParams(), SafetyParams(), lockstep=False, source="defaults")
    assert s.drives is None


def test_sidecar_configuration_and_time_base() -> None:
    table = {"controller": {"rate_hz": 50.0}, "safety": {"stale_periods": 4}}
    s = setup_from_sidecar({"run": {"config": table, "lockstep": True}})
    assert s.params.rate_hz == 50.0 and s.safety.stale_periods == 4
    assert s.lockstep is True and s.source == "sidecar"
    assert s.drives is not None and s.drives.protocol == "dbc"
    assert setup_from_sidecar({"run": {"mode": "lockstep"}}).lockstep is True
    assert setup_from_sidecar({"run": {"mode": "realtime"}}).lockstep is False
    # no run.lockstep or run.mode: the configuration's timing.mode
    s = setup_from_sidecar({"run": {"config": {"timing": {"mode": "lockstep"}}}})
    assert s.lockstep is True and s.source == "sidecar"
    s = setup_from_sidecar({"run": {}})
    assert s.lockstep is False and s.source == "defaults"


def test_a_sidecar_configuration_that_does_not_load_names_the_field() -> None:
    with pytest.raises(RerunError) as info:
        setup_from_sidecar({"run": {"config": {"controller": {"rate_hz": -1.0}}}})
    assert str(info.value).startswith("the sidecar's configuration does not load: ")
    assert "controller.rate_hz" in str(info.value)


@pytest.mark.parametrize(
    ("sidecar", "want"),
    [
        (None, None),
        ({}, None),
        ({"run": {"lockstep": True}}, "lockstep"),
        ({"run": {"lockstep": False, "mode": "lockstep"}}, "realtime"),
        ({"run": {"mode": "lockstep"}}, "lockstep"),
        ({"run": {"mode": "realtime"}}, "realtime"),
        ({"run": {"mode": "auto"}}, None),
        ({"run": {"config": {"timing": {"mode": "lockstep"}}}}, "lockstep"),
        ({"run": {"config": {"timing": {"mode": "realtime"}}}}, "realtime"),
        ({"run": {"config": {"timing": "lockstep"}}}, None),
        ({"run": {"config": "lockstep"}}, None),
    ],
)
def test_sidecar_timing(sidecar: dict[str, Any] | None, want: str | None) -> None:
    assert sidecar_timing(sidecar) == want


@pytest.mark.parametrize("bad", [[1], "run", 3])
def test_a_run_entry_that_is_not_a_table_is_refused(bad: object) -> None:
    for call in (setup_from_sidecar, sidecar_timing):
        with pytest.raises(RerunError) as info:
            call({"run": bad})
        assert str(info.value) == f"the sidecar's 'run' is not a table: {bad!r:.60}"


def test_check_dbc() -> None:
    codec = Codec()
    check_dbc(None, codec)
    check_dbc({"dbc": {"sha256": ""}}, codec)
    check_dbc({"dbc": {"sha256": dbc_sha256(codec.dbc_path)}}, codec)
    with pytest.raises(RerunError) as info:
        check_dbc({"dbc": {"sha256": 12}}, codec)
    assert str(info.value) == "the sidecar's dbc.sha256 is not a string: 12"
    other = "ab" * 32
    with pytest.raises(DbcMismatchError) as mismatch:
        check_dbc({"dbc": {"sha256": other, "path": "other.dbc"}}, codec)
    current = dbc_sha256(codec.dbc_path)
    assert str(mismatch.value) == (
        f"the log was recorded with another DBC (other.dbc, sha256 {other[:12]}...) than "
        f"{codec.dbc_path} (sha256 {current[:12]}...); pass that DBC with --dbc"
    )
    with pytest.raises(RerunError, match="'dbc' is not a table"):
        check_dbc({"dbc": "x"}, codec)


# -- the controller's view of a log -------------------------------------------------------------


def _msg(fid: int, data: bytes, rx: bool, t: float = 0.0) -> can.Message:
    return can.Message(timestamp=t, arbitration_id=fid, data=data, is_extended_id=False, is_rx=rx)


def test_single_view_keeps_the_controllers_copy_of_each_twin() -> None:
    codec = Codec()
    pos, cmd = codec.position_id, codec.command_ids[next(iter(codec.command_ids))]
    log = [
        _msg(pos, b"\x01" * 8, rx=False),  # 0 the robot sent it ...
        _msg(pos, b"\x01" * 8, rx=True),  # 1 ... the controller received it: kept
        _msg(cmd, b"\x02" * 8, rx=True),  # 2 the robot received the command ...
        _msg(cmd, b"\x02" * 8, rx=False),  # 3 ... the controller sent it: kept
        _msg(pos, b"\x03" * 8, rx=False),  # 4 no twin: kept whatever its direction
        _msg(cmd, b"\x04" * 8, rx=False),  # 5 the controller's, sent first ...
        _msg(cmd, b"\x04" * 8, rx=True),  # 6 ... then received by the robot
    ]
    assert [i for i, _ in single_view(log, codec)] == [1, 3, 4, 5]


def test_twins_further_apart_than_the_window_are_two_frames() -> None:
    from hilbridge.rerun import TWIN_WINDOW

    codec = Codec()
    pos = codec.position_id
    filler = [_msg(0x7FF, bytes([i % 256, i // 256]), rx=True) for i in range(TWIN_WINDOW)]
    near = [_msg(pos, b"\x01" * 8, rx=False), *filler[:-1], _msg(pos, b"\x01" * 8, rx=True)]
    far = [_msg(pos, b"\x01" * 8, rx=False), *filler, _msg(pos, b"\x01" * 8, rx=True)]
    assert len(single_view(near, codec)) == len(near) - 1  # paired: one copy left
    assert len(single_view(far, codec)) == len(far)  # too far apart: both kept


def test_controller_view_inputs_and_commands() -> None:
    """Inputs and the controller's commands, in log order; its status and heartbeat out."""
    codec = Codec()
    log = record(3)
    view = controller_view(log, codec)
    status_ids = {codec.controller_status_id, codec.heartbeat_ids[NODE_CONTROLLER]}
    cmd = set(codec.command_ids.values())
    assert all(m.arbitration_id not in status_ids for _, m, _ in view)
    assert [i for i, _, _ in view] == [
        i for i, m in enumerate(log) if m.arbitration_id not in status_ids
    ]
    assert [c for _, _, c in view] == [m.arbitration_id in cmd for _, m, _ in view]
    err = can.Message(is_error_frame=True, is_rx=True)
    assert controller_view([err], codec) == [(0, err, False)]


# -- the mismatch record ----------------------------------------------------------------------


def test_frame_diff_json_and_text() -> None:
    d = FrameDiff(
        tick=3,
        t=0.03,
        log_index=17,
        timestamp=1.25,
        arbitration_id=0x101,
        name="WheelCmd_FL",
        expected=b"\x01\xab",
        got=None,
        expected_signals={"speed": 0.5, "brake": False},
        got_signals=None,
        reason="in the log, not produced by the re-run",
    )
    j = d.as_dict()
    assert j["id"] == "0x101" and j["expected"] == "01 AB" and j["got"] is None
    assert j["tick"] == 3 and j["log_index"] == 17 and j["reason"] == d.reason
    assert d.describe() == (
        "first mismatch: tick 3 (t = 0.030 s), log frame 17 at 1.250000, WheelCmd_FL (0x101)\n"
        "  expected 01 AB  [speed=0.5, brake=False]\n"
        "  got      None  [-]\n"
        "  reason: in the log, not produced by the re-run"
    )
    plain = FrameDiff(0, 0.0, 1, 0.0, 0x7, "x", None, b"\x00", None, {"a": 1})
    assert plain.describe().endswith("  got      00  [a=1]")  # no reason line
    assert plain.as_dict()["id"] == "0x007"


def test_timing_decision_as_dict() -> None:
    d = TimingDecision("realtime", "auto", 20.0, "why")
    assert d.as_dict() == {"mode": "realtime", "source": "auto", "rate_hz": 20.0, "evidence": "why"}


# -- verdicts and counters --------------------------------------------------------------------


def test_an_exact_log_reruns_with_every_counter_right() -> None:
    log = record(8, exit_brake=True)
    res = rerun(log, lockstep_setup())
    assert res.mismatches == 0 and res.first_mismatch is None and res.reasons == {}
    assert res.positions == 8 and res.ticks == 9 and res.timer_ticks == 0
    assert res.exit_brake is True and res.trailing == 0
    assert res.recorded == res.matched == res.commands == 36 and res.bit_exact == 1.0
    assert res.position_rejected == 0 and res.late_frames == 0 and res.unread_at_exit == 0
    assert set(res.rms) == {"FL", "FR", "RL", "RR"}
    assert all(v == {"speed": 0.0, "angle": 0.0} for v in res.rms.values())
    assert res.elapsed_s > 0 and res.ticks_per_s == pytest.approx(res.ticks / res.elapsed_s)
    j = res.as_dict()
    assert j["first_mismatch"] is None and j["mismatch_list"] == [] and j["timing"] is None


def test_a_log_without_positions_is_refused_with_the_ids_seen() -> None:
    log = [_msg(0x7FF, b"\x00", rx=True), _msg(0x123, b"\x00", rx=True)]
    with pytest.raises(RerunError) as info:
        rerun(log, lockstep_setup())
    pos = Codec().position_id
    assert str(info.value) == (
        f"no position frames (ID 0x{pos:03X}) in 2 frames (IDs seen: 0x123, 0x7FF); "
        "recorded with another DBC?"
    )
    with pytest.raises(RerunError) as empty:
        rerun([], lockstep_setup())
    assert str(empty.value) == f"no position frames (ID 0x{pos:03X}) in 0 frames"


def test_a_changed_command_is_one_mismatch_with_its_signals_and_rms() -> None:
    log = record(6)
    i = command_indices(log)[8]  # tick 2, the first wheel (FL)
    m = log[i]
    changed = Codec()
    changed.reset_counters()
    frame = changed.decode(m)
    data = bytearray(m.data)
    data[2] ^= 0x01  # one bit of the speed (the CRC no longer matches: the payload differs)
    log[i] = _msg(m.arbitration_id, bytes(data), rx=True, t=m.timestamp)
    res = rerun(log, lockstep_setup())
    assert res.mismatches == 1 and res.recorded == 24 and res.matched == 23
    assert res.bit_exact == pytest.approx(23 / 24)
    first = res.first_mismatch
    assert first is not None and res.mismatch_list == [first]
    assert (first.tick, first.log_index, first.arbitration_id) == (2, i, m.arbitration_id)
    assert first.t == pytest.approx(2 * PERIOD) and first.timestamp == m.timestamp
    assert first.name == "WheelCmd_FL"
    assert first.expected == bytes(data) and first.got == bytes(m.data)
    assert first.reason == "the log's command differs"
    assert res.reasons == {"the log's command differs": 1}
    assert first.got_signals is not None and first.got_signals["speed"] == frame.speed
    assert first.expected_signals == {"rejected": "crc", "detail": first.expected_signals["detail"]}
