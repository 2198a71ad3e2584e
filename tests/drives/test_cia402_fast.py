"""The RPDO fast path of Cia402Drives sends exactly what canopen's PDO variables send.

The generic path is canopen's: ``rpdo["Controlword"].raw = cw``, ``rpdo[target].raw =
int(target)``, ``rpdo.transmit()``. The fast path packs both with one struct read off the
PDO's mapping. Both go out through canopen's ``network.send_message`` (the endpoint).
"""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Callable

import can
import numpy as np
import pytest
from canopen.pdo.base import PdoVariable

from hilbridge.drives.cia402 import Cia402Drives
from hilbridge.drives.cia402_states import CW
from hilbridge.drives.config import AxisConfig, DrivesConfig, WheelConfig
from hilbridge.drives.units import AxisScaling

SPEEDS = [0.0, -0.0, 1e-9, 0.5, -0.5, 3.1, -3.1, 5.0, 1e3, -1e3, 1e12, -1e12, 1e308, 2, -1]
SPEEDS += [math.nan, math.inf, -math.inf, np.float64(0.3), 0.0082, -0.0082]
ANGLES = [0.0, -0.0, 0.3, -0.3, 1.6, -1.6, 1.6000001, -1.6000001, math.pi, -math.pi, 10.0]
ANGLES += [math.nan, math.inf, -math.inf, np.float64(-0.7), 1e-12]


def _config(variant: str) -> DrivesConfig:
    if variant == "default":
        return DrivesConfig(protocol="cia402")
    if variant == "cyclic":
        return DrivesConfig(protocol="cia402", cyclic=True)
    # counts/s and counts, reversed, an offset: raw values up to int32's limits
    traction = AxisScaling(
        gear_ratio=36.0, counts_per_rev=65536.0, direction=-1, speed_unit="counts/s"
    )
    steering = AxisScaling(
        gear_ratio=120.0, counts_per_rev=2**20, direction=-1, offset=-123456.0, angle_min=-3.0
    )
    wheel = WheelConfig(AxisConfig(0, traction), AxisConfig(0, steering))
    return DrivesConfig(protocol="cia402", FL=wheel, FR=wheel, RL=wheel, RR=wheel)


def _pair(cfg: DrivesConfig) -> tuple[Cia402Drives, Cia402Drives, list[can.Message], list]:
    sent_fast: list[can.Message] = []
    sent_generic: list[can.Message] = []
    fast = Cia402Drives(cfg, sent_fast.append)
    generic = Cia402Drives(cfg, sent_generic.append)
    generic.fast_setpoints = False
    for d in (fast, generic):
        d.assume_ready(0.0)
    return fast, generic, sent_fast, sent_generic


def _same(a: list[can.Message], b: list[can.Message]) -> None:
    assert [(m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id) for m in a] == [
        (m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id) for m in b
    ]


def _same_state(fast: Cia402Drives, generic: Cia402Drives) -> None:
    for fa, ga in zip(fast.axes, generic.axes, strict=True):
        assert bytes(fa.rpdo.data) == bytes(ga.rpdo.data), fa.name
        assert (fa.last_target, fa.stopped) == (ga.last_target, ga.stopped)
    assert fast._sync_due == generic._sync_due


@pytest.mark.parametrize("variant", ["default", "cyclic", "counts"])
def test_commands_equal_the_generic_path(variant: str) -> None:
    """Thousands of ticks with usual, saturating and broken set-points, stops and restarts."""
    fast, generic, sent_fast, sent_generic = _pair(_config(variant))
    rng = random.Random(hash(variant) & 0xFFFF)
    speeds = SPEEDS + [rng.uniform(-6.0, 6.0) for _ in range(40)]
    angles = ANGLES + [rng.uniform(-2.0, 2.0) for _ in range(40)]
    frames = 0
    try:
        for k in range(2500):
            now = 0.01 * k
            roll = rng.random()
            for d in (fast, generic):
                state = random.Random(k)  # the same choices for both
                if roll < 0.01:
                    d.quick_stop(now)
                elif roll < 0.02:
                    d.recover(now)
                    d.assume_ready(now)
                elif roll < 0.05:
                    for ax in d.axes:  # the drives' heartbeats (operational), then the tick
                        n = ax.cfg.node_id
                        d.handle(
                            can.Message(arbitration_id=0x700 + n, data=[5], is_extended_id=False),
                            now,
                        )
                    d.tick(now)
                else:
                    wheels = [
                        (
                            state.choice(speeds) if state.random() < 0.5 else speeds[k % 7],
                            state.choice(angles) if state.random() < 0.3 else angles[k % 5],
                        )
                        for _ in range(4)
                    ]
                    d.command(now, wheels)
            _same(sent_fast, sent_generic)
            _same_state(fast, generic)
            frames += len(sent_fast)
            sent_fast.clear()
            sent_generic.clear()
    finally:
        fast.close()
        generic.close()
    assert frames > 2500 * 8  # every axis, every tick


