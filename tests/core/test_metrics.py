"""Tracking metrics over the steady-state window."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilbridge.core.metrics import max_ss, rms_ss


def test_metrics_window() -> None:
    t = np.arange(0.0, 20.0, 1.0)
    e = np.where(t < 10, 5.0, 1.0)
    assert rms_ss(t, e) == 1.0 and max_ss(t, e) == 1.0
    assert math.isnan(rms_ss(t, e, t_ss=100.0))
    assert rms_ss(t, np.column_stack([e * 0.6, e * 0.8])) == pytest.approx(1.0)
