"""Robust reduced-order observer of ``p3 = sin(beta)``, ``p4 = cos(beta)``, (14)-(15).

From (11), ``x' = zeta p4`` and ``y' = zeta p3``, so ``p3`` must be driven by the *y*
measurement and ``p4`` by *x* (paper-notes erratum 1), with the ``-l'(t) p`` terms of
erratum 2. The corrected observer (default) in continuous time is

.. math::

    \\hat p_3 = \\bar p_3 + l p_y,\\quad \\hat p_4 = \\bar p_4 + l p_x,\\quad
    \\dot{\\bar p}_3 = \\omega \\hat p_4 - l\\zeta\\hat p_3 - \\dot l p_y,\\quad
    \\dot{\\bar p}_4 = -\\omega \\hat p_3 - l\\zeta\\hat p_4 - \\dot l p_x,

i.e. ``p_hat' = [[0, w], [-w, 0]] p_hat + l (measured velocity - zeta p_hat)``, whose error
dynamics are (19) and decay as ``exp(-l zeta t)`` (23).

Discretisation (paper notes, "Sampled-data implementation matters"):

``"exact"`` (default)
    propagate ``p_hat`` exactly over one sample (a rotation by ``omega*dt``), then correct it
    with the *measured displacement* since the last sample minus the predicted one,
    ``p3 += l (dy_meas - dy_pred)``, ``p4 += l (dx_meas - dx_pred)``, where ``d_pred`` is the
    exact integral of ``zeta * p_hat`` along the rotation. This is the integral of the
    continuous correction term over the sample, so no ``l'`` term appears.
``"euler"``
    one forward-Euler step of ``p_bar`` per sample, then ``p_hat = p_bar + l p``.

``form="literal"`` is (14) exactly as printed (``p3_hat`` from ``p_x``,
``p4_hat = -p4_bar + l p_y``, no ``l'``), always forward Euler; it diverges in closed loop
and exists to demonstrate the erratum.
"""

from __future__ import annotations

import math

from hilbridge.core.params import ObserverParams

__all__ = ["RobustObserver", "arc_displacement"]

#: Estimates are clamped to this magnitude so that a diverging (literal) observer stays finite.
P_CLAMP = 100.0


def _clamp(p: float) -> float:
    if p != p:  # NaN
        return 0.0
    return min(max(p, -P_CLAMP), P_CLAMP)


def arc_displacement(
    p3: float, p4: float, zeta: float, omega: float, dt: float
) -> tuple[float, float, float, float]:
    """Displacement and rotated heading after ``dt`` on the model (11).

    Integrates ``x' = zeta p4, y' = zeta p3, p3' = omega p4, p4' = -omega p3`` exactly for
    constant ``zeta, omega`` (zero-order hold).

    Parameters
    ----------
    p3, p4 : float
        ``sin``/``cos`` of the heading (or their estimates) at the start.
    zeta : float
        Speed (m/s).
    omega : float
        Yaw rate (rad/s).
    dt : float
        Interval (s).

    Returns
    -------
    tuple of float
        ``(dx, dy, p3_end, p4_end)``: displacement (m) and rotated ``(p3, p4)``.
    """
    th = omega * dt
    if abs(th) < 1e-4:
        # series of sin(th)/omega and (1 - cos th)/omega: avoids 0/0
        s_w = dt * (1.0 - th * th / 6.0)
        c_w = 0.5 * dt * th * (1.0 - th * th / 12.0)
    else:
        s_w = math.sin(th) / omega
        c_w = (1.0 - math.cos(th)) / omega
    dx = zeta * (p4 * s_w - p3 * c_w)
    dy = zeta * (p3 * s_w + p4 * c_w)
    c, s = math.cos(th), math.sin(th)
    return dx, dy, p3 * c + p4 * s, p4 * c - p3 * s


