"""The ``dbc`` backend: our own frames as one protocol of the registry, beside cia402/odrive.

The controller node reaches the wheels only through :class:`hilbridge.drives.base.Drives`:
with ``dbc`` too (the same calls, the same bytes as the codec's generic path), and its
source names no protocol.
"""

from __future__ import annotations

import ast
import math
import re
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path

import can
import pytest

import hilbridge.drives.dbc as dbc_module
from hilbridge.codec import (
    Codec,
    DriveStatusFrame,
    DriveUnit,
    PositionFrame,
    Rejection,
    WheelCommandFrame,
)
from hilbridge.core.safety import ControllerState
from hilbridge.drives.base import BACKENDS, Drives, drives_class, open_drives, twin_class
from hilbridge.drives.config import PROTOCOLS, DrivesConfig
from hilbridge.drives.dbc import DbcDrives, DbcTwin
from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.robot import RobotNode
from hilbridge.sdnotify import SystemdNotifier

SRC = Path(__file__).resolve().parents[2] / "src" / "hilbridge"


def test_registry_lists_the_three_protocols_of_the_config() -> None:
    assert sorted(BACKENDS) == ["cia402", "dbc", "odrive"]
    assert sorted(PROTOCOLS) == sorted(BACKENDS)  # what [drives] accepts is what exists
    for name in PROTOCOLS:
        cls = drives_class(name)
        assert issubclass(cls, Drives) and cls.name == name
    assert drives_class("dbc") is DbcDrives
    for name in PROTOCOLS:  # every protocol has its twin (dbc: DbcTwin, our drive units)
        assert twin_class(name).name == name
    assert twin_class("dbc") is DbcTwin


def test_unknown_protocol_names_the_known_ones() -> None:
    with pytest.raises(ValueError) as info:
        drives_class("canopen")
    assert str(info.value) == "drives: unknown protocol 'canopen' (known: cia402, dbc, odrive)"
    with pytest.raises(ValueError, match="known: cia402, dbc, odrive"):
        twin_class("canopen")


def _command_ids(codec: Codec) -> set[int]:
    return set(codec.command_ids.values())


def test_dbc_command_sends_the_generic_paths_bytes_and_counts_saturation() -> None:
    codec, reference = Codec(), Codec()  # the same E2E counter sequence on both
    sent: list[can.Message] = []
    saturated: Counter[str] = Counter()
    drives = open_drives(DrivesConfig(), sent.append, codec, saturated)
    assert isinstance(drives, DbcDrives) and drives.codec is codec
    cases = [
        [(0.5, 0.1), (-0.25, -0.2), (1.0, 0.0), (0.0, 1.5)],
        [(9.0, 0.0), (-9.0, 2.0), (0.001, -2.0), (5.0, 1.6)],  # out of range: saturated
        [(0.0, 0.3), (0.0, -0.3), (0.0, 0.7), (0.0, -0.7)],
    ]
    want_sat: Counter[str] = Counter()
    for i, wheels in enumerate(cases * 7):  # past the counter's wrap (16)
        brake = i % 3 == 2
        drives.command(float(i), wheels, brake)
        for unit, (speed, angle) in enumerate(wheels):
            enc = reference.encode(WheelCommandFrame(DriveUnit(unit), speed, angle, True, brake))
            got = sent[4 * i + unit]
            assert got.arbitration_id == enc.message.arbitration_id
            assert bytes(got.data) == bytes(enc.message.data), (i, unit)
            want_sat.update(enc.saturated)
    assert len(sent) == 4 * len(cases) * 7
    assert saturated == want_sat and saturated  # the out-of-range case saturates
    # the robot's codec accepts every one (CRC, counter) with the set-points and brake
    robot = Codec()
    frames = [robot.decode(m) for m in sent[:8]]
    assert all(isinstance(f, WheelCommandFrame) for f in frames), frames
    assert [f.speed for f in frames[:4]] == pytest.approx([0.5, -0.25, 1.0, 0.0])  # type: ignore[union-attr]


def test_dbc_quick_stop_zero_speed_brake_steering_held() -> None:
    sent: list[can.Message] = []
    drives = DbcDrives(DrivesConfig(), sent.append)
    drives.command(0.0, [(1.0, 0.1), (1.0, -0.2), (1.0, 0.3), (1.0, -0.4)])
    sent.clear()
    drives.quick_stop(0.01)
    robot = Codec()
    robot.reset_counters()
    frames = [robot.decode(m) for m in sent]
    assert not any(isinstance(f, Rejection) for f in frames)
    assert [(f.speed, f.brake) for f in frames] == [(0.0, True)] * 4  # type: ignore[union-attr]
    assert [f.angle for f in frames] == pytest.approx([0.1, -0.2, 0.3, -0.4])  # type: ignore[union-attr]


