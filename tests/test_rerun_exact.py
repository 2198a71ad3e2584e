"""hilbridge.rerun pinned value by value (issue 16: mutation testing).

The sidecar readers (time base, DBC check, errors naming the field), the controller's view
of a log (which copy of a twin frame is kept, which frames are the controller's), the
mismatch record (its JSON and text), and the re-run's verdicts and counters on small logs
built here by a controller node fed frame by frame (no robot process, no clock).
"""

from __future__ import annotations

import math
from pathlib import Path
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
    dbc: Path | None = None,
) -> list[can.Message]:
    """A log as candump would hold it: n position frames a period apart, each followed by
    the controller's commands, status and heartbeat (a real node, handed each frame)."""
    params = params if params is not None else ControllerParams()
    period = 1.0 / params.rate_hz
    clock = ManualClock()
    log: list[can.Message] = []
    bus = open_bus(interface="virtual", channel=f"rerun-exact-{next(_runs)}")
    try:
        node = ControllerNode(
            bus,
            params,
            codec=Codec(dbc),
            lockstep=lockstep,
            notifier=SystemdNotifier(None),
            clock=clock,
            timestamps=False,
            listeners=[lambda m: None if m.is_rx else log.append(_rx(m, clock.t + 1e-4))],
        )
        robot = Codec(dbc)
        for k in range(n):
            clock.t = k * period
            msg = robot.encode(PositionFrame(*_xy(k)), counter=k % 16).message
            msg.timestamp = clock.t
            log.append(_rx(msg, clock.t))
            node.handle(msg)
        if exit_brake:
            clock.t = n * period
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


def _with_speed(m: can.Message, speed: float) -> can.Message:
    """The same command frame with another speed, CRC and counter as the node sent them."""
    from hilbridge.codec import WheelCommandFrame

    reader = Codec()
    reader.reset_counters()
    f = reader.decode(m)
    assert isinstance(f, WheelCommandFrame)
    enc = Codec().encode(
        WheelCommandFrame(f.unit, speed, f.angle, f.enable, f.brake), counter=f.counter
    )
    return _msg(m.arbitration_id, bytes(enc.message.data), rx=True, t=m.timestamp)


def test_rms_of_the_decoded_differences_per_wheel() -> None:
    """Open loop: RMS over the compared frames of that wheel, from the decoded values."""
    log = record(6)
    cmds = command_indices(log)
    fl = [
        i
        for i in cmds
        if log[i].arbitration_id == Codec().command_ids[next(iter(Codec().command_ids))]
    ]
    assert len(fl) == 6
    reader = Codec()
    reader.reset_counters()
    speeds = []
    for i, dv in zip(fl[1:3], (0.25, -0.5), strict=True):
        reader.reset_counters()
        v = reader.decode(log[i]).speed  # type: ignore[union-attr]
        speeds.append(v)
        log[i] = _with_speed(log[i], v + dv)
    res = rerun(log, lockstep_setup())
    assert res.mismatches == 2 and res.commands == 24
    want = math.sqrt((0.25**2 + 0.5**2) / 6)  # 6 FL frames compared
    assert res.rms["FL"]["speed"] == pytest.approx(want, abs=2e-3)
    assert res.rms["FL"]["angle"] == 0.0
    assert all(res.rms[w] == {"speed": 0.0, "angle": 0.0} for w in ("FR", "RL", "RR"))
    # the later difference is one the first explains
    assert list(res.reasons) == [
        "the log's command differs",
        "follows the difference at tick 1 (the state diverged there)",
    ]
    assert [d.tick for d in res.mismatch_list] == [1, 2]


def test_a_log_without_commands_has_no_rms() -> None:
    log = [m for m in record(4) if m.arbitration_id == Codec().position_id]
    res = rerun(log, lockstep_setup())
    assert res.recorded == 0 and res.bit_exact == 1.0 and res.commands == 0
    assert all(math.isnan(v["speed"]) and math.isnan(v["angle"]) for v in res.rms.values())
    # every produced command but the last tick's is "produced, not in the log"
    assert res.trailing == 4 and res.mismatches == 12
    assert res.reasons == {
        "produced by the re-run, not in the log": 1,
        "follows the difference at tick 0 (the state diverged there)": 11,
    }
    first = res.first_mismatch
    assert first is not None and first.log_index == -1 and first.expected is None
    assert math.isnan(first.timestamp)