class RobustObserver:
    """The observer (14)-(15), corrected (default) or paper-literal, sampled.

    Call order per sample: :meth:`predict` (with the command held over the interval that
    just ended), then :meth:`correct` with the position at the sample, or :meth:`coast` when
    there is no measurement.

    Parameters
    ----------
    params : ObserverParams
        Gains ``l_o, l_a, l_n``, form, discretisation and initial estimates.
    """

    def __init__(self, params: ObserverParams) -> None:
        self.params = params
        self._literal = params.form == "literal"
        self._euler = self._literal or params.discretisation == "euler"
        # gain (15) constants, looked up once per tick otherwise
        self._l_span = params.l_o - params.l_a
        self._neg_l_n = -params.l_n
        self._l_a = params.l_a
        # the state, all set by reset(): a new observer is one reset at t = 0 at the origin
        self.p3: float  # estimates p3_hat, p4_hat
        self.p4: float
        self._p3_bar: float  # Euler forms: p_hat = p_bar + l p
        self._p4_bar: float
        self._px: float  # position at the last sample (m)
        self._py: float
        self._px_pred: float  # predicted position at the current sample (m)
        self._py_pred: float
        self._open: bool  # predicted since the last correction (sub-steps add up)
        self._t: float
        self._t_gain: float  # time origin of the gain schedule (15)
        self.reset(0.0, 0.0, 0.0)

    def gain(self, t: float) -> float:
        """Observer gain ``l(t) = (l_o - l_a) exp(-l_n t) + l_a`` (15).

        ``t`` counts from the start, or from the last :meth:`restart_gain`.
        """
        return self._l_span * math.exp(self._neg_l_n * max(t - self._t_gain, 0.0)) + self._l_a

    def gain_dot(self, t: float) -> float:
        """``l'(t) = -l_n (l_o - l_a) exp(-l_n t)`` (erratum 2)."""
        p = self.params
        return -p.l_n * (p.l_o - p.l_a) * math.exp(-p.l_n * max(t - self._t_gain, 0.0))

    def restart_gain(self) -> None:
        """Restart the gain schedule (15) at the current sample, keeping the estimates.

        After the robot stood still (no motion, no information on the heading) the estimate
        is as uncertain as at the start: the gain goes back to ``l_o`` and decays again.
        """
        self._t_gain = self._t
        self._sync_bar()

    def _sync_bar(self) -> None:
        """Euler forms: keep ``p_hat = p_bar + l p`` after ``p_hat``, ``p`` or ``l`` was set."""
        if self._euler:
            l_t = self.gain(self._t)
            if self._literal:
                self._p3_bar = self.p3 - l_t * self._px
                self._p4_bar = l_t * self._py - self.p4
            else:
                self._p3_bar = self.p3 - l_t * self._py
                self._p4_bar = self.p4 - l_t * self._px

    def shift(self, dx: float, dy: float) -> None:
        """Move the predicted position at the current sample by ``(dx, dy)`` (m).

        A displacement the model missed that tells nothing about the heading (the first
        sample after a stop: the braking model is off by when the brake began): the next
        :meth:`correct` does not read it as a heading error. The estimates are kept.
        """
        self._px_pred += dx
        self._py_pred += dy
        if self._euler:
            # p_hat = p_bar + l p at the correction: the bar states absorb l * shift
            l_t = self.gain(self._t)
            if self._literal:
                self._p3_bar -= l_t * dx
                self._p4_bar += l_t * dy
            else:
                self._p3_bar -= l_t * dy
                self._p4_bar -= l_t * dx

    def turn(self, theta: float) -> None:
        """Rotate the estimate ``(p3_hat, p4_hat)`` by ``theta`` (rad), as a heading change."""
        c, s = math.cos(theta), math.sin(theta)
        p3, p4 = self.p3, self.p4
        self.p3, self.p4 = _clamp(p3 * c + p4 * s), _clamp(p4 * c - p3 * s)
        self._sync_bar()

    def reset(self, t: float, px: float, py: float) -> None:
        """Start at time ``t`` (s) from the initial estimates with position ``(px, py)`` (m)."""
        p = self.params
        self.p3, self.p4 = p.p3_0, p.p4_0
        self._t = t
        self._t_gain = 0.0
        self._px = self._px_pred = px
        self._py = self._py_pred = py
        self._open = False
        l_t = self.gain(t)
        if self._literal:
            self._p3_bar = self.p3 - l_t * px
            self._p4_bar = l_t * py - self.p4
        else:
            self._p3_bar = self.p3 - l_t * py
            self._p4_bar = self.p4 - l_t * px

    def predict(self, zeta: float, omega: float, dt: float) -> tuple[float, float]:
        """Propagate over the interval ``dt`` (s) that ended, under the held command.

        Parameters
        ----------
        zeta : float
            Speed held over the interval (m/s).
        omega : float
            Yaw rate held over the interval (rad/s).
        dt : float
            Interval (s).

        Returns
        -------
        tuple of float
            Predicted displacement ``(dx, dy)`` (m) over the interval, ``zeta * p_hat * dt``
            integrated on the model (the motion prefilter's control input).

        Notes
        -----
        Several calls before the next :meth:`correct` or :meth:`coast` are sub-steps of one
        interval: the predicted position adds their displacements up.
        """
        t0 = self._t
        if self._euler:
            dx, dy = zeta * self.p4 * dt, zeta * self.p3 * dt
            l_t = self.gain(t0)
            if self._literal:
                # (14) as printed: no l' term
                self._p3_bar += dt * (omega * self.p4 - l_t * zeta * self.p3)
                self._p4_bar += dt * (-omega * self.p3 - l_t * zeta * self.p4)
            else:
                ld = self.gain_dot(t0)
                self._p3_bar += dt * (omega * self.p4 - l_t * zeta * self.p3 - ld * self._py)
                self._p4_bar += dt * (-omega * self.p3 - l_t * zeta * self.p4 - ld * self._px)
        else:
            dx, dy, p3, p4 = arc_displacement(self.p3, self.p4, zeta, omega, dt)
            # _clamp only when needed (a finite estimate within the clamp is kept as is)
            self.p3 = p3 if -P_CLAMP <= p3 <= P_CLAMP else _clamp(p3)
            self.p4 = p4 if -P_CLAMP <= p4 <= P_CLAMP else _clamp(p4)
        self._t = t0 + dt
        if self._open:
            # a further sub-step of the same interval: displacements add up
            self._px_pred += dx
            self._py_pred += dy
        else:
            self._px_pred = self._px + dx
            self._py_pred = self._py + dy
            self._open = True
        return dx, dy

    def correct(self, px: float, py: float) -> tuple[float, float]:
        """Correct with the (prefiltered) position ``(px, py)`` (m) at the current sample.

        Returns
        -------
        tuple of float
            ``(p3_hat, p4_hat)``.
        """
        l_t = self._l_span * math.exp(self._neg_l_n * max(self._t - self._t_gain, 0.0)) + self._l_a
        if self._literal:
            self.p3 = _clamp(self._p3_bar + l_t * px)
            self.p4 = _clamp(-self._p4_bar + l_t * py)
        elif self._euler:
            self.p3 = _clamp(self._p3_bar + l_t * py)
            self.p4 = _clamp(self._p4_bar + l_t * px)
        else:
            # erratum 1: sin(beta) is corrected by y, cos(beta) by x
            p3 = self.p3 + l_t * (py - self._py_pred)
            p4 = self.p4 + l_t * (px - self._px_pred)
            self.p3 = p3 if -P_CLAMP <= p3 <= P_CLAMP else _clamp(p3)
            self.p4 = p4 if -P_CLAMP <= p4 <= P_CLAMP else _clamp(p4)
        self._px, self._py = px, py
        self._open = False
        return self.p3, self.p4

    def coast(self) -> tuple[float, float]:
        """No measurement at this sample: accept the prediction (no correction).

        Returns
        -------
        tuple of float
            ``(p3_hat, p4_hat)``.
        """
        if self._euler:
            return self.correct(self._px_pred, self._py_pred)
        self._px, self._py = self._px_pred, self._py_pred
        self._open = False
        return self.p3, self.p4

    @property
    def predicted_position(self) -> tuple[float, float]:
        """Position (m) the model predicts at the current sample (before the correction)."""
        return self._px_pred, self._py_pred