def test_dbc_backend_has_no_startup_and_names_its_frames() -> None:
    codec = Codec()
    drives = DbcDrives(DrivesConfig(), lambda msg: None, codec)
    assert drives.ready and not drives.startup and drives.service_interval == math.inf
    assert drives.receive_ids() == frozenset()  # DriveStatus: the node's codec decodes them
    ids = drives.setpoint_ids()
    assert {fid: w for fid, (w, _) in ids.items()} == {
        fid: int(u) for u, fid in codec.command_ids.items()
    }
    assert sorted(name for _, name in ids.values()) == [
        f"WheelCmd_{u}" for u in ["FL", "FR", "RL", "RR"]
    ]
    assert drives.sent_ids() == frozenset(codec.command_ids.values())
    uses = {u.can_id: u.user for u in drives.id_uses()}
    assert set(uses) == _command_ids(codec) | set(codec.drive_status_ids.values())
    assert uses[codec.command_ids[DriveUnit.RR]] == "DBC WheelCmd_RR"
    traffic = {t.name: t for t in drives.traffic(100.0)}
    assert len(traffic) == 8 and traffic["DriveStatus_FL"].tick_divider == 2
    # feedback: none until a status arrives, then the status's values
    assert all(math.isnan(a.value) and not a.ready for a in drives.feedback())
    drives.observe(DriveStatusFrame(DriveUnit.FR, 0.75, -0.125, True, False, False, False), 0.5)
    drives.observe(DriveStatusFrame(DriveUnit.RL, 0.0, 0.0, True, False, False, True), 0.5)
    fb = {a.axis: a for a in drives.feedback()}
    assert len(fb) == 8
    assert fb["FR traction"].value == 0.75 and fb["FR steering"].value == -0.125
    assert fb["FR traction"].ready and fb["FR traction"].state == "enabled"
    assert not fb["RL steering"].ready and fb["RL steering"].state == "fault"
    drives.tick(1.0)
    # (behaviour change, issue 12 item 4: a Fault bit is a drive fault; see test_dbc_faults.py)
    assert [str(f) for f in drives.poll_faults()] == [
        "RL drive unit: fault_bit: DriveStatus_RL Fault set"
    ]
    assert not drives.ready


class _Spy(DbcDrives):
    """The dbc backend, recording what the node asks of it."""

    calls: list[tuple[float, tuple[tuple[float, float], ...], bool]]

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.calls = []

    def command(
        self, now: float, wheels: Sequence[tuple[float, float]], brake: bool = False
    ) -> None:
        self.calls.append((now, tuple(wheels), brake))
        super().command(now, wheels, brake)


