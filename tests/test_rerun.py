"""hilbridge.rerun against logs edited frame by frame, and against an independent oracle.

tests/commands/test_rerun.py runs the subcommand on whole logs; these pin what the engine
reports when a log lacks commands (issue 16, item 8) and the open-loop RMS figures to values
computed here from the log with the core alone (item 11: not a bound over the signal range).
"""

from __future__ import annotations

import dataclasses
import math

import can
import pytest
from logs_fixtures import record_demo

from hilbridge.codec import Codec, PositionFrame, WheelCommandFrame
from hilbridge.core.pipeline import ControllerCore
from hilbridge.logs import read_log
from hilbridge.rerun import RerunSetup, rerun, setup_from_sidecar

SECONDS = 0.5
TICKS = 51  # positions k = 0 .. 50


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[can.Message], dict]:
    """A short lockstep demo log (the robot's view: every frame once), and its sidecar."""
    path = tmp_path_factory.mktemp("rerun") / "run.blf"
    record_demo(path, seconds=SECONDS)
    contents = read_log(path)
    assert contents.sidecar is not None
    return list(contents.messages), contents.sidecar


def _ids() -> tuple[int, frozenset[int]]:
    codec = Codec()
    return codec.position_id, frozenset(codec.command_ids.values())


def _groups(messages: list[can.Message]) -> list[list[int]]:
    """Indices of the command frames answering each position frame (tick), in order."""
    pos_id, cmd_ids = _ids()
    groups: list[list[int]] = []
    for i, m in enumerate(messages):
        if m.arbitration_id == pos_id:
            groups.append([])
        elif m.arbitration_id in cmd_ids and groups:
            groups[-1].append(i)
    return groups


def _without(messages: list[can.Message], drop: set[int]) -> list[can.Message]:
    return [m for i, m in enumerate(messages) if i not in drop]


def test_the_demo_log_is_what_these_tests_assume(demo: tuple[list[can.Message], dict]) -> None:
    messages, sidecar = demo
    groups = _groups(messages)
    assert len(groups) == TICKS
    # each position answered by four commands; the last one's four plus the exit brake
    assert [len(g) for g in groups[:-1]] == [4] * (TICKS - 1)
    assert len(groups[-1]) in (4, 8)
    res = rerun(messages, setup_from_sidecar(sidecar), sidecar=sidecar)
    assert res.mismatches == 0 and res.first_mismatch is None
    assert res.ticks == TICKS + res.exit_brake and res.commands == 4 * res.ticks
    assert res.trailing == 0 and res.positions == TICKS


# -- 8. a log that lacks the commands of a tick that is not the last ---------------------


@pytest.mark.parametrize("tick", [0, 10, TICKS - 2])
def test_missing_commands_of_a_non_final_tick_are_mismatches(
    demo: tuple[list[can.Message], dict], tick: int
) -> None:
    messages, sidecar = demo
    groups = _groups(messages)
    edited = _without(messages, set(groups[tick]))
    res = rerun(edited, setup_from_sidecar(sidecar), sidecar=sidecar)
    assert res.mismatches > 0
    first = res.first_mismatch
    assert first is not None and first.tick == tick
    assert first.got is not None and first.expected is not None  # a later tick's frame
    assert first.t == pytest.approx(tick * 0.01)


def test_a_log_ending_without_the_last_two_ticks_commands(
    demo: tuple[list[can.Message], dict],
) -> None:
    """The log ends after the last position frame; the tick before also lacks its commands.

    The last tick's commands may be missing (the log ended before they were written): they
    are ``trailing``. The tick before had time to be logged: its four are mismatches.
    """
    messages, sidecar = demo
    groups = _groups(messages)
    end = groups[-2][0]  # drop from the first command of the second-to-last tick ...
    pos_id, _ = _ids()
    last_pos = max(i for i, m in enumerate(messages) if m.arbitration_id == pos_id)
    kept = [m for i, m in enumerate(messages) if i < end or (i == last_pos)]
    res = rerun(kept, setup_from_sidecar(sidecar), sidecar=sidecar)
    assert res.trailing == 4
    assert res.mismatches == 4
    first = res.first_mismatch
    assert first is not None and first.tick == TICKS - 2 and first.log_index == -1
    assert first.expected is None and first.got is not None
    assert not res.exit_brake


def test_only_the_last_ticks_commands_missing_is_an_exact_match(
    demo: tuple[list[can.Message], dict],
) -> None:
    messages, sidecar = demo
    groups = _groups(messages)
    cut = groups[-1][0]
    res = rerun(messages[:cut], setup_from_sidecar(sidecar), sidecar=sidecar)
    assert res.mismatches == 0 and res.trailing == 4
    assert res.ticks == TICKS and res.commands == 4 * (TICKS - 1)


