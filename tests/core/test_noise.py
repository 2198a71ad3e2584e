"""Measurement noise cases: the formulas of the paper's Section 5."""

from __future__ import annotations

import math

import numpy as np

from hilbridge.core.noise import MeasurementNoise
from hilbridge.core.params import (
    NoiseParams,
)


def test_noise_cases_formulas() -> None:
    slow = MeasurementNoise(NoiseParams(kind="slow"))
    assert slow.sample(3.0, 1.0, -2.0) == (0.3 * math.tanh(1.0), 0.2 * math.tanh(-2.0))
    fast = MeasurementNoise(NoiseParams(kind="fast"))
    assert fast.sample(0.5, 9.0, 9.0) == (0.3 * math.sin(5.0), 0.25 * math.cos(5.0))
    g = MeasurementNoise(NoiseParams(sigma=0.1, seed=3))
    first = [g.sample(0.0, 0.0, 0.0) for _ in range(3)]
    g.reset()
    assert [g.sample(0.0, 0.0, 0.0) for _ in range(3)] == first
    xs = np.array([g.sample(0.0, 0.0, 0.0)[0] for _ in range(4000)])
    assert 0.09 < xs.std() < 0.11
