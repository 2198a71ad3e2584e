"""Kalman prefilter of the measured position (Section 3: "passed through Kalman filter").

Three models (``PrefilterParams.model``):

``"motion"`` (default)
    state ``[x, y]``; the prediction is the robot's own motion model: the displacement
    ``zeta * p_hat * dt`` predicted by the observer is the control input ``B u`` (``F = B =
    H = I``, ``Q = q dt I``, ``R = r I``). It follows curves without lag (paper notes, "The
    prefilter must not add lag").
``"cv"``
    per-axis constant velocity, state ``[x, vx, y, vy]``, white-acceleration process noise
    of intensity ``q``. Lags on curved paths; available for comparison.
``"none"``
    pass-through (coasting still propagates with the motion model).

filterpy's ``predict``/``update`` functions are used on the small matrices.
"""

from __future__ import annotations

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import predict as kf_predict
from filterpy.kalman import update as kf_update

from hilbridge.core.params import PrefilterParams

__all__ = ["Prefilter"]


class Prefilter:
    """Position prefilter; :meth:`predict` every sample, then :meth:`update` if measured.

    Parameters
    ----------
    params : PrefilterParams
        Model and covariances.
    """

    def __init__(self, params: PrefilterParams) -> None:
        self.params = params
        self.model = params.model
        n = 4 if self.model == "cv" else 2
        self._x = np.zeros(n)
        self._P = np.eye(n)
        self._R = np.eye(2) * params.r
        if self.model == "cv":
            self._H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
        else:
            self._H = np.eye(2)
        self._I2 = np.eye(2)
        self._dt_cached = -1.0
        self._F = np.eye(n)
        self._Q = np.eye(n)
        # preallocated input and measurement vectors: filterpy reads them and keeps no
        # reference (it returns new x, P), so one array each serves every tick
        self._u = np.zeros(2)
        self._z = np.zeros(2)
        self.x = 0.0
        self.y = 0.0

    def _matrices(self, dt: float) -> None:
        if dt == self._dt_cached:
            return
        q = self.params.q
        if self.model == "cv":
            f = np.array([[1.0, dt], [0.0, 1.0]])
            qb = Q_continuous_white_noise(dim=2, dt=dt, spectral_density=q)
            self._F = np.zeros((4, 4))
            self._Q = np.zeros((4, 4))
            for k in (0, 2):
                self._F[k : k + 2, k : k + 2] = f
                self._Q[k : k + 2, k : k + 2] = qb
        else:
            # Q = q dt I, written in place (dt changes in its last bits from tick to tick)
            self._F = self._I2
            qdt = q * dt
            self._Q[0, 0] = qdt
            self._Q[1, 1] = qdt
        self._dt_cached = dt

    def reset(self, x: float, y: float) -> None:
        """Initialise on the first measurement ``(x, y)`` (m); covariance ``R``."""
        self.x, self.y = x, y
        if self.model == "cv":
            self._x = np.array([x, 0.0, y, 0.0])
            self._P = np.diag([self.params.r, 1.0, self.params.r, 1.0])
        else:
            self._x = np.array([x, y])
            self._P = self._R.copy()

    def shift(self, dx: float, dy: float) -> None:
        """Move the position estimate by ``(dx, dy)`` (m), covariance kept.

        A displacement the motion model missed (``ControllerCore``: the braking model's
        timing after a stop), applied before the measurement update.
        """
        self.x += dx
        self.y += dy
        if self.model == "cv":
            self._x[0] += dx
            self._x[2] += dy
        elif self.model != "none":
            self._x[0] += dx
            self._x[1] += dy

    def predict(self, dt: float, dx: float, dy: float) -> tuple[float, float]:
        """Time update over ``dt`` (s); ``(dx, dy)`` is the model displacement (m).

        Returns
        -------
        tuple of float
            Predicted position (m).
        """
        if self.model == "none":
            self.x += dx
            self.y += dy
            return self.x, self.y
        if dt <= 0.0:
            return self.x, self.y
        if dt != self._dt_cached:
            self._matrices(dt)
        if self.model == "cv":
            self._x, self._P = kf_predict(self._x, self._P, self._F, self._Q)
            self.x, self.y = float(self._x[0]), float(self._x[2])
        else:
            u = self._u
            u[0] = dx
            u[1] = dy
            self._x, self._P = kf_predict(self._x, self._P, self._F, self._Q, u, self._I2)
            self.x, self.y = self._x.tolist()  # Python floats, exactly the array's values
        return self.x, self.y

    def update(self, x_meas: float, y_meas: float) -> tuple[float, float]:
        """Measurement update with ``(x_meas, y_meas)`` (m).

        Returns
        -------
        tuple of float
            Filtered position (m).
        """
        if self.model == "none":
            self.x, self.y = x_meas, y_meas
            return self.x, self.y
        z = self._z
        z[0] = x_meas
        z[1] = y_meas
        self._x, self._P = kf_update(self._x, self._P, z, self._R, self._H)
        if self.model == "cv":
            self.x, self.y = float(self._x[0]), float(self._x[2])
        else:
            self.x, self.y = self._x.tolist()
        return self.x, self.y