def test_a_recorded_group_nobody_asked_for_is_a_timer_tick() -> None:
    """Lockstep: commands with nothing queued: the node's timer ticked (sensor late)."""
    log = record(8)
    cmds = command_indices(log)
    group = cmds[12:16]  # tick 3's four commands, recorded once more after tick 3
    extra = [*log[: group[-1] + 1], *(log[i] for i in group), *log[group[-1] + 1 :]]
    res = rerun(extra, lockstep_setup())
    assert res.timer_ticks == 1
    assert res.mismatches > 0 and res.recorded == 36


def test_the_exit_brake_is_matched_as_such() -> None:
    log = record(5, exit_brake=True)
    res = rerun(log, lockstep_setup())
    assert res.exit_brake and res.mismatches == 0 and res.ticks == 6 and res.timer_ticks == 0
    # an exit brake that differs (another speed than zero): a mismatch, still the exit
    last = command_indices(log)[-1]
    log[last] = _with_speed(log[last], 0.5)
    res = rerun(log, lockstep_setup())
    assert res.exit_brake and res.mismatches == 1


def test_tick_times_one_per_input_that_made_a_tick() -> None:
    log = record(5)
    log.append(_msg(0x7FF, b"\x00", rx=True, t=1.0))  # an input that makes no tick
    times: list[float] = []
    rerun(log, lockstep_setup(), tick_times=times)
    assert len(times) == 5 and all(t >= 0.0 for t in times)


def test_mismatches_listed_up_to_the_limit(monkeypatch: pytest.MonkeyPatch) -> None:
    import hilbridge.rerun as rerun_module

    monkeypatch.setattr(rerun_module, "MAX_LISTED", 3)
    log = record(6)
    res = rerun(log, RerunSetup(ControllerParams(controller="pid"), SafetyParams(), True, "t"))
    assert res.mismatches > 3 and len(res.mismatch_list) == 3
    assert res.first_mismatch == res.mismatch_list[0]
    assert sum(res.reasons.values()) == res.mismatches


def test_a_real_time_log_reruns_in_real_time() -> None:
    log = record(6, lockstep=False)
    rt = RerunSetup(ControllerParams(), SafetyParams(), lockstep=False, source="t")
    res = rerun(log, rt)
    assert res.mismatches == 0 and res.matched == 24 and res.reconstructed == []


# -- the timing of a capture --------------------------------------------------------------


def _capture(n: int, spacing: float, answer: float) -> list[can.Message]:
    """n position frames ``spacing`` apart, each answered ``answer`` s later by a command."""
    codec = Codec()
    cmd = next(iter(codec.command_ids.values()))
    out = []
    for k in range(n):
        pos = codec.encode(PositionFrame(*_xy(k)), counter=k % 16).message
        out.append(_msg(pos.arbitration_id, bytes(pos.data), rx=True, t=k * spacing))
        out.append(_msg(cmd, bytes([k % 256]) * 8, rx=False, t=k * spacing + answer))
    return out


def test_decide_timing_real_time_sensor_on_a_clock() -> None:
    from hilbridge.rerun import decide_timing

    d = decide_timing(_capture(20, PERIOD, 0.002), PERIOD)
    assert (d.mode, d.source, d.rate_hz) == ("realtime", "auto", None)
    assert d.evidence == (
        "positions every 10.00 ms (median; 0.0 % off a whole number of that), the bus idle "
        "80 % of the time after the answers: a sensor on a clock"
    )


def test_decide_timing_lockstep_faster_than_the_sensor() -> None:
    from hilbridge.rerun import decide_timing

    d = decide_timing(_capture(20, 0.004, 0.0039), PERIOD)
    assert (d.mode, d.rate_hz) == ("lockstep", None)
    assert d.evidence.endswith(": faster than the 10 ms sensor")
    assert d.evidence.startswith("positions every 4.00 ms")


