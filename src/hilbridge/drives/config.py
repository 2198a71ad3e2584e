"""The ``[drives]`` parameters: protocol, node IDs of both axes per wheel, scaling, limits,
heartbeat and watchdog times (frozen dataclasses, validated at construction; loaded by
:mod:`hilbridge.config` like every other table, errors name the field, e.g.
``drives.FR.steering.node_id``).

A node ID of 0 and the unit ``"auto"`` take the protocol's default layout (CiA 402: traction
nodes 1, 3, 5, 7 and steering 2, 4, 6, 8, velocity in counts/s and position in counts;
ODrive: traction 0x10, 0x12, 0x14, 0x16 and steering 0x11, 0x13, 0x15, 0x17, rev/s and rev),
so that changing ``protocol`` alone (``--drives``) gives a consistent plan.

CiA 402's target velocity 0x60FF and velocity actual value 0x606C are in the drive's
velocity units, which are increments (encoder counts) per second unless the drive's factor
group (0x6094-0x6096) or SI unit (0x60A9) says otherwise: hence counts/s for the generic
drive of ``dbc/hilbridge-cia402.eds``. Hub drives that take whole rpm (ZLAC8015D-class) set
``cia402_speed_unit = "rpm"`` (or an axis' ``speed_unit``); the resolution of 1 rpm at the
motor (1.05 mm/s at the wheel with gear 10 and radius 0.1 m) costs tracking: the figures
are in docs/drives.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from hilbridge.core.validators import ParameterError, check_int, check_positive
from hilbridge.drives.cia402_states import StartupParams
from hilbridge.drives.units import AxisScaling

__all__ = ["AxisConfig", "DrivesConfig", "PROTOCOLS", "UNITS", "WheelConfig"]

#: Wheel units in DBC order (FL, FR, RL, RR).
UNITS = ("FL", "FR", "RL", "RR")
PROTOCOLS = ("dbc", "cia402", "odrive")


def _traction() -> AxisConfig:
    return AxisConfig(0, AxisScaling(gear_ratio=10.0, wheel_radius=0.1))


def _steering() -> AxisConfig:
    return AxisConfig(0, AxisScaling(gear_ratio=50.0, counts_per_rev=4096.0))


_UINT32_MAX = 2**32 - 1


def _ramps(cfg: DrivesConfig, axis: AxisConfig, kind: str) -> tuple[int, int, int]:
    s = axis.scaling
    # m/s^2 -> (velocity unit)/s, or rad/s^2 -> (position unit)/s^2
    factor = abs(s.speed_factor if kind == "traction" else s.position_factor)

    def raw(rate: float) -> int:
        v = rate * factor
        return round(v) if math.isfinite(v) and v <= _UINT32_MAX else _UINT32_MAX + 1

    return raw(cfg.accel), raw(cfg.decel), raw(cfg.quick_stop_decel)


@dataclass(frozen=True)
class AxisConfig:
    """One axis: its node ID and scaling.

    Attributes
    ----------
    node_id : int
        CANopen node ID (1..127) or ODrive node ID (1..63); 0: the protocol's default
        layout (so an ODrive axis on node 0 must be given another ID).
    scaling : AxisScaling
        Wheel <-> drive units (radius, gear, encoder counts, direction, offset, limits).
    """

    node_id: int = 0
    scaling: AxisScaling = field(default_factory=AxisScaling)


@dataclass(frozen=True)
class WheelConfig:
    """Both axes of one wheel.

    Attributes
    ----------
    traction : AxisConfig
        The wheel's drive (speed).
    steering : AxisConfig
        The wheel's steering servo (angle).
    """

    traction: AxisConfig = field(default_factory=_traction)
    steering: AxisConfig = field(default_factory=_steering)


@dataclass(frozen=True)
class DrivesConfig:
    """The robot's drives: protocol, both axes of each wheel, heartbeat and watchdog times.

    Attributes
    ----------
    protocol : {"dbc", "cia402", "odrive"}
        Which :mod:`hilbridge.drives` backend (``dbc``: our own WheelCmd / DriveStatus).
    FL, FR, RL, RR : WheelConfig
        The four wheels.
    master_node_id : int
        The controller's own CANopen node ID (its heartbeat 0x700 + id is what each drive's
        consumer heartbeat 0x1016 watches).
    master_heartbeat_ms : int
        The controller's CANopen heartbeat period (ms).
    drive_heartbeat_ms : int
        Producer heartbeat 0x1017 written to each CiA 402 drive (ms); ODrive: the heartbeat
        rate the twin uses (``axis.config.can.heartbeat_rate_ms`` on a real one).
    consumer_ms : int
        Consumer heartbeat time 0x1016 (ms): a drive that hears no controller heartbeat for
        this long quick-stops (0x6007 = 3). ODrive: the axis watchdog timeout.
    heartbeat_loss_ms : int
        The controller declares a drive lost when its heartbeat is this late (ms).
    accel, decel, quick_stop_decel : float
        Profile acceleration and deceleration 0x6083 / 0x6084 and quick stop deceleration
        0x6085 at the wheel: m/s^2 of a traction axis, rad/s^2 of a steering axis. Each
        axis is written its own value in the drive's unit (velocity unit per second,
        :meth:`ramps`), so a change of unit or gear keeps the physical ramp.
    cia402_speed_unit : {"counts/s", "rpm"}
        What a CiA 402 traction axis' ``speed_unit = "auto"`` is: counts/s, CiA 402's
        velocity unit (increments/s) without a factor group; ``"rpm"`` for hub drives
        that take whole rpm (ZLAC8015D-class). An axis' own ``speed_unit`` overrides it.
    cyclic : bool
        Cyclic synchronous modes (csv 9 / csp 8) instead of profile velocity 3 / position 1.
    homing_method : int
        0x6098 homing method of the steering axes (0: no homing, the absolute position is
        used as it is; 35: homing on the current position).
    sdo_timeout : float
        One SDO transfer's timeout (s).
    sdo_retries : int
        Retries of a timed-out SDO transfer before the configuration fails.
    vendor_id, product_code : int
        Expected identity 0x1018:1 / :2 of every CiA 402 drive (0: accept any).
    startup : StartupParams
        Start-up timeouts and retries of each axis.
    """

    protocol: str = "dbc"
    FL: WheelConfig = field(default_factory=WheelConfig)
    FR: WheelConfig = field(default_factory=WheelConfig)
    RL: WheelConfig = field(default_factory=WheelConfig)
    RR: WheelConfig = field(default_factory=WheelConfig)
    master_node_id: int = 0x7F
    master_heartbeat_ms: int = 50
    drive_heartbeat_ms: int = 50
    consumer_ms: int = 150
    heartbeat_loss_ms: int = 150
    accel: float = 6.0
    decel: float = 6.0
    quick_stop_decel: float = 10.0
    cia402_speed_unit: Literal["counts/s", "rpm"] = "counts/s"
    cyclic: bool = False
    homing_method: int = 0
    sdo_timeout: float = 0.3
    sdo_retries: int = 2
    vendor_id: int = 0
    product_code: int = 0
    startup: StartupParams = field(default_factory=StartupParams)

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ParameterError(
                "drives.protocol", f"must be one of {', '.join(PROTOCOLS)}, got {self.protocol!r}"
            )
        check_int("drives.master_node_id", self.master_node_id, 1, 127)
        for name in (
            "master_heartbeat_ms",
            "drive_heartbeat_ms",
            "consumer_ms",
            "heartbeat_loss_ms",
        ):
            check_int(f"drives.{name}", getattr(self, name), 1, 65535)
        if self.consumer_ms <= self.master_heartbeat_ms:
            raise ParameterError(
                "drives.consumer_ms",
                f"must be > master_heartbeat_ms ({self.master_heartbeat_ms}), "
                f"got {self.consumer_ms}",
            )
        if self.heartbeat_loss_ms <= self.drive_heartbeat_ms:
            raise ParameterError(
                "drives.heartbeat_loss_ms",
                f"must be > drive_heartbeat_ms ({self.drive_heartbeat_ms}), "
                f"got {self.heartbeat_loss_ms}",
            )
        for name in ("accel", "decel", "quick_stop_decel", "sdo_timeout"):
            check_positive(f"drives.{name}", getattr(self, name))
        if self.cia402_speed_unit not in ("counts/s", "rpm"):
            raise ParameterError(
                "drives.cia402_speed_unit",
                f"must be counts/s or rpm, got {self.cia402_speed_unit!r}",
            )
        if not isinstance(self.cyclic, bool):
            raise ParameterError("drives.cyclic", f"must be a bool, got {self.cyclic!r}")
        check_int("drives.homing_method", self.homing_method, -128, 127)
        check_int("drives.sdo_retries", self.sdo_retries, 0, 100)
        check_int("drives.vendor_id", self.vendor_id, 0, 2**32 - 1)
        check_int("drives.product_code", self.product_code, 0, 2**32 - 1)
        object.__setattr__(self, "_axes", self._resolve())

    def _resolve(self) -> list[tuple[str, str, AxisConfig]]:
        odrive = self.protocol == "odrive"
        base = 0x10 if odrive else 1
        lo, hi = (0, 63) if odrive else (1, 127)
        out = []
        seen: dict[int, str] = {}
        for i, unit in enumerate(UNITS):
            wheel = getattr(self, unit)
            if not isinstance(wheel, WheelConfig):
                raise ParameterError(f"drives.{unit}", f"must be a wheel table, got {wheel!r}")
            for j, kind in enumerate(("traction", "steering")):
                a: AxisConfig = getattr(wheel, kind)
                where = f"drives.{unit}.{kind}"
                node = a.node_id if a.node_id else base + 2 * i + j
                check_int(f"{where}.node_id", node, lo, hi)
                if node in seen and self.protocol != "dbc":
                    raise ParameterError(f"{where}.node_id", f"node {node} is also {seen[node]}")
                seen[node] = where
                s = a.scaling
                speed = (
                    s.speed_unit
                    if s.speed_unit != "auto"
                    else ("rev/s" if odrive else self.cia402_speed_unit)
                )
                pos = (
                    s.position_unit
                    if s.position_unit != "auto"
                    else ("rev" if odrive else "counts")
                )
                if odrive and (speed != "rev/s" or pos != "rev"):
                    raise ParameterError(
                        f"{where}.scaling.{'speed_unit' if speed != 'rev/s' else 'position_unit'}",
                        "ODrive speaks rev/s and rev (or auto)",
                    )
                if self.protocol == "cia402" and (speed == "rev/s" or pos == "rev"):
                    raise ParameterError(
                        f"{where}.scaling.{'speed_unit' if speed == 'rev/s' else 'position_unit'}",
                        "CiA 402 targets are integers: rpm or counts/s, and counts (or auto)",
                    )
                resolved = AxisConfig(node, replace(s, speed_unit=speed, position_unit=pos))
                if self.protocol == "cia402":
                    for name, raw in zip(
                        ("accel", "decel", "quick_stop_decel"),
                        _ramps(self, resolved, kind),
                        strict=True,
                    ):
                        if not 1 <= raw <= _UINT32_MAX:
                            raise ParameterError(
                                f"drives.{name}",
                                f"{getattr(self, name)} is {raw} in the unit of {where} "
                                f"(0x6083-0x6085 are UNSIGNED32 1..{_UINT32_MAX})",
                            )
                out.append((unit, kind, resolved))
        return out

    def ramps(self, axis: AxisConfig, kind: str) -> tuple[int, int, int]:
        """``accel``, ``decel``, ``quick_stop_decel`` of one resolved axis in its drive's
        units (0x6083, 0x6084, 0x6085): velocity unit per second, eq. (1) / (2) of
        :mod:`hilbridge.drives.units` applied to the rate (direction dropped)."""
        return _ramps(self, axis, kind)

    @property
    def wheels(self) -> tuple[WheelConfig, ...]:
        """FL, FR, RL, RR as given (node ID 0 / unit ``auto``: see :meth:`axes`)."""
        return (self.FL, self.FR, self.RL, self.RR)

    def axes(self) -> list[tuple[str, str, AxisConfig]]:
        """``(unit, "traction" | "steering", AxisConfig)`` of all eight axes, FL first, with
        node IDs and units resolved for the protocol."""
        return list(self._axes)  # type: ignore[attr-defined]

    @property
    def heartbeat_loss(self) -> float:
        """Drive heartbeat loss time (s)."""
        return self.heartbeat_loss_ms / 1000.0

    @property
    def consumer_time(self) -> float:
        """Consumer heartbeat / watchdog time (s)."""
        return self.consumer_ms / 1000.0
