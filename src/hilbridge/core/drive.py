"""Drive-unit model of the virtual robot: speed loop, steering servo and command watchdog.

Pure numerics (no clock, no CAN): time is passed in. One :class:`DriveUnitModel` per wheel
(FL, FR, RL, RR). Each models

* a speed loop: first-order lag with time constant ``tau_speed`` towards the commanded wheel
  speed, its rate of change limited to ``accel_max`` (integrated exactly over each step);
* a steering servo: moves towards the commanded angle at no more than ``steer_rate_max``,
  the angle clamped to ``+-steer_angle_max``;
* a command watchdog: no valid command for more than ``watchdog_periods`` command periods
  -> the wheel brakes to zero speed along a ramp of ``brake_decel`` and reports its watchdog
  fault flag; the next valid command clears the flag and resumes normal operation.

With ``ideal=True`` the wheel state equals the (clamped) command at once (the comparison
with ``hilbridge sim``); the watchdog and its brake ramp still act, because they are the
drive's safety function, not its dynamics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hilbridge.core.validators import ParameterError, check_finite, check_int, check_positive

__all__ = ["DriveParams", "DriveState", "DriveUnitModel", "RobotParams"]


def _check(name: str, value: object, *, positive: bool = True, prefix: str = "drive") -> None:
    check_positive(f"{prefix}.{name}", value, allow_zero=not positive)


@dataclass(frozen=True)
class DriveParams:
    """Parameters of one drive unit (all four are alike).

    Attributes
    ----------
    tau_speed : float
        Time constant of the speed loop's first-order lag (s).
    accel_max : float
        Largest wheel acceleration magnitude (m/s^2).
    speed_max : float
        Largest wheel speed magnitude (m/s); commands beyond it are clamped (limit flag).
    steer_rate_max : float
        Largest steering rate of the servo (rad/s).
    steer_angle_max : float
        Mechanical steering range ``+-steer_angle_max`` (rad); clamped (limit flag).
    watchdog_periods : float
        Command timeout in command periods (the period is the sensor's, passed to the model):
        no valid command for longer than this trips the watchdog.
    brake_decel : float
        Deceleration of the watchdog / brake ramp to zero speed (m/s^2).
    ideal : bool
        Wheel state = command (no lag, no acceleration or rate limit).
    """

    tau_speed: float = 0.05
    accel_max: float = 6.0
    speed_max: float = 5.0
    steer_rate_max: float = 8.0
    steer_angle_max: float = math.pi / 2
    watchdog_periods: float = 3.0
    brake_decel: float = 5.0
    ideal: bool = False

    def __post_init__(self) -> None:
        _check("tau_speed", self.tau_speed, positive=False)
        for name in (
            "accel_max",
            "speed_max",
            "steer_rate_max",
            "steer_angle_max",
            "watchdog_periods",
            "brake_decel",
        ):
            _check(name, getattr(self, name))
        if self.steer_angle_max > math.pi + 1e-12:
            raise ParameterError(
                "drive.steer_angle_max", f"must be <= pi, got {self.steer_angle_max}"
            )
        if not isinstance(self.ideal, bool):
            raise ParameterError("drive.ideal", f"must be a bool, got {self.ideal!r}")


@dataclass(frozen=True)
class DriveState:
    """State of one drive unit as its status frame reports it.

    Attributes
    ----------
    speed : float
        Wheel ground speed (m/s, signed).
    angle : float
        Steering angle (rad).
    enabled : bool
        Following commands (a valid, enabling, non-braking command is current).
    watchdog : bool
        Command watchdog tripped (braking / stopped for lack of commands).
    limit : bool
        The last command was clamped to the speed or steering range.
    fault : bool
        Any fault flag (here: the watchdog).
    """

    speed: float
    angle: float
    enabled: bool
    watchdog: bool
    limit: bool
    fault: bool


def _clamp(value: float, bound: float) -> float:
    return -bound if value < -bound else (bound if value > bound else value)


def _toward(value: float, target: float, max_step: float) -> float:
    """Move ``value`` towards ``target`` by at most ``max_step`` (>= 0)."""
    d = target - value
    if d > max_step:
        return value + max_step
    if d < -max_step:
        return value - max_step
    return target


class DriveUnitModel:
    """One drive unit (speed loop + steering servo + command watchdog).

    Parameters
    ----------
    params : DriveParams
        Drive parameters.
    command_period : float
        Nominal period of the command stream (s); the watchdog timeout is
        ``params.watchdog_periods * command_period``.

    Notes
    -----
    Until the first valid command the unit is disabled and stands still; the watchdog is
    armed by the first command, so a robot waiting for its controller does not count a
    watchdog trip. A non-finite commanded value is treated as an invalid command (ignored).
    """

    def __init__(self, params: DriveParams, command_period: float) -> None:
        _check("command_period", command_period)
        self.params = params
        self.command_period = command_period
        self.timeout = params.watchdog_periods * command_period
        self.reset()

    def reset(self) -> None:
        """Back to standstill, disabled, no command seen."""
        self.speed = 0.0
        self.angle = 0.0
        self.cmd_speed = 0.0
        self.cmd_angle = 0.0
        self.enable = False
        self.brake = False
        self.last_command: float | None = None
        self.watchdog = False
        self.limit = False
        self.trips = 0
        self.invalid_commands = 0

    def command(
        self, t: float, speed: float, angle: float, enable: bool = True, brake: bool = False
    ) -> bool:
        """Accept a command received at time ``t`` (s). Return False if it was invalid.

        Parameters
        ----------
        t : float
            Receive time (s, the model's time base).
        speed : float
            Commanded wheel speed (m/s), clamped to ``+-speed_max``.
        angle : float
            Commanded steering angle (rad), clamped to ``+-steer_angle_max``.
        enable, brake : bool
            ``enable=False`` or ``brake=True`` ramps the wheel to zero (``brake_decel``).
        """
        if not (math.isfinite(speed) and math.isfinite(angle) and math.isfinite(t)):
            self.invalid_commands += 1
            return False
        p = self.params
        s = _clamp(speed, p.speed_max)
        a = _clamp(angle, p.steer_angle_max)
        self.limit = s != speed or a != angle
        self.cmd_speed, self.cmd_angle = s, a
        self.enable, self.brake = bool(enable), bool(brake)
        self.last_command = t
        self.watchdog = False
        return True

    def check_watchdog(self, t: float) -> bool:
        """Trip the watchdog if the last command is older than the timeout at ``t``."""
        if (
            not self.watchdog
            and self.last_command is not None
            and t - self.last_command > self.timeout + 1e-9
        ):
            self.watchdog = True
            self.trips += 1
        return self.watchdog

    @property
    def running(self) -> bool:
        """True when the wheel follows its command (no watchdog, enabled, no brake)."""
        return (
            self.last_command is not None and not self.watchdog and self.enable and not self.brake
        )

    def step(self, t: float, dt: float) -> DriveState:
        """Advance the unit from ``t`` to ``t + dt`` (s) and return its state at ``t + dt``.

        Speed loop (running): ``v' = (v_cmd - v) / tau_speed`` with ``|v'| <= accel_max``,
        integrated exactly over ``dt`` for the lag and then clamped. Watchdog / brake /
        disabled: ``v`` ramps to 0 at ``brake_decel``; steering is held.
        """
        self.advance(t, dt)
        return self.state

    def advance(self, t: float, dt: float) -> None:
        """:meth:`step` without building the state object (the robot's inner loop)."""
        p = self.params
        self.check_watchdog(t)
        if self.running:
            if p.ideal:
                self.speed, self.angle = self.cmd_speed, self.cmd_angle
            else:
                if p.tau_speed > 0:
                    lag = (self.cmd_speed - self.speed) * -math.expm1(-dt / p.tau_speed)
                else:
                    lag = self.cmd_speed - self.speed
                self.speed += _clamp(lag, p.accel_max * dt)
                self.angle = _toward(self.angle, self.cmd_angle, p.steer_rate_max * dt)
        else:
            self.speed = _toward(self.speed, 0.0, p.brake_decel * dt)

    @property
    def state(self) -> DriveState:
        """Current state (status frame contents)."""
        return DriveState(
            speed=self.speed,
            angle=self.angle,
            enabled=self.running,
            watchdog=self.watchdog,
            limit=self.limit,
            fault=self.watchdog,
        )


@dataclass(frozen=True)
class RobotParams:
    """The virtual robot: initial pose and integration step.

    Its sensor's rate is the controller's, ``controller.rate_hz`` (the controller runs on
    every position frame), given to the robot node with it.

    Attributes
    ----------
    x0, y0 : float
        Initial position (m). Paper: (3, 1).
    beta0 : float
        Initial heading (rad); the same default as ``SimParams.beta0``.
    substeps : int
        Plant / drive integration steps per sensor period (RK4 plant).
    """

    x0: float = 3.0
    y0: float = 1.0
    beta0: float = math.pi / 4
    substeps: int = 10

    def __post_init__(self) -> None:
        for name in ("x0", "y0", "beta0"):
            check_finite(f"robot.{name}", getattr(self, name))
        check_int("robot.substeps", self.substeps, 1, 10_000)
