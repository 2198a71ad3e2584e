"""Vehicle model: the unicycle (4), the dynamic compensator (6), the robot on its wheels.

The plant integrates ``x' = v cos(beta), y' = v sin(beta), beta' = omega`` (4) with
classical RK4 under a zero-order hold of ``(v, omega)``. The compensator
``zeta' = f, v = zeta`` (6) belongs to the controller (it is a controller state); it is
provided here as :func:`compensator_step` so that every user integrates it the same way.
"""

from __future__ import annotations

import bisect
import math
from typing import NamedTuple

from hilbridge.core.drive import DriveParams, DriveUnitModel
from hilbridge.core.kinematics import body_twist_from_wheels
from hilbridge.core.model_error import ModelError, clamp_slip
from hilbridge.core.params import Geometry

__all__ = ["UnicycleState", "Unicycle", "WheeledPlant", "compensator_step"]

_ZERO4 = (0.0, 0.0, 0.0, 0.0)


class UnicycleState(NamedTuple):
    """Pose of the robot's COG in the world frame: ``x, y`` (m), heading ``beta`` (rad)."""

    x: float
    y: float
    beta: float


class Unicycle:
    """The kinematic unicycle (4), integrated with RK4 under zero-order hold."""

    @staticmethod
    def derivative(state: UnicycleState, v: float, omega: float) -> tuple[float, float, float]:
        """Right-hand side of (4): ``(v cos beta, v sin beta, omega)`` (m/s, m/s, rad/s)."""
        return v * math.cos(state.beta), v * math.sin(state.beta), omega

    def step(
        self,
        state: UnicycleState,
        v: float,
        omega: float,
        dt: float,
        substeps: int = 1,
    ) -> UnicycleState:
        """Advance the pose by ``dt`` with ``(v, omega)`` held constant.

        Parameters
        ----------
        state : UnicycleState
            Pose at the start of the interval.
        v : float
            Body speed (m/s) held over the interval.
        omega : float
            Yaw rate (rad/s) held over the interval.
        dt : float
            Interval (s), >= 0.
        substeps : int
            Number of RK4 steps of ``dt / substeps``.

        Returns
        -------
        UnicycleState
            Pose at the end of the interval (``beta`` not wrapped: it stays continuous).
        """
        if substeps < 1:
            raise ValueError(f"substeps: must be >= 1, got {substeps}")
        h = dt / substeps
        x, y, b = state
        for _ in range(substeps):
            # beta' = omega is constant, so the four stages only differ in beta
            b2 = b + 0.5 * h * omega
            b4 = b + h * omega
            c = math.cos(b) + 4.0 * math.cos(b2) + math.cos(b4)
            s = math.sin(b) + 4.0 * math.sin(b2) + math.sin(b4)
            x += h * v * c / 6.0
            y += h * v * s / 6.0
            b = b4
        return UnicycleState(x, y, b)


def compensator_step(zeta: float, f: float, dt: float, zeta_min: float, zeta_max: float) -> float:
    """One zero-order-hold step of the dynamic compensator (6), ``zeta' = f``.

    Parameters
    ----------
    zeta : float
        Compensator state = commanded speed ``v`` (m/s).
    f : float
        Its derivative (m/s^2), held over ``dt``.
    dt : float
        Interval (s).
    zeta_min, zeta_max : float
        Clamp (m/s); ``zeta_min > 0`` is Assumption 2 (keeps Theta invertible).

    Returns
    -------
    float
        ``clip(zeta + f dt, zeta_min, zeta_max)``.
    """
    z = zeta + f * dt
    return min(max(z, zeta_min), zeta_max)


