"""Model error of the plant: what the real robot does that the controller's model does not.

The controller assumes ideal drives on a rigid body with the nominal wheel radius, exact
steering angles, no slip, and a position sensor sampled at its own ``rate_hz`` without
delay. :class:`ModelError` describes how the plant (the virtual robot and the offline
simulator alike, both through :class:`hilbridge.core.plant.WheeledPlant`) departs from
that. Every field is zero by default: no model error.

Per-wheel fields are arrays in the wheel order FL, FR, RL, RR.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING

from hilbridge.core.validators import ParameterError, check_finite

__all__ = ["ModelError", "Wheels", "clamp_slip"]

Wheels = tuple[float, float, float, float]
_ZERO: Wheels = (0.0, 0.0, 0.0, 0.0)

if TYPE_CHECKING:
    from hilbridge.core.drive import DriveParams


@dataclass(frozen=True)
class ModelError:
    """Plant model error (all zero: none). Wheel arrays are FL, FR, RL, RR.

    Attributes
    ----------
    drive_tau_error : array of 4 floats
        Relative error of each drive's speed-loop time constant: wheel ``i`` lags with
        ``drive.tau_speed * (1 + e_i)`` (each > -1).
    drive_accel_error : array of 4 floats
        Relative error of each drive's acceleration limit, ``drive.accel_max * (1 + e_i)``
        (each > -1).
    drive_speed_error : array of 4 floats
        Relative error of each drive's speed limit, ``drive.speed_max * (1 + e_i)``
        (each > -1).
    wheel_radius_error : array of 4 floats
        Relative error of each wheel's radius: the drive turns the wheel at the commanded
        rate for the nominal radius, so the ground speed is ``(1 + e_i)`` times the
        wheel speed (each in [-0.5, 0.5]).
    steer_offset : array of 4 floats
        Steering angle offset of each wheel (rad): the wheel points at servo angle +
        offset (each in [-0.5, 0.5]).
    slip_ratio : float
        Constant longitudinal slip ratio ``s0`` in [0, 0.9]: ground speed =
        ``(1 - s) *`` wheel speed.
    slip_accel : float
        Slip proportional to the wheel's acceleration (s^2/m) in [0, 1]:
        ``s = s0 + slip_accel * a * sign(v)`` for wheel speed ``v`` and acceleration ``a``
        (positive when speeding up: the wheel spins faster than the ground; negative when
        braking: it slides), clamped to [-0.9, 0.9].
    latency : float
        Localisation latency (s) in [0, 1]: the position sent at time ``t`` is where the
        robot was at ``t - latency``.
    sensor_rate_error : float
        Relative error of the sensor's rate against the controller's ``rate_hz``, in
        [-0.5, 0.5]: position frames come every ``1 / (rate_hz * (1 + e))`` s of true time
        while the controller counts ``1 / rate_hz`` per frame.
    """

    drive_tau_error: Wheels = _ZERO
    drive_accel_error: Wheels = _ZERO
    drive_speed_error: Wheels = _ZERO
    wheel_radius_error: Wheels = _ZERO
    steer_offset: Wheels = _ZERO
    slip_ratio: float = 0.0
    slip_accel: float = 0.0
    latency: float = 0.0
    sensor_rate_error: float = 0.0

    def __post_init__(self) -> None:
        for name, lo, hi, open_lo in (
            ("drive_tau_error", -1.0, 1e6, True),
            ("drive_accel_error", -1.0, 1e6, True),
            ("drive_speed_error", -1.0, 1e6, True),
            ("wheel_radius_error", -0.5, 0.5, False),
            ("steer_offset", -0.5, 0.5, False),
        ):
            object.__setattr__(self, name, _wheels(name, getattr(self, name), lo, hi, open_lo))
        for name, lo, hi in (
            ("slip_ratio", 0.0, 0.9),
            ("slip_accel", 0.0, 1.0),
            ("latency", 0.0, 1.0),
            ("sensor_rate_error", -0.5, 0.5),
        ):
            v = check_finite(f"model_error.{name}", getattr(self, name))
            if not lo <= v <= hi:
                raise ParameterError(f"model_error.{name}", f"must be in [{lo}, {hi}], got {v}")
            object.__setattr__(self, name, v)

    @property
    def active(self) -> bool:
        """True when any field is non-zero (the plant departs from the controller's model)."""
        return any(getattr(self, f.name) not in (0.0, _ZERO) for f in dataclasses.fields(self))

    @property
    def drives_differ(self) -> bool:
        """True when some drive's parameters differ from the common ``DriveParams``."""
        return (self.drive_tau_error, self.drive_accel_error, self.drive_speed_error) != (
            _ZERO,
        ) * 3

    def drive_params(self, drive: DriveParams, wheel: int) -> DriveParams:
        """The drive parameters of wheel ``wheel`` (0..3): ``drive`` with this wheel's errors."""
        if not self.drives_differ:
            return drive
        return dataclasses.replace(
            drive,
            tau_speed=drive.tau_speed * (1.0 + self.drive_tau_error[wheel]),
            accel_max=drive.accel_max * (1.0 + self.drive_accel_error[wheel]),
            speed_max=drive.speed_max * (1.0 + self.drive_speed_error[wheel]),
        )

    def sensor_period(self, nominal: float) -> float:
        """True time between position frames (s) for the nominal period ``nominal``."""
        return nominal / (1.0 + self.sensor_rate_error)


def _wheels(name: str, value: object, lo: float, hi: float, open_lo: bool) -> Wheels:
    field = f"model_error.{name}"
    if isinstance(value, str) or not isinstance(value, tuple | list) or len(value) != 4:
        raise ParameterError(field, f"must be 4 numbers (FL, FR, RL, RR), got {value!r}")
    out = []
    for v in value:
        x = check_finite(f"model_error.{name}", v)
        if (x <= lo if open_lo else x < lo) or x > hi:
            bound = f"> {lo}" if open_lo else f"in [{lo}, {hi}]"
            raise ParameterError(field, f"each must be {bound}, got {list(value)!r}")
        out.append(x)
    return (out[0], out[1], out[2], out[3])


def clamp_slip(s: float) -> float:
    """Slip ratio bounded to [-0.9, 0.9] (a wheel neither stops the body nor doubles it)."""
    return -0.9 if s < -0.9 else (0.9 if s > 0.9 else s)