def test_a_recorded_command_never_produced_is_a_mismatch(
    demo: tuple[list[can.Message], dict],
) -> None:
    """An extra command group in the middle: the re-run's timer ticks, its frames differ."""
    messages, sidecar = demo
    groups = _groups(messages)
    i = groups[20][-1]
    extra = [*messages[: i + 1], *(messages[j] for j in groups[20]), *messages[i + 1 :]]
    res = rerun(extra, setup_from_sidecar(sidecar), sidecar=sidecar)
    assert res.timer_ticks == 1
    assert res.mismatches > 0 and res.first_mismatch is not None


# -- 11. the open-loop RMS against an oracle ---------------------------------------------


def _oracle_rms(
    messages: list[can.Message], setup: RerunSetup, exit_brake: bool
) -> dict[str, dict[str, float]]:
    """RMS of (re-run - recorded) speed and angle per wheel, from the core alone.

    The core is stepped at ``k * period`` with the logged positions (a lockstep log without
    loss: every position is tracked), its wheel setpoints sent through the codec's
    quantisation; the recorded commands are decoded. Sums over every compared frame.
    """
    pos_id, cmd_ids = _ids()
    rx = Codec()
    core = ControllerCore(setup.params)
    period = 1.0 / setup.params.rate_hz
    produced: list[tuple[int, float, float]] = []  # (unit, speed, angle) per frame
    k = 0
    last = None
    for m in messages:
        if m.arbitration_id == pos_id:
            frame = rx.decode(m)
            assert isinstance(frame, PositionFrame) and frame.lost == 0
            last = core.step(k * period, frame.x, frame.y)
            produced += [(u, w.speed, w.angle) for u, w in enumerate(last.wheels)]
            k += 1
    assert last is not None
    if exit_brake:
        stop = core.stop((k - 1) * period)
        produced += [(u, w.speed, w.angle) for u, w in enumerate(stop.wheels)]

    enc, dec = Codec(), Codec()

    def quantised(unit: int, speed: float, angle: float) -> tuple[float, float]:
        dec.reset_counters()
        got = dec.decode(enc.encode(WheelCommandFrame(unit, speed, angle)).message)  # type: ignore[arg-type]
        assert isinstance(got, WheelCommandFrame)
        return got.speed, got.angle

    recorded = []
    for m in messages:
        if m.arbitration_id in cmd_ids:
            dec.reset_counters()
            got = dec.decode(m)
            assert isinstance(got, WheelCommandFrame)
            recorded.append((int(got.unit), got.speed, got.angle))
    assert len(recorded) == len(produced)
    sums = {u: [0.0, 0.0, 0] for u in range(4)}
    for (u, s, a), (u2, s2, a2) in zip(produced, recorded, strict=True):
        assert u == u2
        qs, qa = quantised(u, s, a)
        sums[u][0] += (qs - s2) ** 2
        sums[u][1] += (qa - a2) ** 2
        sums[u][2] += 1
    names = ("FL", "FR", "RL", "RR")
    return {
        names[u]: {"speed": math.sqrt(v[0] / v[2]), "angle": math.sqrt(v[1] / v[2])}
        for u, v in sums.items()
    }


@pytest.mark.parametrize(
    "change", [{"controller": "dfl"}, {"smc_k1": 4.0}, {"smc_k3": 1.0, "smc_d2": 2.0}]
)
def test_open_loop_rms_matches_the_oracle(
    demo: tuple[list[can.Message], dict], change: dict[str, object]
) -> None:
    messages, sidecar = demo
    recorded = setup_from_sidecar(sidecar)
    params = recorded.params
    if "controller" in change:
        params = dataclasses.replace(params, controller=change["controller"])
    smc = {k[4:]: v for k, v in change.items() if k.startswith("smc_")}
    if smc:
        params = dataclasses.replace(params, smc=dataclasses.replace(params.smc, **smc))
    setup = dataclasses.replace(recorded, params=params)
    res = rerun(messages, setup, sidecar=sidecar)
    assert res.mismatches > 0
    want = _oracle_rms(messages, setup, res.exit_brake)
    for wheel in ("FL", "FR", "RL", "RR"):
        assert res.rms[wheel]["speed"] == pytest.approx(want[wheel]["speed"], rel=1e-9)
        assert res.rms[wheel]["angle"] == pytest.approx(want[wheel]["angle"], rel=1e-9)
        assert res.rms[wheel]["speed"] > 0.0


def test_rms_is_zero_for_the_recorded_controller_and_nan_without_commands(
    demo: tuple[list[can.Message], dict],
) -> None:
    messages, sidecar = demo
    res = rerun(messages, setup_from_sidecar(sidecar), sidecar=sidecar)
    assert all(res.rms[w] == {"speed": 0.0, "angle": 0.0} for w in ("FL", "FR", "RL", "RR"))
    _, cmd_ids = _ids()
    positions_only = [m for m in messages if m.arbitration_id not in cmd_ids]
    res = rerun(positions_only, setup_from_sidecar(sidecar), sidecar=sidecar)
    assert res.commands == 0 and res.trailing == 4
    assert all(math.isnan(res.rms[w]["speed"]) for w in ("FL", "FR", "RL", "RR"))
    assert res.mismatches == 4 * (TICKS - 1)