def test_decide_timing_lockstep_paced_by_the_machine() -> None:
    """A period apart (a slow machine) but the next frame right after each answer."""
    from hilbridge.rerun import decide_timing

    d = decide_timing(_capture(20, PERIOD, 0.0099), PERIOD)
    assert d.mode == "lockstep" and d.evidence.endswith(": paced by the machine")
    assert "the bus idle 1 % of the time" in d.evidence


def test_decide_timing_another_rate() -> None:
    from hilbridge.rerun import decide_timing

    d = decide_timing(_capture(20, 0.05, 0.002), PERIOD)
    assert d.mode == "realtime" and d.rate_hz == 20.0
    assert "; a 20 Hz sensor, not the configured 100 Hz: a sensor on a clock" in d.evidence


def test_decide_timing_too_few_or_no_time() -> None:
    from hilbridge.rerun import decide_timing

    d = decide_timing(_capture(9, PERIOD, 0.002), PERIOD)
    assert d == TimingDecision("realtime", "auto", None, "only 9 position frames")
    d = decide_timing(_capture(12, 0.0, 0.0), PERIOD)
    assert d == TimingDecision("lockstep", "auto", None, "positions without time between them")


def test_decide_timing_without_answers_judges_the_spacing() -> None:
    from hilbridge.rerun import decide_timing

    pos_only = [m for m in _capture(20, PERIOD, 0.002) if m.arbitration_id == Codec().position_id]
    d = decide_timing(pos_only, PERIOD)
    assert d.mode == "realtime" and "idle nan %" in d.evidence


def test_sensor_rate_median_and_rounding() -> None:
    from hilbridge.rerun import sensor_rate

    assert sensor_rate(_capture(11, 0.05, 0.002)) == 20.0
    assert sensor_rate(_capture(10, 0.05, 0.002)) is None  # 9 pairs
    assert sensor_rate(_capture(12, 1 / 33.3, 0.002)) == 33.0  # 0.9 % off a whole number
    assert sensor_rate(_capture(12, 1 / 10.5, 0.002)) == pytest.approx(10.5)  # 4.8 % off


# -- a controller stopped with frames unread; the reconstruction's record ---------------------