CWS: list[object] = [0, 0x06, 0x07, 0x0F, CW.ENABLE_OPERATION, CW.QUICK_STOP, 0xFFFF, 0x10000]
CWS += [-1, True, 6.0, math.nan]
TARGETS: list[object] = [0, -0, 1, -1, 1.9, -1.9, 2**31 - 1, -(2**31), 2**31, -(2**31) - 1]
TARGETS += [2**31 - 0.5, 1e300, math.nan, math.inf, -math.inf, np.float64(-123.7), True]
TARGETS += [np.int64(7), "12"]


def _outcome(send: Callable[[], None], sent: list[can.Message]) -> object:
    try:
        send()
    except Exception as exc:  # noqa: BLE001 - the outcome compared is the exception's type
        return type(exc)
    return [(m.arbitration_id, bytes(m.data)) for m in sent]


def test_every_axis_at_the_limits_equals_the_generic_path() -> None:
    """Every axis, controlwords and targets at and beyond their types' limits: the same
    frames, the same bytes in the PDO, or the same exception."""
    fast, generic, sent_fast, sent_generic = _pair(_config("default"))
    packed = 0
    try:
        for fa, ga in zip(fast.axes, generic.axes, strict=True):
            for cw in CWS:
                for t in TARGETS:
                    a = _outcome(lambda: fast._send_rpdo(fa, cw, t), sent_fast)  # type: ignore[arg-type]  # noqa: B023
                    b = _outcome(lambda: generic._send_rpdo(ga, cw, t), sent_generic)  # type: ignore[arg-type]  # noqa: B023
                    assert a == b, (fa.name, cw, t)
                    assert bytes(fa.rpdo.data) == bytes(ga.rpdo.data)
                    packed += isinstance(a, list)
                    sent_fast.clear()
                    sent_generic.clear()
    finally:
        fast.close()
        generic.close()
    assert packed > 8 * 50  # most pairs are sent, the rest refused alike


def _remap(d: Cia402Drives, names: tuple[str, ...]) -> None:
    for ax in d.axes:
        ax.rpdo.clear()
        target = "Target velocity" if ax.kind == "traction" else "Target position"
        for entry in names:  # "name" or "name:bits"
            name, _, bits = entry.partition(":")
            ax.rpdo.add_variable(target if name == "target" else name, 0, int(bits or 0) or None)


@pytest.mark.parametrize(
    ("names", "fast_layout"),
    [
        (("target", "Controlword"), True),  # reversed: still one struct
        (("Controlword", "Modes of operation", "target"), False),  # not adjacent: canopen's
        (("Modes of operation", "Controlword", "target"), True),  # at byte 1
        (("Controlword",), False),  # no target: canopen raises KeyError
        (("Modes of operation:4", "Controlword", "target"), False),  # not byte-aligned
        (("Controlword:12", "target"), False),  # not the object's size
        (("Controlword:8", "target"), False),  # shorter than the object: target at byte 1
    ],
)
def test_other_mappings_equal_the_generic_path(names: tuple[str, ...], fast_layout: bool) -> None:
    """A map other than _map_pdos' is read off the map (or left to canopen), and a remap
    after the first write is seen."""
    fast, generic, sent_fast, sent_generic = _pair(_config("default"))
    try:
        for step in range(2):
            if step == 1:
                for d in (fast, generic):
                    _remap(d, names)
            for fa, ga in zip(fast.axes, generic.axes, strict=True):
                for cw, t in ((0x0F, 1234), (0x06, -98765), (0x1F, 2**31 - 1)):
                    a = _outcome(lambda: fast._send_rpdo(fa, cw, t), sent_fast)  # noqa: B023
                    b = _outcome(lambda: generic._send_rpdo(ga, cw, t), sent_generic)  # noqa: B023
                    assert a == b
                    assert bytes(fa.rpdo.data) == bytes(ga.rpdo.data)
                    sent_fast.clear()
                    sent_generic.clear()
                assert fa.layout is not None
                assert (fa.layout.struct is not None) == (fast_layout or step == 0)
    finally:
        fast.close()
        generic.close()