class WheeledPlant:
    """The robot on its four drive units, with the model error the controller does not know.

    One fine step (:meth:`advance`): each drive unit's speed loop and steering servo
    (:class:`~hilbridge.core.drive.DriveUnitModel`, per-wheel parameters from
    ``error.drive_params``); each wheel's ground velocity from its speed, radius error and
    slip, at its angle plus steering offset; the body twist by least squares over the four
    wheels (:func:`~hilbridge.core.kinematics.body_twist_from_wheels`, the true geometry);
    the pose by RK4 (4). :meth:`sensed` is the position the sensor reports, ``latency``
    late. The virtual robot node and the offline simulator both run this class.

    Parameters
    ----------
    drive : DriveParams
        Drive units (all four alike before the model error).
    error : ModelError
        Model error (zero: none).
    geometry : Geometry
        Wheel positions (m).
    pose : UnicycleState
        Initial pose.
    command_period : float
        Period of the command stream (s), for the drives' watchdogs.
    """

    def __init__(
        self,
        drive: DriveParams,
        error: ModelError,
        geometry: Geometry,
        pose: UnicycleState,
        command_period: float,
    ) -> None:
        self.error = error
        self.geometry = geometry
        self.drives = [
            DriveUnitModel(error.drive_params(drive, i), command_period) for i in range(4)
        ]
        self.pose = pose
        self.unicycle = Unicycle()
        self._exact = not (
            error.wheel_radius_error != _ZERO4
            or error.steer_offset != _ZERO4
            or error.slip_ratio
            or error.slip_accel
        )
        self._gain = [1.0 + r for r in error.wheel_radius_error]
        self._offset = list(error.steer_offset)
        # pose history for the sensor's latency: (t, x, y), oldest first
        self._t: list[float] = [0.0]
        self._xy: list[tuple[float, float]] = [(pose.x, pose.y)]

    def command(
        self,
        wheel: int,
        t: float,
        speed: float,
        angle: float,
        enable: bool = True,
        brake: bool = False,
    ) -> bool:
        """Command drive ``wheel`` (0..3) at time ``t`` (s); False if the command was invalid."""
        return self.drives[wheel].command(t, speed, angle, enable=enable, brake=brake)

    def wheel_velocities(self, h: float, before: list[float]) -> tuple[list[float], list[float]]:
        """Ground speeds (m/s) and true angles (rad) of the wheels, after a step of ``h`` s."""
        drives = self.drives
        if self._exact:
            return [d.speed for d in drives], [d.angle for d in drives]
        e = self.error
        speeds = []
        for i, d in enumerate(drives):
            v = d.speed
            s = e.slip_ratio
            if e.slip_accel and h > 0:
                a = (v - before[i]) / h
                s += e.slip_accel * a * (1.0 if v >= 0 else -1.0)
            speeds.append(v * self._gain[i] * (1.0 - clamp_slip(s)))
        angles = [d.angle + o for d, o in zip(drives, self._offset, strict=True)]
        return speeds, angles

    def advance(self, t: float, h: float) -> None:
        """Advance drives and body from ``t`` to ``t + h`` (s)."""
        drives = self.drives
        before = [d.speed for d in drives] if self.error.slip_accel else []
        for d in drives:
            d.advance(t, h)
        speeds, angles = self.wheel_velocities(h, before)
        v, omega = body_twist_from_wheels(speeds, angles, self.geometry)
        self.pose = self.unicycle.step(self.pose, v, omega, h, 1)
        if self.error.latency > 0:
            self._t.append(t + h)
            self._xy.append((self.pose.x, self.pose.y))
            # keep what the latency can reach back to (and one step more)
            horizon = t + h - self.error.latency - 2.0 * h
            if len(self._t) > 64 and self._t[32] < horizon:
                cut = bisect.bisect_left(self._t, horizon) - 1
                if cut > 0:
                    del self._t[:cut], self._xy[:cut]

    def sensed(self, t: float) -> tuple[float, float]:
        """True position (m) as the sensor reports it at ``t``: the pose at ``t - latency``.

        Linear interpolation between fine steps; before the first step, the initial pose.
        """
        latency = self.error.latency
        if latency <= 0:
            return self.pose.x, self.pose.y
        tq = t - latency
        ts = self._t
        if tq <= ts[0]:
            return self._xy[0]
        if tq >= ts[-1]:
            return self._xy[-1]
        j = bisect.bisect_right(ts, tq)
        t0, t1 = ts[j - 1], ts[j]
        (x0, y0), (x1, y1) = self._xy[j - 1], self._xy[j]
        w = (tq - t0) / (t1 - t0) if t1 > t0 else 1.0
        return x0 + w * (x1 - x0), y0 + w * (y1 - y0)