def test_controller_reaches_our_drive_units_only_through_the_backend(
    make_bus: Callable[[], can.BusABC], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(dbc_module, "DbcDrives", _Spy)  # what the registry imports
    sent: list[can.Message] = []
    ctrl = ControllerNode(
        make_bus(),
        lockstep=True,
        brake_on_exit=False,
        listeners=[sent.append],
        notifier=SystemdNotifier(None),
    )
    robot = RobotNode(make_bus(), lockstep=True)
    spy = ctrl.drives
    assert isinstance(spy, _Spy) and spy.codec is ctrl.codec
    for _ in range(150):  # one thread: robot, controller, robot (as the scenarios do)
        robot.publish()
        while ctrl.poll(0):
            pass
        robot.collect(0.0)
        robot.advance()
    assert ctrl.state is ControllerState.TRACKING
    ticks = ctrl.core.ticks + ctrl.core.coasts + ctrl.core.stops
    assert len(spy.calls) == ticks > 100
    assert all(len(w) == 4 and not brake for _, w, brake in spy.calls)
    commands = [m for m in sent if not m.is_rx and m.arbitration_id in _command_ids(ctrl.codec)]
    assert len(commands) == 4 * len(spy.calls)  # every WheelCmd frame came from the backend
    assert robot.commands_rx == len(commands) and robot.commands_invalid == 0
    # the last set-points are what the core computed, and the robot's statuses are the
    # backend's feedback
    last = ctrl.last_out
    assert last is not None
    assert spy.calls[-1][1] == tuple((w.speed, w.angle) for w in last.wheels)
    s = ctrl.summary()["drives"]
    assert s["protocol"] == "dbc" and s["ready"] and s["faults"] == []
    assert len(s["axes"]) == 8 and all(a["ready"] and math.isfinite(a["value"]) for a in s["axes"])
    # the end of the loop: zero speed with the brake flag, through the backend too
    ctrl.exit_commands()
    assert spy.calls[-1][2] is True and all(speed == 0.0 for speed, _ in spy.calls[-1][1])


def _code_strings_and_names(path: Path) -> tuple[list[str], set[str]]:
    """String constants that are not docstrings, and every name and attribute used."""
    tree = ast.parse(path.read_text())
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    strings = [
        n.value
        for n in ast.walk(tree)
        if isinstance(n, ast.Constant) and isinstance(n.value, str) and id(n) not in docstrings
    ]
    names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)}
    names |= {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    names |= {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
    return strings, names


def test_controller_node_has_no_protocol_branch() -> None:
    strings, names = _code_strings_and_names(SRC / "nodes" / "controller.py")
    protocols = re.compile(r"\b(dbc|cia402|odrive)\b")
    assert [s for s in strings if protocols.search(s)] == []
    # nor our command frames by any other way than the backend
    assert not names & {
        "WheelCommandFrame",
        "DriveStatusFrame",
        "send_wheels",
        "encode_wheel",
        "command_ids",
        "drive_status_ids",
        "protocol",
    }
    assert "open_drives" in names and "command" in names


def test_robot_node_has_no_protocol_branch() -> None:
    """`hilbridge robot --drives dbc|cia402|odrive`: one code path, the twin's (DbcTwin for
    our frames); the old node's own DriveStatus path and its `twin is None` branches fail."""
    strings, names = _code_strings_and_names(SRC / "nodes" / "robot.py")
    protocols = re.compile(r"\b(dbc|cia402|odrive)\b")
    assert [s for s in strings if protocols.search(s)] == []
    assert not names & {"DriveStatusFrame", "twin_class", "drive_status_ids", "protocol"}
    assert "open_twin" in names
    tree = ast.parse((SRC / "nodes" / "robot.py").read_text())
    compares_to_none = [
        n
        for n in ast.walk(tree)
        if isinstance(n, ast.Compare)
        and isinstance(n.left, ast.Attribute)
        and n.left.attr == "twin"
        and any(isinstance(c, ast.Constant) and c.value is None for c in n.comparators)
    ]
    assert compares_to_none == []


def test_dbc_twin_answers_our_frames_with_the_nodes_codec() -> None:
    from hilbridge.core.drive import DriveParams, DriveUnitModel

    sent: list[can.Message] = []
    codec, controller = Codec(), Codec()
    models = [DriveUnitModel(DriveParams(), 0.01) for _ in range(4)]
    twin = DbcTwin(DrivesConfig(), sent.append, models, codec, period=0.01)
    assert not twin.startup and twin.status_every == 2
    assert twin.receive_ids() == frozenset(codec.command_ids.values())
    for unit, (speed, brake) in enumerate(
        [(0.5, False), (-0.25, False), (1.0, True), (0.0, False)]
    ):
        msg = controller.encode(WheelCommandFrame(DriveUnit(unit), speed, 0.1 * unit, True, brake))
        assert twin.handle(msg.message, 0.0)
    assert twin.take_setpoints() == [0, 1, 2, 3] and twin.take_setpoints() == []
    assert twin.setpoint(1) == pytest.approx((-0.25, 0.1, True))
    assert twin.setpoint(2)[2] is False  # a brake command ramps the wheel down
    bad = controller.encode(WheelCommandFrame(DriveUnit.FL, 0.5, 0.0)).message
    bad.data[0] ^= 0xFF  # CRC
    assert twin.handle(bad, 0.0) and twin.take_setpoints() == []
    assert codec.rejections["crc"] == 1  # counted by the node's codec
    assert not twin.handle(controller.encode(PositionFrame(0.0, 0.0)).message, 0.0)
    twin.tick(0.01)  # k = 1: no status
    assert sent == []
    twin.inject("silent", "FR")
    twin.inject("fault_bit", "RL", now=0.02)
    twin.tick(0.02)  # k = 2: FL, RL, RR
    frames = [controller.decode(m) for m in sent]
    assert [f.unit for f in frames] == [DriveUnit.FL, DriveUnit.RL, DriveUnit.RR]  # type: ignore[union-attr]
    assert frames[1].fault and not frames[1].enabled and not frames[1].watchdog  # type: ignore[union-attr]
    assert not frames[0].fault  # type: ignore[union-attr]
    with pytest.raises(ValueError, match="emulate fault_bit, silent, not 'emcy'"):
        twin.inject("emcy", "FL")
