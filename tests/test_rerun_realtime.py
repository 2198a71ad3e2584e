"""Real-time re-run: the controller's timer decisions reconstructed from a capture.

The captures here are made on a simulated clock (tests/cosim.py): the robot runs its real-time
loop and stalls on purpose, so the capture holds known coasts and stops (command frames sent
without a new position frame, stamped with the controller's clock). The re-run must
reproduce every command bit for bit from the capture alone, decide its timing from it, and,
when the capture's timestamps of a tick are late (a node preempted between deciding and
sending), reconstruct the decision and say why.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import can
import pytest
from cosim import cosim_pair  # tests/ is on pythonpath (pyproject)

from hilbridge.codec import Codec
from hilbridge.core.params import ControllerParams
from hilbridge.core.safety import SafetyParams
from hilbridge.nodes.robot import RobotNode
from hilbridge.rerun import RerunSetup, decide_timing, rerun

PERIOD = 0.01
# robot period k -> stall (periods): a late frame, coasts, a stop and a recovery
STALLS = {50: 1.7, 120: 2.6, 200: 6.3, 320: 0.6}


def capture(rate_hz: float = 100.0) -> tuple[list[can.Message], int, int]:
    """A real-time capture of both nodes (the controller's view, as candump would see it).

    Returns (messages, timer ticks the controller made, its coasts).
    """
    period = 1.0 / rate_hz
    frames: list[can.Message] = []
    with cosim_pair(
        ControllerParams(rate_hz=rate_hz),
        stamp_controller=True,
        timestamps=True,  # its event times are the frames' bus timestamps, as on a real bus
        listeners=[frames.append],
    ) as (robot, controller, _, sim):

        def script(r: RobotNode) -> None:
            stall = STALLS.get(r.k)
            if stall is not None:
                sim.advance(stall * period)  # the controller keeps running meanwhile

        robot.run(duration=4.0, on_period=script)
        return frames, controller.timer_ticks, controller.core.coasts


def setup(lockstep: bool = False, rate_hz: float = 100.0) -> RerunSetup:
    return RerunSetup(
        ControllerParams(rate_hz=rate_hz), SafetyParams(), lockstep=lockstep, source="test"
    )


def commands(messages: list[can.Message]) -> list[can.Message]:
    ids = set(Codec().command_ids.values())
    return [m for m in messages if m.arbitration_id in ids]


def test_synthetic_capture_with_known_coasts_reruns_exactly() -> None:
    msgs, timer_ticks, coasts = capture()
    assert timer_ticks > 5 and coasts > 3  # the stalls made the timer tick
    res = rerun(msgs, setup())
    assert res.mismatches == 0, res.first_mismatch
    assert res.timer_ticks == timer_ticks  # each tick found in the capture
    assert res.reconstructed == []  # nothing ambiguous
    assert res.matched == res.recorded == len(commands(msgs)) and res.bit_exact == 1.0
    # and the same capture re-run as lockstep does not match: the timing matters
    assert rerun(msgs, setup(lockstep=True)).mismatches > 0


def test_late_tick_is_reconstructed_and_explained() -> None:
    """A timer tick whose commands went out 1.6 periods after its deadline (the controller
    was preempted while sending): read at face value its time is a later deadline's."""
    codec = Codec()
    cmd_ids = set(codec.command_ids.values())
    frames: list[can.Message] = []
    with cosim_pair(stamp_controller=True, timestamps=True, listeners=[frames.append]) as (
        robot,
        controller,
        clock,
        sim,
    ):
        bus = controller.endpoint.bus
        state = {"delayed": False}

        def before_send(msg: can.Message) -> None:
            # the first command of the second timer tick of the silence: 16 ms pass
            second_tick = controller.k is not None and controller.timer_ticks == 2
            if msg.arbitration_id == min(cmd_ids) and second_tick and not state["delayed"]:
                state["delayed"] = True
                clock.t += 1.6 * PERIOD

        bus.before_send = before_send  # type: ignore[attr-defined]

        def script(r: RobotNode) -> None:
            if r.k == 100:
                sim.advance(8.3 * PERIOD)  # a long silence: the controller's timer ticks

        robot.run(duration=2.0, on_period=script)
    assert state["delayed"]
    plain = rerun(frames, setup(), reconstruct=False)
    assert plain.mismatches > 0  # at face value the tick is a later deadline's
    res = rerun(frames, setup())
    assert res.mismatches == 0, res.first_mismatch
    assert len(res.reconstructed) == 1
    why = res.reconstructed[0]["reason"]
    assert "after its deadline" in why and "deadline +0" in why, why


def test_every_mismatch_has_a_reason() -> None:
    msgs, _, _ = capture()
    # another controller's commands: an exact comparison fails, every mismatch explained
    other = dataclasses.replace(setup(), params=ControllerParams(controller="dfl"))
    res = rerun(msgs, other)
    assert res.mismatches > 0
    assert sum(res.reasons.values()) == res.mismatches
    assert all(d.reason for d in res.mismatch_list)
    first = res.mismatch_list[0].reason
    assert "differs" in first
    assert any("follows the difference" in r for r in res.reasons)


def test_timing_decided_from_the_capture() -> None:
    msgs, _, _ = capture()
    d = decide_timing(msgs, PERIOD)
    assert d.mode == "realtime" and d.source == "auto" and d.rate_hz is None, d
    # the same capture at 20 Hz: real time, and the rate is the capture's
    msgs20, _, _ = capture(rate_hz=20.0)
    d20 = decide_timing(msgs20, PERIOD)
    assert d20.mode == "realtime" and d20.rate_hz == pytest.approx(20.0), d20
    res = rerun(msgs20, setup(rate_hz=20.0))
    assert res.mismatches == 0
    # lockstep: each frame right after the answer to the last, faster than the sensor
    squeezed = []
    t0 = msgs[0].timestamp
    for m in msgs:
        squeezed.append(
            can.Message(
                timestamp=t0 + (m.timestamp - t0) * 0.03,
                arbitration_id=m.arbitration_id,
                data=m.data,
                is_extended_id=False,
            )
        )
    assert decide_timing(squeezed, PERIOD).mode == "lockstep"
    assert math.isfinite(d.rate_hz or 0.0)


@pytest.mark.slow
def test_capture_with_a_sensor_outage_converted_by_logconvert_reruns_exactly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A real-time .blf with a 0.5 s sensor outage (SAFE_STOP, hold, recovery), converted to
    candump format by python-can's logconvert, re-runs bit for bit with ``--timing auto`` and
    no sidecar: the timer decisions of the outage are reconstructed from the capture."""
    from hilbridge.cli import main
    from hilbridge.logs import RunLog

    blf = tmp_path / "run.blf"
    with (
        RunLog(blf, {"command": "test", "mode": "realtime"}) as run_log,
        cosim_pair(stamp_controller=True, timestamps=True, listeners=[run_log]) as (
            robot,
            controller,
            _,
            _,
        ),
    ):

        def script(r: RobotNode) -> None:
            # after publishing frame k: frames 200 .. 249 (2.0 s to 2.5 s) are not sent
            r.sensor_fault = "silent" if 199 <= r.k < 249 else None

        robot.run(duration=4.0, on_period=script)
        stops = controller.core.stops
        safe_stops = sum(
            1 for tr in controller.safety.transitions if tr.to_state.name == "SAFE_STOP"
        )
    assert stops > 10 and safe_stops == 1  # the outage stopped the robot, once
    log = tmp_path / "run.log"
    # as a user converts it: python -m can.logconvert run.blf run.log
    subprocess.run([sys.executable, "-m", "can.logconvert", str(blf), str(log)], check=True)
    assert not log.with_name("run.log.json").exists()  # no sidecar: the capture alone
    capsys.readouterr()
    status = main(["rerun", str(log), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["timing"]["mode"] == "realtime" and out["timing"]["source"] == "auto", out["timing"]
    assert out["timer_ticks"] > 10
    assert out["mismatches"] == 0 and out["matched"] == out["recorded"] > 1500, out["reasons"]
    assert status == 0
    # (and the timing matters: the same capture re-run on sensor time does not match)
    assert main(["rerun", str(log), "--json", "--timing", "lockstep"]) == 1
    assert json.loads(capsys.readouterr().out)["mismatches"] > 0


def test_sensor_rate_from_the_counters_despite_missed_deadlines() -> None:
    """The stalls make the robot miss deadlines (counters skipped): the rate is still its own."""
    from hilbridge.rerun import sensor_rate

    msgs, _, _ = capture()
    assert sensor_rate(msgs) == 100.0
    msgs20, _, _ = capture(rate_hz=20.0)
    assert sensor_rate(msgs20) == 20.0
    # every other position frame lost on its way: the spacing doubles, the rate does not
    pos_id = Codec().position_id
    thinned, n = [], 0
    for m in msgs20:
        if m.arbitration_id == pos_id:
            n += 1
            if n % 2:
                continue
        thinned.append(m)
    assert sensor_rate(thinned) == 20.0
    assert sensor_rate(msgs20[:5]) is None  # too few frames to tell


def test_timing_realtime_option_reruns_a_capture_at_its_own_rate(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--timing realtime`` on a 20 Hz capture without a sidecar: the capture's rate, not the
    configured 100 Hz (which would make every tick's time wrong)."""
    from hilbridge.cli import main

    msgs, _, _ = capture(rate_hz=20.0)
    log = tmp_path / "capture20.log"
    with can.Logger(log) as writer:
        for m in msgs:
            writer.on_message_received(m)
    capsys.readouterr()
    status = main(["rerun", str(log), "--timing", "realtime", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["parameters"] == "capture" and out["lockstep"] is False
    assert out["mismatches"] == 0 and out["matched"] == out["recorded"] > 0, out["reasons"]
    assert status == 0
    # at the configured rate it does not match: the rate taken from the capture mattered
    assert main(["rerun", str(log), "--timing", "realtime", "--set", "controller.rate_hz=100"]) == 1


def backlog_capture(unread: int, rate_hz: float = 20.0) -> tuple[list[can.Message], int]:
    """A candump-style capture (every frame once, as on the bus) of a run whose controller
    stopped reading ``unread`` periods before the robot's end (a loaded machine), then was
    told to stop: its exit brake commands follow frames it never read.

    Returns (messages, position frames the controller did not read).
    """
    frames: list[can.Message] = []

    def on_bus(msg: can.Message) -> None:
        if not msg.is_rx:
            frames.append(msg)

    with cosim_pair(ControllerParams(rate_hz=rate_hz), stamp_controller=True, timestamps=True) as (
        robot,
        controller,
        _,
        _,
    ):
        robot.endpoint.listeners.append(on_bus)
        controller.endpoint.listeners.append(on_bus)
        n = math.floor(20.0 * rate_hz + 1e-9) + 1
        read = {"positions": 0}

        def script(r: RobotNode) -> None:
            if r.k == n - unread:
                read["positions"] = controller.k + 1 if controller.k is not None else 0
                controller.poll = lambda timeout=None: False  # type: ignore[method-assign]

        robot.run(duration=20.0, on_period=script)
        controller.exit_commands()  # SIGTERM: brake on exit, the backlog unread
    frames.sort(key=lambda m: m.timestamp)
    for m in frames:
        m.is_rx = True  # candump: everything received
    pos_id = Codec().position_id
    sent = sum(1 for m in frames if m.arbitration_id == pos_id)
    return frames, sent - read["positions"]


@pytest.mark.parametrize("unread", [1, 18])
def test_a_controller_that_stopped_with_frames_unread(unread: int) -> None:
    """The VM's "72 extra re-run commands after the last recorded command": the capture
    holds position frames the controller never read (it was behind when it was stopped);
    the re-run acts on the frames it read and compares its exit brake commands."""
    msgs, not_read = backlog_capture(unread)
    assert not_read >= unread
    res = rerun(msgs, setup(rate_hz=20.0))
    assert res.mismatches == 0, (res.reasons, res.first_mismatch)
    assert res.exit_brake and res.matched == res.recorded == len(commands(msgs))
    assert res.unread_at_exit >= not_read  # (with the robot's other frames after them)
    pos_id = Codec().position_id  # (once: a Codec parses the DBC)
    assert res.positions == sum(1 for m in msgs if m.arbitration_id == pos_id) - not_read


def test_a_last_group_that_is_no_exit_brake_stays_a_mismatch() -> None:
    """Not read, or answered wrongly? Only an exit brake says the frames were not read."""
    msgs, _ = backlog_capture(1)
    ids = set(Codec().command_ids.values())
    last = max(i for i, m in enumerate(msgs) if m.arbitration_id in ids)
    data = bytearray(msgs[last].data)
    data[2] ^= 0x40  # another speed (CRC not refreshed: the payload simply differs)
    msgs[last] = can.Message(
        timestamp=msgs[last].timestamp,
        arbitration_id=msgs[last].arbitration_id,
        data=bytes(data),
        is_extended_id=msgs[last].is_extended_id,
        is_rx=True,
    )
    res = rerun(msgs, setup(rate_hz=20.0), reconstruct=False)  # (no timer decision here)
    assert res.mismatches > 0 and res.unread_at_exit == 0