def test_a_value_beyond_the_objects_limits_keeps_canopens_warning(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """LowLimit/HighLimit of an EDS: canopen warns and sends; so does the fast path's fallback."""
    fast, generic, sent_fast, sent_generic = _pair(_config("default"))
    try:
        logs = []
        for d in (fast, generic):
            ax = d.axes[0]
            ax.node.object_dictionary["Target velocity"].max = 3000
            caplog.clear()
            with caplog.at_level(logging.WARNING, logger="canopen"):
                d._send_rpdo(ax, 0x0F, 2999)
                d._send_rpdo(ax, 0x0F, 3001)
            logs.append([r.getMessage() for r in caplog.records])
        assert logs[0] == logs[1] == ["Value 3001 is greater than max value 3000"]
        _same(sent_fast, sent_generic)
        assert fast.axes[0].layout is not None and fast.axes[0].layout.t_lim[1] == 3000
    finally:
        fast.close()
        generic.close()


def test_the_fast_path_is_the_one_used(monkeypatch: pytest.MonkeyPatch) -> None:
    """A tick's RPDOs are packed without canopen's PDO variables, and still sent by
    canopen's network.send_message."""
    fast, generic, sent_fast, _ = _pair(_config("default"))

    def generic_path(self: object, data: bytes) -> None:
        raise AssertionError("generic path")

    through: list[int] = []
    send_message = fast.network.send_message

    def endpoint(can_id: int, data: bytes, remote: bool = False) -> None:
        through.append(can_id)
        send_message(can_id, data, remote)

    monkeypatch.setattr(PdoVariable, "set_data", generic_path)
    monkeypatch.setattr(fast.network, "send_message", endpoint)
    try:
        wheels = [(1.0, 0.3), (1.0, -0.3), (-0.5, 0.0), (2.0, 1.6)]
        fast.command(0.01, wheels)
        assert len(sent_fast) == 12 and through == [m.arbitration_id for m in sent_fast]
        with pytest.raises(AssertionError, match="generic path"):
            generic.command(0.01, wheels)
    finally:
        fast.close()
        generic.close()


def test_canopen_debug_logging_takes_canopens_path(caplog: pytest.LogCaptureFixture) -> None:
    """With canopen's PDO logs at DEBUG, each write is canopen's (its debug lines appear)."""
    fast, generic, sent_fast, sent_generic = _pair(_config("default"))
    try:
        with caplog.at_level(logging.DEBUG, logger="canopen.variable"):
            fast.command(0.01, [(1.0, 0.3)] * 4)
        writes = [r for r in caplog.records if r.name == "canopen.variable"]
        assert len(writes) == 2 * 12  # controlword and target of each RPDO
        generic.command(0.01, [(1.0, 0.3)] * 4)
        _same(sent_fast, sent_generic)
    finally:
        fast.close()
        generic.close()


def test_a_map_completed_after_a_write_is_read_again() -> None:
    """The layout belongs to the map it was read off: a variable added later (the same map
    object) is seen, and the fast path takes over once both are mapped."""
    fast, generic, sent_fast, sent_generic = _pair(_config("default"))
    try:
        for d in (fast, generic):
            _remap(d, ("Controlword",))
        fa, ga = fast.axes[0], generic.axes[0]
        for d, ax in ((fast, fa), (generic, ga)):
            with pytest.raises(KeyError):
                d._send_rpdo(ax, 0x0F, 5)
        assert fa.layout is not None and fa.layout.struct is None
        for ax in (fa, ga):
            ax.rpdo.add_variable("Target velocity")
        fast._send_rpdo(fa, 0x0F, -5)
        generic._send_rpdo(ga, 0x0F, -5)
        _same(sent_fast, sent_generic)
        assert fa.layout.struct is not None and bytes(fa.rpdo.data) == bytes.fromhex("0f00fbffffff")
    finally:
        fast.close()
        generic.close()
