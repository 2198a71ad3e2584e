"""Unit mapping between the controller's wheel values and a drive's raw units (pure).

The controller speaks wheel ground speed ``v`` (m/s, along the wheel heading) and steering
angle ``delta`` (rad from the body x axis, counter-clockwise positive). A drive speaks motor
units. With wheel radius ``r`` (m), gear ratio ``g`` (motor revolutions per wheel or
steering revolution), encoder counts ``c`` per motor revolution and direction ``s = +-1``:

* traction, motor speed in rev/s:  ``n = s * g * v / (2 pi r)``                  (1)
  in rpm ``60 n``, in counts/s ``c n``;
* steering, motor position in rev: ``p = s * g * delta / (2 pi) + p_0``          (2)
  in counts ``c p`` (``p_0`` the offset in motor rev, ``offset`` counts / ``c``).

The inverse maps feedback back. Commands are saturated, like the codec saturates a DBC
signal: the steering angle to the software limits ``[angle_min, angle_max]``, the raw value
to the drive's integer range (INTEGER32 for CiA 402's 0x60FF / 0x607A) or to a finite float
(ODrive's float32 turns); a non-finite command maps to the safe value (zero speed, or the
offset, i.e. straight ahead) and is reported as saturated.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from hilbridge.core.params import ParameterError

__all__ = ["AxisScaling", "Mapped", "SpeedUnit", "PositionUnit"]

SpeedUnit = Literal["auto", "rpm", "counts/s", "rev/s"]
PositionUnit = Literal["auto", "counts", "rev"]

_INT32 = (-(2**31), 2**31 - 1)
#: float32's largest finite value: an ODrive float beyond it would be sent as inf
_FLOAT32_MAX = 3.4028234663852886e38
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Mapped:
    """A raw value for the drive and whether it was saturated (or replaced: non-finite)."""

    raw: float
    saturated: bool


def _num(prefix: str, name: str, value: object, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{prefix}.{name}", f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or (positive and v <= 0):
        want = "a positive finite number" if positive else "a finite number"
        raise ParameterError(f"{prefix}.{name}", f"must be {want}, got {value!r}")
    return v


@dataclass(frozen=True)
class AxisScaling:
    """Scaling of one axis (traction or steering) between wheel and drive units.

    Attributes
    ----------
    gear_ratio : float
        Motor revolutions per wheel (traction) or steering (steering) revolution, > 0.
    counts_per_rev : float
        Encoder counts per motor revolution (> 0; used by ``counts``/``counts/s`` units).
    direction : int
        +1 or -1: motor positive = wheel forward / steering counter-clockwise (+1).
    wheel_radius : float
        Wheel radius (m), traction only (> 0).
    speed_unit : {"auto", "rpm", "counts/s", "rev/s"}
        Raw velocity unit (traction). ``rpm`` and ``counts/s`` are integers, ``rev/s`` float;
        ``auto``: the protocol's (CiA 402 counts/s, ODrive rev/s), resolved by the drives
        config (an unresolved ``auto`` maps as counts/s).
    position_unit : {"auto", "counts", "rev"}
        Raw position unit (steering). ``counts`` is an integer, ``rev`` a float; ``auto``:
        CiA 402 counts, ODrive rev (an unresolved ``auto`` maps as counts).
    offset : float
        Raw position (in ``position_unit``) of straight ahead (steering).
    angle_min, angle_max : float
        Software limits of the steering angle (rad); commands are clamped to them.
    """

    gear_ratio: float = 1.0
    counts_per_rev: float = 4096.0
    direction: int = 1
    wheel_radius: float = 0.1
    speed_unit: SpeedUnit = "auto"
    position_unit: PositionUnit = "auto"
    offset: float = 0.0
    angle_min: float = -1.6
    angle_max: float = 1.6

    def __post_init__(self) -> None:
        p = "scaling"
        _num(p, "gear_ratio", self.gear_ratio, positive=True)
        _num(p, "counts_per_rev", self.counts_per_rev, positive=True)
        _num(p, "wheel_radius", self.wheel_radius, positive=True)
        _num(p, "offset", self.offset)
        _num(p, "angle_min", self.angle_min)
        _num(p, "angle_max", self.angle_max)
        if self.direction not in (1, -1) or isinstance(self.direction, bool):
            raise ParameterError(f"{p}.direction", f"must be 1 or -1, got {self.direction!r}")
        if self.speed_unit not in ("auto", "rpm", "counts/s", "rev/s"):
            raise ParameterError(
                f"{p}.speed_unit",
                f"must be auto, rpm, counts/s or rev/s, got {self.speed_unit!r}",
            )
        if self.position_unit not in ("auto", "counts", "rev"):
            raise ParameterError(
                f"{p}.position_unit", f"must be auto, counts or rev, got {self.position_unit!r}"
            )
        if not self.angle_min < self.angle_max:
            raise ParameterError(
                f"{p}.angle_max",
                f"must be > angle_min ({self.angle_min}), got {self.angle_max}",
            )

    # -- factors ---------------------------------------------------------------------
    @property
    def speed_factor(self) -> float:
        """Raw velocity units per m/s of wheel speed, eq. (1) (direction included)."""
        rev_s = self.direction * self.gear_ratio / (_TWO_PI * self.wheel_radius)
        if self.speed_unit == "rpm":
            return 60.0 * rev_s
        if self.speed_unit in ("counts/s", "auto"):
            return self.counts_per_rev * rev_s
        return rev_s

    @property
    def position_factor(self) -> float:
        """Raw position units per rad of steering angle, eq. (2) (direction included)."""
        rev = self.direction * self.gear_ratio / _TWO_PI
        return self.counts_per_rev * rev if self.position_unit != "rev" else rev

    @property
    def speed_is_int(self) -> bool:
        """The raw velocity is an integer (rpm, counts/s)."""
        return self.speed_unit != "rev/s"

    @property
    def position_is_int(self) -> bool:
        """The raw position is an integer (counts)."""
        return self.position_unit != "rev"

    # -- mapping ---------------------------------------------------------------------
    def speed_to_raw(self, v: float) -> Mapped:
        """Wheel speed ``v`` (m/s) -> raw motor velocity, eq. (1), saturated."""
        if not (isinstance(v, int | float) and math.isfinite(v)):
            return Mapped(0.0, True)
        return _saturate(v * self.speed_factor, self.speed_is_int)

    def raw_to_speed(self, raw: float) -> float:
        """Raw motor velocity -> wheel speed (m/s), inverse of eq. (1); NaN if not finite."""
        if not math.isfinite(raw):
            return math.nan
        return raw / self.speed_factor

    def angle_to_raw(self, delta: float) -> Mapped:
        """Steering angle ``delta`` (rad) -> raw motor position, eq. (2), within the limits."""
        if not (isinstance(delta, int | float) and math.isfinite(delta)):
            return _saturate(self.offset, self.position_is_int, forced=True)
        clamped = min(max(delta, self.angle_min), self.angle_max)
        m = _saturate(clamped * self.position_factor + self.offset, self.position_is_int)
        return Mapped(m.raw, m.saturated or clamped != delta)

    def raw_to_angle(self, raw: float) -> float:
        """Raw motor position -> steering angle (rad), inverse of eq. (2); NaN if not finite."""
        if not math.isfinite(raw):
            return math.nan
        return (raw - self.offset) / self.position_factor


def _saturate(value: float, integer: bool, forced: bool = False) -> Mapped:
    if math.isinf(value):  # a finite input times a large factor can overflow
        value = math.copysign(_FLOAT32_MAX * 2, value)
    if integer:
        r = round(value)
        lo, hi = _INT32
        if r < lo:
            return Mapped(float(lo), True)
        if r > hi:
            return Mapped(float(hi), True)
        return Mapped(float(r), forced)
    if value > _FLOAT32_MAX:
        return Mapped(_FLOAT32_MAX, True)
    if value < -_FLOAT32_MAX:
        return Mapped(-_FLOAT32_MAX, True)
    return Mapped(value, forced)