def record_backlog(n: int, unread: int, *, lockstep: bool) -> list[can.Message]:
    """A capture whose controller read n - unread of its n position frames, then was told
    to stop: its exit brake follows frames it never read (a receive backlog)."""
    clock = ManualClock()
    log: list[can.Message] = []
    bus = open_bus(interface="virtual", channel=f"rerun-exact-{next(_runs)}")
    try:
        node = ControllerNode(
            bus,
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
            log.append(_rx(msg, clock.t))
            if k < n - unread:
                node.handle(msg)
        clock.t = n * PERIOD
        node.exit_commands()
    finally:
        bus.shutdown()
    return log


@pytest.mark.parametrize("lockstep", [True, False])
def test_frames_the_stopped_controller_never_read(lockstep: bool) -> None:
    log = record_backlog(8, 2, lockstep=lockstep)
    s = RerunSetup(ControllerParams(), SafetyParams(), lockstep=lockstep, source="t")
    res = rerun(log, s)
    assert res.mismatches == 0, res.reasons
    assert res.unread_at_exit == 2 and res.exit_brake
    assert res.positions == 6 and res.ticks == 7 and res.matched == res.recorded == 28
    times: list[float] = []
    rerun(log, s, tick_times=times)
    assert len(times) == 6  # the ticks of the frames read (the exit brake is no input's)


def test_an_exit_group_that_is_not_the_brake_keeps_the_backlog_a_mismatch() -> None:
    log = record_backlog(8, 2, lockstep=True)
    last = command_indices(log)[-1]
    log[last] = _with_speed(log[last], 0.5)  # the last group no exact exit brake
    res = rerun(log, lockstep_setup())
    assert res.unread_at_exit == 0 and res.mismatches > 1


def test_the_view_of_a_log_with_many_foreign_ids_is_shortened() -> None:
    log = [_msg(0x200 + i, b"\x00", rx=True) for i in range(13)]
    with pytest.raises(RerunError) as info:
        rerun(log, lockstep_setup())
    assert "(IDs seen: 0x200, 0x201, 0x202, 0x203, 0x204, 0x205, 0x206, 0x207, 0x208, " in str(
        info.value
    )
    assert "0x20B ...); recorded with another DBC?" in str(info.value)


def test_what_a_reconstructed_decision_says() -> None:
    from hilbridge.rerun import _Run

    view = [(7, _msg(0x110, b"\x00", rx=True, t=2.5), False)]
    run = _Run(view)
    run.context[0] = (1.0015, 1.0, 0.01)  # frame 1.5 ms after the deadline
    assert run.describe_hint(0, "frame_first") == {
        "log_index": 7,
        "timestamp": 2.5,
        "decision": "frame_first",
        "reason": "position frame arrived 1.50 ms after the timer deadline; the capture "
        "shows it handled before the tick",
    }
    assert run.describe_hint(0, "ticks:0,1")["reason"] == (
        "position frame arrived 1.50 ms after the timer deadline; the capture shows the "
        "tick of deadline +0 and 1 first"
    )
    run.context[0] = (0.9990, 1.0, 0.01)
    assert run.describe_hint(0, "tick:2")["reason"] == (
        "position frame arrived 1.00 ms before the timer deadline; the capture shows the "
        "tick of deadline +2 first"
    )
    run.context[0] = (1.016, 1.0, 0.01)
    assert run.describe_hint(0, "skip:1")["reason"] == (
        "timer tick's commands sent 16.00 ms after its deadline (the node was late): the "
        "tick of deadline +1"
    )
    assert run.alternatives(0) == ("frame_first", "tick:0", "tick:1", "tick:2", "ticks:0,1")
    run.kind[0] = "timer"
    assert run.alternatives(0) == ("skip:0", "skip:1", "skip:2", "skip:3")
    run.points = [2, 5, 9, 14]
    assert run.decisions_before(9, 2) == [5, 9]
    assert run.decisions_before(10, 3) == [2, 5, 9]
    assert run.decisions_before(1, 3) == []
    assert run.decisions_before(20, 9) == [2, 5, 9, 14]


def test_signals_of_a_payload_for_the_report() -> None:
    from hilbridge.codec import WheelCommandFrame
    from hilbridge.rerun import _signals

    codec = Codec()
    fid = codec.command_ids[next(iter(codec.command_ids))]
    data = bytes(
        Codec()
        .encode(WheelCommandFrame(next(iter(codec.command_ids)), 0.5, 0.1, True, False))
        .message.data
    )
    decoder = Codec()
    for _ in range(2):  # the counter history is reset each time: the same answer twice
        sig = _signals(decoder, fid, data)
        assert sig is not None and set(sig) == {"speed", "angle", "enable", "brake", "counter"}
        assert sig["speed"] == pytest.approx(0.5, abs=1e-3) and sig["enable"] is True
    assert _signals(decoder, fid, None) is None
    bad = _signals(decoder, fid, b"\x00")
    assert bad is not None and bad["rejected"] == "dlc" and bad["detail"]
    pos = Codec().encode(PositionFrame(3.0, 1.0)).message
    got = _signals(decoder, pos.arbitration_id, bytes(pos.data))
    assert got is not None and got["x"] == pytest.approx(3.0) and "quality" in got


def test_decide_timing_reads_the_capture_in_time_order() -> None:
    from hilbridge.rerun import decide_timing

    backwards = list(reversed(_capture(20, PERIOD, 0.002)))  # a log written newest first
    assert decide_timing(backwards, PERIOD) == decide_timing(_capture(20, PERIOD, 0.002), PERIOD)


def test_decide_timing_counts_position_frames_only() -> None:
    """Other inputs (a drive status right after each position) are no positions, and a
    command before the first position answers nothing."""
    from hilbridge.codec import DriveStatusFrame, DriveUnit
    from hilbridge.rerun import decide_timing

    codec = Codec()
    status = codec.encode(DriveStatusFrame(DriveUnit.FL, 0.0, 0.0, True, False, False, False))
    cmd = next(iter(codec.command_ids.values()))
    plain = _capture(20, PERIOD, 0.002)
    busy = [_msg(cmd, b"\x00" * 8, rx=False, t=-0.001)]
    for m in plain:
        busy.append(m)
        if m.arbitration_id == codec.position_id:
            busy.append(
                _msg(
                    status.message.arbitration_id,
                    bytes(status.message.data),
                    True,
                    t=m.timestamp + 0.0005,
                )
            )
    assert decide_timing(busy, PERIOD) == decide_timing(plain, PERIOD)


def test_ten_position_frames_are_enough_to_decide() -> None:
    from hilbridge.rerun import decide_timing

    d = decide_timing(_capture(10, PERIOD, 0.002), PERIOD)
    assert d.mode == "realtime" and d.evidence.endswith("a sensor on a clock")


def _moved_position_dbc(tmp_path: Path) -> Path:
    """The default DBC with the Position frame at 0x111 instead of 0x110."""
    from hilbridge.codec import default_dbc_path

    dbc = tmp_path / "moved-position.dbc"
    dbc.write_text(default_dbc_path().read_text().replace(" 272 ", " 273 "))
    assert Codec(dbc).position_id == 273
    return dbc


def test_decide_timing_and_sensor_rate_with_another_dbc(tmp_path: Path) -> None:
    """The position ID and the counters are the given codec's (a DBC passed with --dbc)."""
    from hilbridge.rerun import decide_timing, sensor_rate

    dbc = _moved_position_dbc(tmp_path)
    codec = Codec(dbc)
    log = record(20, lockstep=False, params=ControllerParams(rate_hz=20.0), dbc=dbc)
    d = decide_timing(log, PERIOD, codec)
    assert d.mode == "realtime" and d.rate_hz == 20.0
    assert sensor_rate(log, codec) == 20.0
    assert sensor_rate(log) is None  # the default DBC sees no position frame there


def test_rerun_command_times_a_capture_with_its_dbc(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``hilbridge rerun CAPTURE --dbc FILE``: a 20 Hz capture without a sidecar, on a DBC
    whose Position frame has another ID, is timed (real time, 20 Hz) from its own frames."""
    import json

    from hilbridge.cli import main

    dbc = _moved_position_dbc(tmp_path)
    log = record(30, lockstep=False, params=ControllerParams(rate_hz=20.0), dbc=dbc)
    path = tmp_path / "capture.log"
    with can.Logger(path) as writer:
        for m in log:
            writer.on_message_received(m)
    capsys.readouterr()
    status = main(["rerun", str(path), "--dbc", str(dbc), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["timing"]["mode"] == "realtime" and out["timing"]["rate_hz"] == 20.0
    assert out["mismatches"] == 0 and out["matched"] == out["recorded"] > 0
    assert status == 0


def _timed(times: list[float], answers: list[float | None], counters: list[int] | None = None):
    """Position frames at ``times`` (E2E counters ``counters``, default 0, 1, ...), each
    answered by a command ``answers[i]`` s later (None: no answer)."""
    codec = Codec()
    cmd = next(iter(codec.command_ids.values()))
    out = []
    for i, t in enumerate(times):
        c = counters[i] if counters is not None else i
        pos = codec.encode(PositionFrame(*_xy(i)), counter=c % 16).message
        out.append(_msg(pos.arbitration_id, bytes(pos.data), rx=True, t=t))
        a = answers[i]
        if a is not None:
            out.append(_msg(cmd, bytes([i % 256]) * 8, rx=False, t=t + a))
    return out


def test_decide_timing_lockstep_decisions_say_auto() -> None:
    from hilbridge.rerun import decide_timing

    fast = decide_timing(_capture(20, 0.004, 0.0039), PERIOD)
    paced = decide_timing(_capture(20, PERIOD, 0.0099), PERIOD)
    assert (fast.source, paced.source) == ("auto", "auto")
    d = decide_timing(_capture(20, 0.05, 0.002), PERIOD)
    assert d.evidence.startswith("positions every 50.00 ms (median; 0.0 % off")


def test_decide_timing_idle_is_the_median_answer() -> None:
    """Idle 80 % after 10 answers, 40 % after 9: the median (80 %) says real time."""
    from hilbridge.rerun import decide_timing

    n = 20
    answers = [0.002 if i % 2 == 0 else 0.006 for i in range(n)]  # 10 quick, 10 slow
    answers[-1] = None  # (the last position's answer is no pair)
    answers[-2] = 0.002
    d = decide_timing(_timed([i * PERIOD for i in range(n)], answers), PERIOD)
    assert d.mode == "realtime" and "the bus idle 80 % of the time" in d.evidence


def test_decide_timing_idle_60_percent_is_real_time() -> None:
    """Exactly 60 % idle (binary fractions: exact) is enough."""
    from hilbridge.rerun import decide_timing

    p = 0.625
    d = decide_timing(_timed([i * p for i in range(12)], [0.25] * 12), p)
    assert d.mode == "realtime" and "idle 60 %" in d.evidence


def test_decide_timing_positions_only_with_jitter_is_lockstep() -> None:
    """No answers to judge idling by: only a regular spacing (within 5 %) is a clock."""
    from hilbridge.rerun import decide_timing

    times = [0.0]
    for i in range(19):  # 8, 10, 13 ms, ...: 20 % off a whole number of the median 10 ms
        times.append(times[-1] + (0.008, 0.010, 0.013)[i % 3])
    d = decide_timing(_timed(times, [None] * 20), PERIOD)
    assert "(median; 20.0 % off" in d.evidence
    assert d.mode == "lockstep" and d.evidence.endswith(": paced by the machine")


def test_decide_timing_positions_at_one_instant_are_not_judged_idle() -> None:
    """Two position frames with one timestamp (and an answer then): no idle ratio there."""
    from hilbridge.rerun import decide_timing

    times = [i * PERIOD for i in range(20)]
    times[5] = times[4]
    answers: list[float | None] = [0.002] * 20
    answers[4] = 0.0
    d = decide_timing(_timed(times, answers), PERIOD)
    assert d.mode == "realtime" and "the bus idle 80 % of the time" in d.evidence


def test_decide_timing_rate_from_the_counters_not_the_spacing() -> None:
    """Every other position lost on its way (counters step 2): the sensor still runs at the
    configured 100 Hz, though the frames come 20 ms apart."""
    from hilbridge.rerun import decide_timing

    n = 20
    d = decide_timing(
        _timed([i * 0.02 for i in range(n)], [0.002] * n, [2 * i for i in range(n)]), PERIOD
    )
    assert d.mode == "realtime" and d.rate_hz is None
    # 10 positions: too few pairs for the counters; the spacing gives the rate
    d10 = decide_timing(_capture(10, 0.05, 0.002), PERIOD)
    assert d10.mode == "realtime" and d10.rate_hz == pytest.approx(20.0)


def test_sensor_rate_reads_past_a_rejected_frame_and_takes_the_median() -> None:
    from hilbridge.rerun import sensor_rate

    log = _capture(14, 0.05, 0.002)
    pos = [i for i, m in enumerate(log) if m.arbitration_id == Codec().position_id]
    m = log[pos[1]]
    log[pos[1]] = _msg(
        m.arbitration_id, bytes([m.data[0] ^ 1]) + bytes(m.data[1:]), True, m.timestamp
    )
    assert sensor_rate(log) == 20.0
    # 6 periods of 50 ms and 5 of 40 ms: the median is 50 ms
    times = [0.0]
    for i in range(11):
        times.append(times[-1] + (0.05 if i % 2 == 0 else 0.04))
    assert sensor_rate(_timed(times, [None] * 12)) == 20.0


def test_sensor_rate_skips_pairs_without_time_between_them() -> None:
    from hilbridge.rerun import sensor_rate

    times = [0.05 * i for i in range(20)]
    for i in range(2, 16, 2):
        times[i] = times[i - 1]  # stamped at one instant (a coarse clock)
    # 7 pairs at one instant (skipped), 7 of 100 ms, 5 of 50 ms: the median is 100 ms
    assert sensor_rate(_timed(times, [None] * 20)) == 10.0
