"""The ``[drives]`` parameters: protocol, node IDs of both axes per wheel, scaling, limits,
heartbeat and watchdog times (frozen dataclasses, validated at construction; errors name
the field, e.g. ``drives.FR.steering.node_id``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from hilbridge.core.params import ParameterError, check_positive
from hilbridge.drives.cia402_states import StartupParams
from hilbridge.drives.units import AxisScaling

__all__ = ["AxisConfig", "DrivesConfig", "PROTOCOLS", "UNITS", "WheelConfig"]

#: Wheel units in DBC order (FL, FR, RL, RR).
UNITS = ("FL", "FR", "RL", "RR")
PROTOCOLS = ("dbc", "cia402", "odrive")


def _int(fieldname: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ParameterError(fieldname, f"must be an integer in [{lo}, {hi}], got {value!r}")
    return value


@dataclass(frozen=True)
class AxisConfig:
    """One axis: its node ID and scaling.

    Attributes
    ----------
    node_id : int
        CANopen node ID (1..127) or ODrive node ID (0..63).
    scaling : AxisScaling
        Wheel <-> drive units (radius, gear, encoder counts, direction, offset, limits).
    """

    node_id: int
    scaling: AxisScaling = field(default_factory=AxisScaling)


@dataclass(frozen=True)
class WheelConfig:
    """Both axes of one wheel."""

    traction: AxisConfig
    steering: AxisConfig


def _default_wheels(protocol: str) -> tuple[WheelConfig, ...]:
    # CiA 402: nodes 1..8 (traction 1, 3, 5, 7; steering 2, 4, 6, 8). ODrive: 0x10..0x17,
    # the blocks 0x200-0x2FF, clear of the DBC's 0x101-0x17F / 0x680-0x6FF.
    base = 0x10 if protocol == "odrive" else 1
    speed_unit = "rev/s" if protocol == "odrive" else "rpm"
    position_unit = "rev" if protocol == "odrive" else "counts"
    wheels = []
    for i, unit in enumerate(UNITS):
        t = AxisScaling(
            gear_ratio=10.0,
            wheel_radius=0.1,
            speed_unit=speed_unit,  # type: ignore[arg-type]
            prefix=f"drives.{unit}.traction",
        )
        s = AxisScaling(
            gear_ratio=50.0,
            counts_per_rev=4096.0,
            position_unit=position_unit,  # type: ignore[arg-type]
            angle_min=-1.6,
            angle_max=1.6,
            prefix=f"drives.{unit}.steering",
        )
        wheels.append(WheelConfig(AxisConfig(base + 2 * i, t), AxisConfig(base + 2 * i + 1, s)))
    return tuple(wheels)


@dataclass(frozen=True)
class DrivesConfig:
    """All drives of the robot.

    Attributes
    ----------
    protocol : {"dbc", "cia402", "odrive"}
        Which :mod:`hilbridge.drives` backend (registry name).
    wheels : tuple of 4 WheelConfig
        FL, FR, RL, RR (default: the layout of ``protocol``, see ``_default_wheels``).
    master_node_id : int
        The controller's own CANopen node ID (its heartbeat 0x700 + id is what the drives'
        consumer heartbeat 0x1016 watches).
    master_heartbeat_ms : int
        The controller's heartbeat period (ms).
    drive_heartbeat_ms : int
        Producer heartbeat 0x1017 written to each CiA 402 drive; ODrive: the heartbeat
        rate the twin uses (``axis.config.can.heartbeat_rate_ms`` on a real one).
    consumer_ms : int
        Consumer heartbeat time 0x1016 (ms): a drive that hears no controller heartbeat for
        this long quick-stops (0x6007 = 3). ODrive: the axis watchdog timeout.
    heartbeat_loss_ms : int
        The controller declares a drive lost when its heartbeat is this late (ms).
    accel, decel, quick_stop_decel : float
        Profile acceleration / deceleration 0x6083 / 0x6084 and quick stop deceleration
        0x6085, in the traction axis's raw speed unit per second.
    cyclic : bool
        Cyclic synchronous modes (csv 9 / csp 8) with SYNC, instead of pv 3 / pp 1.
    homing_method : int
        0x6098 homing method of the steering axes (0: none, the absolute position is
        checked against the software limits; 35: on the current position, CiA 402).
    startup : StartupParams
        Start-up timeouts and retries.
    sdo_timeout : float
        One SDO transfer's timeout (s).
    sdo_retries : int
        Retries of a timed-out SDO transfer before the configuration fails.
    vendor_id, product_code : int
        Expected identity 0x1018:1 / :2 (0: accept any).
    """

    protocol: str = "dbc"
    wheels: tuple[WheelConfig, ...] = ()
    master_node_id: int = 0x7F
    master_heartbeat_ms: int = 50
    drive_heartbeat_ms: int = 50
    consumer_ms: int = 150
    heartbeat_loss_ms: int = 150
    accel: float = 6000.0
    decel: float = 6000.0
    quick_stop_decel: float = 10000.0
    cyclic: bool = False
    homing_method: int = 0
    startup: StartupParams = field(default_factory=StartupParams)
    sdo_timeout: float = 0.3
    sdo_retries: int = 2
    vendor_id: int = 0
    product_code: int = 0

    def __post_init__(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ParameterError(
                "drives.protocol", f"must be one of {', '.join(PROTOCOLS)}, got {self.protocol!r}"
            )
        if not self.wheels:
            object.__setattr__(self, "wheels", _default_wheels(self.protocol))
        if len(self.wheels) != 4:
            raise ParameterError("drives.wheels", f"must be 4 wheels, got {len(self.wheels)}")
        lo, hi = (0, 63) if self.protocol == "odrive" else (1, 127)
        for unit, w in zip(UNITS, self.wheels, strict=True):
            for axis in ("traction", "steering"):
                _int(f"drives.{unit}.{axis}.node_id", getattr(w, axis).node_id, lo, hi)
        _int("drives.master_node_id", self.master_node_id, 1, 127)
        for name in (
            "master_heartbeat_ms",
            "drive_heartbeat_ms",
            "consumer_ms",
            "heartbeat_loss_ms",
        ):
            _int(f"drives.{name}", getattr(self, name), 1, 65535)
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
        if not isinstance(self.cyclic, bool):
            raise ParameterError("drives.cyclic", f"must be a bool, got {self.cyclic!r}")
        _int("drives.homing_method", self.homing_method, -128, 127)
        _int("drives.sdo_retries", self.sdo_retries, 0, 100)
        _int("drives.vendor_id", self.vendor_id, 0, 2**32 - 1)
        _int("drives.product_code", self.product_code, 0, 2**32 - 1)

    def axes(self) -> list[tuple[str, str, AxisConfig]]:
        """``(unit, "traction" | "steering", AxisConfig)`` for all eight axes, FL first."""
        return [
            (unit, kind, getattr(w, kind))
            for unit, w in zip(UNITS, self.wheels, strict=True)
            for kind in ("traction", "steering")
        ]

    @classmethod
    def from_table(cls, table: Mapping[str, Any], protocol: str | None = None) -> DrivesConfig:
        """Build from a TOML ``[drives]`` table.

        Top-level keys are the fields above; ``[drives.FL.traction]`` (etc.) tables give
        ``node_id`` and the :class:`~hilbridge.drives.units.AxisScaling` fields of an axis,
        over the protocol's defaults; ``[drives.startup]`` the start-up timeouts.
        ``protocol`` (e.g. from ``--drives``) overrides the table's.
        """
        if not isinstance(table, Mapping):
            raise ParameterError("drives", f"must be a table, got {type(table).__name__}")
        known = {f.name for f in fields(cls)} - {"wheels", "startup"}
        kwargs: dict[str, Any] = {}
        for key, value in table.items():
            if key in UNITS or key == "startup":
                continue
            if key not in known:
                raise ParameterError(f"drives.{key}", "unknown field")
            kwargs[key] = value
        if protocol is not None:
            kwargs["protocol"] = protocol
        proto = kwargs.get("protocol", "dbc")
        if proto not in PROTOCOLS:
            raise ParameterError(
                "drives.protocol", f"must be one of {', '.join(PROTOCOLS)}, got {proto!r}"
            )
        if "startup" in table:
            st = table["startup"]
            if not isinstance(st, Mapping):
                raise ParameterError("drives.startup", "must be a table")
            names = {f.name for f in fields(StartupParams)}
            for key in st:
                if key not in names:
                    raise ParameterError(f"drives.startup.{key}", "unknown field")
            kwargs["startup"] = StartupParams(**dict(st))
        wheels = []
        scaling_names = {f.name for f in fields(AxisScaling)} - {"prefix"}
        for unit, default in zip(UNITS, _default_wheels(proto), strict=True):
            wt = table.get(unit, {})
            if not isinstance(wt, Mapping):
                raise ParameterError(f"drives.{unit}", "must be a table")
            axes = {}
            for kind in ("traction", "steering"):
                at = wt.get(kind, {})
                if not isinstance(at, Mapping):
                    raise ParameterError(f"drives.{unit}.{kind}", "must be a table")
                base: AxisConfig = getattr(default, kind)
                over = {}
                for key, value in at.items():
                    if key != "node_id" and key not in scaling_names:
                        raise ParameterError(f"drives.{unit}.{kind}.{key}", "unknown field")
                    if key != "node_id":
                        over[key] = value
                scaling = replace(base.scaling, **over) if over else base.scaling
                axes[kind] = AxisConfig(at.get("node_id", base.node_id), scaling)
            for key in wt:
                if key not in ("traction", "steering"):
                    raise ParameterError(f"drives.{unit}.{key}", "unknown field")
            wheels.append(WheelConfig(axes["traction"], axes["steering"]))
        kwargs["wheels"] = tuple(wheels)
        return cls(**kwargs)

    @property
    def heartbeat_loss(self) -> float:
        """Drive heartbeat loss time (s)."""
        return self.heartbeat_loss_ms / 1000.0

    @property
    def consumer_time(self) -> float:
        """Consumer heartbeat / watchdog time (s)."""
        return self.consumer_ms / 1000.0


def _finite_or_nan(x: float) -> float:
    return x if math.isfinite(x) else math.nan
