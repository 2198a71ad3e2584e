"""Sampled-data closed-loop simulator (Section 5).

The controller (:class:`~hilbridge.core.pipeline.ControllerCore`, the very object the CAN
controller node calls) runs at ``rate_hz``; the unicycle plant (4) is integrated with RK4 at
``substeps`` finer steps under a zero-order hold of the commanded body twist. Sample ``k`` is
taken at ``t_k = k / rate_hz`` (controller time starts at 0 with the first sample) from the
true pose plus the measurement noise of the chosen case. Deterministic for a seed.

With ``params.drive`` set or a model error (``params.model_error``), the body moves on
its four drive units instead (:class:`~hilbridge.core.plant.WheeledPlant`, the virtual
robot's plant), and the sensor may be late or run at another rate than the controller.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hilbridge.core.drive import DriveParams
from hilbridge.core.kinematics import body_twist_from_wheels
from hilbridge.core.noise import MeasurementNoise
from hilbridge.core.params import SimParams
from hilbridge.core.pipeline import ControllerCore
from hilbridge.core.plant import Unicycle, UnicycleState, WheeledPlant
from hilbridge.core.trajectory import make_trajectory

__all__ = ["SimResult", "simulate"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SimResult:
    """Time series of one run, one entry per controller sample.

    Attributes
    ----------
    t : array
        Sample times (s).
    x, y, beta : array
        True pose at the sample (m, m, rad).
    x_meas, y_meas : array
        Measured position (m).
    x_f, y_f : array
        Prefiltered position (m).
    x_d, y_d : array
        Reference (m).
    p3_hat, p4_hat : array
        Observer estimates of sin/cos(beta).
    v, omega : array
        Commanded body twist (m/s, rad/s).
    wheel_speed, wheel_angle : array, shape (n, 4)
        Wheel setpoints (m/s, rad).
    saturated : array of bool
    params : SimParams
    """

    t: FloatArray
    x: FloatArray
    y: FloatArray
    beta: FloatArray
    x_meas: FloatArray
    y_meas: FloatArray
    x_f: FloatArray
    y_f: FloatArray
    x_d: FloatArray
    y_d: FloatArray
    p3_hat: FloatArray
    p4_hat: FloatArray
    v: FloatArray
    omega: FloatArray
    wheel_speed: FloatArray
    wheel_angle: FloatArray
    saturated: NDArray[np.bool_]
    params: SimParams

    @property
    def e_x(self) -> FloatArray:
        """True tracking error in x (m)."""
        return self.x - self.x_d

    @property
    def e_y(self) -> FloatArray:
        """True tracking error in y (m)."""
        return self.y - self.y_d

    @property
    def est_p3(self) -> FloatArray:
        """Estimation error ``sin(beta) - p3_hat`` (18)."""
        return np.sin(self.beta) - self.p3_hat

    @property
    def est_p4(self) -> FloatArray:
        """Estimation error ``cos(beta) - p4_hat`` (18)."""
        return np.cos(self.beta) - self.p4_hat


def simulate(params: SimParams, progress: Callable[[float], None] | None = None) -> SimResult:
    """Run the closed loop of Section 5.

    Parameters
    ----------
    params : SimParams
        Duration, initial pose, plant sub-steps, controller and noise parameters.
    progress : callable, optional
        Called with the completed fraction (0..1) about every 10 % of the run.

    Returns
    -------
    SimResult
    """
    cp = params.controller
    if params.drive is not None or params.model_error.active:
        return _simulate_wheeled(params, progress)
    dt = 1.0 / cp.rate_hz
    n = int(math.floor(params.duration * cp.rate_hz + 1e-9)) + 1
    core = ControllerCore(cp)
    noise = MeasurementNoise(params.noise)
    plant = Unicycle()
    traj = make_trajectory(cp.trajectory)
    state = UnicycleState(params.x0, params.y0, params.beta0)

    names: tuple[str, ...] = ("t", "x", "y", "beta", "x_meas", "y_meas", "x_f", "y_f")
    names += ("x_d", "y_d", "p3_hat", "p4_hat", "v", "omega")
    cols = {k: np.empty(n) for k in names}
    ws = np.empty((n, 4))
    wa = np.empty((n, 4))
    sat = np.zeros(n, dtype=bool)
    every = max(1, n // 10)
    for k in range(n):
        t = k * dt
        n_x, n_y = noise.sample(t, state.x, state.y)
        xm, ym = state.x + n_x, state.y + n_y
        out = core.step(t, xm, ym)
        ref = traj.ref(out.t_ref)  # (= t: the simulated sensor never stops)
        for name, val in (
            ("t", t),
            ("x", state.x),
            ("y", state.y),
            ("beta", state.beta),
            ("x_meas", xm),
            ("y_meas", ym),
            ("x_f", out.x_f),
            ("y_f", out.y_f),
            ("x_d", ref.x),
            ("y_d", ref.y),
            ("p3_hat", out.p3_hat),
            ("p4_hat", out.p4_hat),
            ("v", out.v),
            ("omega", out.omega),
        ):
            cols[name][k] = val
        speeds = [w.speed for w in out.wheels]
        angles = [w.angle for w in out.wheels]
        ws[k] = speeds
        wa[k] = angles
        sat[k] = out.saturated
        if params.twist_from_wheels:
            v, omega = body_twist_from_wheels(speeds, angles, cp.geometry)
        else:
            v, omega = out.v, out.omega
        state = plant.step(state, v, omega, dt, params.substeps)
        if progress is not None and (k + 1) % every == 0:
            progress((k + 1) / n)
    return SimResult(wheel_speed=ws, wheel_angle=wa, saturated=sat, params=params, **cols)


def _simulate_wheeled(
    params: SimParams, progress: Callable[[float], None] | None = None
) -> SimResult:
    """:func:`simulate` with the body on its four drive units and the model error.

    The same plant and the same order of events as the virtual robot node in lockstep
    (:class:`~hilbridge.core.plant.WheeledPlant`): at sample ``k`` (true time
    ``k * dt_true``; the controller's time is ``k / rate_hz``) the sensor reports the
    delayed position plus noise, the controller ticks, the four wheel commands are applied
    and the plant advances ``dt_true`` in ``substeps`` fine steps.
    """
    cp = params.controller
    me = params.model_error
    dt = 1.0 / cp.rate_hz
    dt_true = me.sensor_period(dt)
    n = int(math.floor(params.duration * cp.rate_hz + 1e-9)) + 1
    core = ControllerCore(cp)
    noise = MeasurementNoise(params.noise)
    traj = make_trajectory(cp.trajectory)
    drive = params.drive if params.drive is not None else DriveParams(ideal=True)
    plant = WheeledPlant(
        drive, me, cp.geometry, UnicycleState(params.x0, params.y0, params.beta0), dt_true
    )
    m = params.substeps
    h = dt_true / m

    names: tuple[str, ...] = ("t", "x", "y", "beta", "x_meas", "y_meas", "x_f", "y_f")
    names += ("x_d", "y_d", "p3_hat", "p4_hat", "v", "omega")
    cols = {k: np.empty(n) for k in names}
    ws = np.empty((n, 4))
    wa = np.empty((n, 4))
    sat = np.zeros(n, dtype=bool)
    every = max(1, n // 10)
    for k in range(n):
        t = k * dt
        t_true = k * dt_true
        xs, ys = plant.sensed(t_true)
        n_x, n_y = noise.sample(t_true, xs, ys)
        xm, ym = xs + n_x, ys + n_y
        out = core.step(t, xm, ym)
        ref = traj.ref(t)
        pose = plant.pose
        row: tuple[float, ...] = (pose.x, pose.y, pose.beta, xm, ym, out.x_f, out.y_f)
        row += (ref.x, ref.y, out.p3_hat, out.p4_hat, out.v, out.omega)
        cols["t"][k] = t
        for name, val in zip(names[1:], row, strict=True):
            cols[name][k] = val
        for i, w in enumerate(out.wheels):
            ws[k, i] = w.speed
            wa[k, i] = w.angle
            plant.command(i, t_true, w.speed, w.angle)
        sat[k] = out.saturated
        for j in range(m):
            plant.advance(t_true + j * h, h)
        if progress is not None and (k + 1) % every == 0:
            progress((k + 1) / n)
    return SimResult(wheel_speed=ws, wheel_angle=wa, saturated=sat, params=params, **cols)
