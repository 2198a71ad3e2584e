"""OdriveDrives' set-points through the codec's struct encoder equal cantools' encode."""

from __future__ import annotations

import math
import random
import struct

import can
import numpy as np
import pytest

from hilbridge.codec.odrive import AXIS_STATE_CLOSED_LOOP_CONTROL
from hilbridge.drives.config import AxisConfig, DrivesConfig, WheelConfig
from hilbridge.drives.odrive import OdriveDrives
from hilbridge.drives.units import AxisScaling

SPEEDS = [0.0, -0.0, 1e-9, 0.5, -0.5, 3.1, -3.1, 5.0, 1e3, -1e3, 1e30, -1e30, 1e37, 1e308]
SPEEDS += [2, -1, math.nan, math.inf, -math.inf, np.float64(0.3), 1e-45, -1e-320]
ANGLES = [0.0, -0.0, 0.3, -0.3, 1.6, -1.6, 1.6000001, -1.6000001, math.pi, -math.pi, 10.0]
ANGLES += [math.nan, math.inf, -math.inf, np.float64(-0.7), 1e-12, 1e-42]


def _config(variant: str) -> DrivesConfig:
    if variant == "default":
        return DrivesConfig(protocol="odrive")
    # a large gear, reversed, an offset: raw values far from 1
    traction = AxisScaling(gear_ratio=1e30, direction=-1)
    steering = AxisScaling(gear_ratio=7.5, direction=-1, offset=-0.25, angle_max=3.0)
    wheel = WheelConfig(AxisConfig(0, traction), AxisConfig(0, steering))
    return DrivesConfig(protocol="odrive", FL=wheel, FR=wheel, RL=wheel, RR=wheel)


def _pair(cfg: DrivesConfig) -> tuple[OdriveDrives, OdriveDrives, list, list]:
    sent_fast: list[can.Message] = []
    sent_generic: list[can.Message] = []
    fast = OdriveDrives(cfg, sent_fast.append)
    generic = OdriveDrives(cfg, sent_generic.append)
    generic.fast_setpoints = False
    for d in (fast, generic):
        d.assume_ready(0.0)
    return fast, generic, sent_fast, sent_generic


def _frames(sent: list[can.Message]) -> list[tuple[int, bytes, int, bool]]:
    return [(m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id) for m in sent]


def _heartbeats(d: OdriveDrives, now: float) -> None:
    """Heartbeats (closed loop, no error: the axes stay ready) and encoder estimates (a
    stopped or NaN-commanded steering axis holds the estimated position)."""
    for i, a in enumerate(d.axes):
        state = AXIS_STATE_CLOSED_LOOP_CONTROL.to_bytes(1, "little")
        estimates = struct.pack("<ff", math.sin(now + i), math.cos(now))
        for cmd, data in ((0x001, bytes(4) + state + bytes(3)), (0x009, estimates)):
            msg = can.Message(
                arbitration_id=a.cfg.node_id << 5 | cmd, data=data, is_extended_id=False
            )
            d.handle(msg, now)


@pytest.mark.parametrize("variant", ["default", "scaled"])
def test_setpoints_equal_the_generic_path(variant: str) -> None:
    """Thousands of ticks: usual, saturating and broken set-points, stops, restarts, the
    watchdog feed of tick(): the same frames from both paths."""
    fast, generic, sent_fast, sent_generic = _pair(_config(variant))
    rng = random.Random(len(variant))
    speeds = SPEEDS + [rng.uniform(-6.0, 6.0) for _ in range(40)]
    angles = ANGLES + [rng.uniform(-2.0, 2.0) for _ in range(40)]
    frames = 0
    for k in range(2500):
        now = 0.01 * k
        roll = rng.random()
        for d in (fast, generic):
            state = random.Random(k)
            if roll < 0.01:
                d.quick_stop(now)
            elif roll < 0.02:
                d.recover(now)
                d.assume_ready(now)
            elif roll < 0.06:
                _heartbeats(d, now + 0.1)
                d.tick(now + 0.1)  # past half the watchdog: the set-points again
            else:
                _heartbeats(d, now)
                wheels = [
                    (
                        state.choice(speeds) if state.random() < 0.5 else speeds[k % 7],
                        state.choice(angles) if state.random() < 0.3 else angles[k % 5],
                    )
                    for _ in range(4)
                ]
                d.command(now, wheels)
        assert _frames(sent_fast) == _frames(sent_generic), k
        assert [a.last_sent for a in fast.axes] == [a.last_sent for a in generic.axes]
        frames += len(sent_fast)
        sent_fast.clear()
        sent_generic.clear()
    assert frames > 2500 * 8 * 0.9  # every axis, nearly every tick


def test_every_axis_has_a_struct_encoder() -> None:
    d = OdriveDrives(DrivesConfig(protocol="odrive"), lambda msg: None)
    for a in d.axes:
        assert a.setpoint is not None and a.setpoint.node_id == a.cfg.node_id
        want = "Input_Vel" if a.kind == "traction" else "Input_Pos"
        assert a.setpoint.signal == want


def test_the_fast_path_is_the_one_used(monkeypatch: pytest.MonkeyPatch) -> None:
    """A tick's eight set-points are packed without cantools (nor the codec's encode)."""
    fast, generic, sent_fast, sent_generic = _pair(_config("default"))

    def generic_path(*args: object, **kwargs: object) -> object:
        raise AssertionError("generic path")

    wheels = [(1.0, 0.3), (1.0, -0.3), (-0.5, 0.0), (2.0, 1.6)]
    generic.command(0.01, wheels)
    for d in (fast, generic):
        monkeypatch.setattr(d.codec, "encode", generic_path)
        monkeypatch.setattr(d.codec, "encode_values", generic_path)
    fast.command(0.01, wheels)
    assert _frames(sent_fast) == _frames(sent_generic) and len(sent_fast) == 8
    with pytest.raises(AssertionError, match="generic path"):
        generic.command(0.02, wheels)
