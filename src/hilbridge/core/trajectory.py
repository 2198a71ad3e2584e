"""Reference paths with analytic first and second derivatives.

All references are functions of the controller time ``t`` (s, 0 at the first sample).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import NamedTuple, Protocol

import numpy as np

from hilbridge.core.params import TrajectorySpec

__all__ = [
    "RefPoint",
    "Trajectory",
    "PaperCircle",
    "Circle",
    "FigureEight",
    "StraightTurn",
    "make_trajectory",
    "nearest_time",
]


class RefPoint(NamedTuple):
    """Reference position (m), velocity (m/s) and acceleration (m/s^2) at one time."""

    x: float
    y: float
    dx: float
    dy: float
    ddx: float
    ddy: float


class Trajectory(Protocol):
    """A reference path: ``ref(t)`` gives position and its analytic derivatives."""

    def ref(self, t: float) -> RefPoint:  # pragma: no cover - protocol
        """Reference at time ``t`` (s)."""
        ...

    def positions(self, t: Iterable[float]) -> np.ndarray:
        """Reference positions ``(x_d, y_d)`` (m) at the times ``t`` (s), shape (n, 2)."""
        return np.array([self.ref(float(tk))[:2] for tk in t], dtype=float).reshape(-1, 2)


class PaperCircle(Trajectory):
    """Section 5: ``x_d = 2 sin t, y_d = 2 cos t`` (2 m circle, clockwise, 2 m/s)."""

    def ref(self, t: float) -> RefPoint:
        """Reference at time ``t`` (s)."""
        s, c = math.sin(t), math.cos(t)
        return RefPoint(2.0 * s, 2.0 * c, 2.0 * c, -2.0 * s, -2.0 * s, -2.0 * c)


class Circle(Trajectory):
    """Counter-clockwise circle of radius ``r`` (m) at path speed ``speed`` (m/s).

    ``x_d = cx + r cos(w t), y_d = cy + r sin(w t)``, ``w = speed / r``.
    """

    def __init__(self, radius: float, speed: float, cx: float = 0.0, cy: float = 0.0) -> None:
        self.r, self.w, self.cx, self.cy = radius, speed / radius, cx, cy

    def ref(self, t: float) -> RefPoint:
        """Reference at time ``t`` (s)."""
        r, w = self.r, self.w
        c, s = math.cos(w * t), math.sin(w * t)
        return RefPoint(
            self.cx + r * c, self.cy + r * s, -r * w * s, r * w * c, -r * w * w * c, -r * w * w * s
        )


class FigureEight(Trajectory):
    """Lemniscate of Gerono: ``x_d = cx + a sin(w t), y_d = cy + (a/2) sin(2 w t)``.

    ``a`` is the half width (m); ``w = speed / (a sqrt 2)`` makes the speed at the crossing
    equal ``speed`` (m/s).
    """

    def __init__(self, a: float, speed: float, cx: float = 0.0, cy: float = 0.0) -> None:
        self.a, self.w, self.cx, self.cy = a, speed / (a * math.sqrt(2.0)), cx, cy

    def ref(self, t: float) -> RefPoint:
        """Reference at time ``t`` (s)."""
        a, w = self.a, self.w
        s1, c1 = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
        return RefPoint(
            self.cx + a * s1,
            self.cy + 0.5 * a * s2,
            a * w * c1,
            a * w * c2,
            -a * w * w * s1,
            -2.0 * a * w * w * s2,
        )


class StraightTurn(Trajectory):
    """Straight along +x from ``(cx, cy)`` for ``length`` m, then a left circular turn.

    Constant path speed ``speed`` (m/s); turn radius ``radius`` (m). The acceleration jumps
    from 0 to ``speed^2/radius`` at the junction (piecewise analytic).
    """

    def __init__(
        self, length: float, radius: float, speed: float, cx: float = 0.0, cy: float = 0.0
    ) -> None:
        self.length, self.r, self.speed, self.cx, self.cy = length, radius, speed, cx, cy
        self.t1 = length / speed

    def ref(self, t: float) -> RefPoint:
        """Reference at time ``t`` (s)."""
        u = self.speed
        if t <= self.t1:
            return RefPoint(self.cx + u * t, self.cy, u, 0.0, 0.0, 0.0)
        w = u / self.r
        phi = w * (t - self.t1)
        s, c = math.sin(phi), math.cos(phi)
        x0 = self.cx + self.length
        return RefPoint(
            x0 + self.r * s,
            self.cy + self.r * (1.0 - c),
            u * c,
            u * s,
            -u * w * s,
            u * w * c,
        )


def nearest_time(traj: Trajectory, x: float, y: float, t0: float, t1: float, step: float) -> float:
    """The time in ``[t0, t1]`` at which the reference passes nearest to ``(x, y)``.

    The first local minimum of the distance found on a grid of ``step`` (s), refined by
    golden-section search in the grid interval around it.

    Parameters
    ----------
    traj : Trajectory
    x, y : float
        Position (m).
    t0, t1 : float
        Search interval (s), ``t0 <= t1``.
    step : float
        Grid spacing (s), > 0; at most 1000 grid points are used.

    Returns
    -------
    float
        Reference time (s).
    """
    if not (t1 > t0):
        return t0

    def d2(t: float) -> float:
        r = traj.ref(t)
        return (r.x - x) ** 2 + (r.y - y) ** 2

    n = min(1000, max(1, math.ceil((t1 - t0) / step)))
    h = (t1 - t0) / n
    best_i, best = 0, d2(t0)
    for i in range(1, n + 1):
        v = d2(t0 + i * h)
        if v < best:
            best_i, best = i, v
        elif v > best and best_i == i - 1:
            break  # past the first local minimum
    a, b = t0 + max(best_i - 1, 0) * h, t0 + min(best_i + 1, n) * h
    g = (math.sqrt(5.0) - 1.0) / 2.0
    c, d = b - g * (b - a), a + g * (b - a)
    fc, fd = d2(c), d2(d)
    for _ in range(40):
        if fc < fd:
            b, d, fd = d, c, fc
            c = b - g * (b - a)
            fc = d2(c)
        else:
            a, c, fc = c, d, fd
            d = a + g * (b - a)
            fd = d2(d)
    return 0.5 * (a + b)


def make_trajectory(spec: TrajectorySpec) -> PaperCircle | Circle | FigureEight | StraightTurn:
    """Build the reference path described by ``spec``."""
    if spec.kind == "circle":
        return Circle(spec.radius, spec.speed, spec.cx, spec.cy)
    if spec.kind == "figure_eight":
        return FigureEight(spec.radius, spec.speed, spec.cx, spec.cy)
    if spec.kind == "straight_turn":
        return StraightTurn(spec.straight_length, spec.radius, spec.speed, spec.cx, spec.cy)
    return PaperCircle()
