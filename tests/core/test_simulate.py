"""Closed-loop simulator: paper targets, determinism, prefilter lag."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hilbridge.core.metrics import summary
from hilbridge.core.params import (
    ControllerParams,
    NoiseParams,
    PrefilterParams,
    SimParams,
    TrajectorySpec,
)
from hilbridge.core.simulate import SimResult, simulate


def _sim(
    controller: str = "smc", noise: str = "none", prefilter: str = "motion", **kw: object
) -> SimResult:
    cp = ControllerParams(controller=controller, prefilter=PrefilterParams(model=prefilter))
    return simulate(SimParams(controller=cp, noise=NoiseParams(kind=noise), **kw))  # type: ignore[arg-type]


def test_noise_free_smc_100hz_within_5_mm() -> None:
    m = summary(_sim())
    assert m["rms_ss"] <= 0.005
    assert m["max_ss"] <= 0.02


# docs/reproduction.md, main table (100 Hz, motion prefilter, seed 0): true rms, true max (mm)
DOCUMENTED = {
    ("slow", "smc"): (271.8, 311.0),
    ("slow", "dfl"): (271.2, 309.2),
    ("slow", "pid"): (273.1, 343.5),
    ("fast", "smc"): (23.1, 31.9),
    ("fast", "dfl"): (17.4, 23.9),
    ("fast", "pid"): (63.3, 111.2),
}


@pytest.mark.parametrize("controller", ["smc", "dfl", "pid"])
@pytest.mark.parametrize("noise", ["slow", "fast"])
def test_noisy_cases_stay_bounded(controller: str, noise: str) -> None:
    res = _sim(controller, noise)
    m = summary(res)
    assert m["max_ss"] < 0.6
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.v))
    # and they reproduce the documented figures, to their printed 0.1 mm (a deterministic
    # run: no bound wide enough to hide a wrong gain, sign or filter)
    rms_mm, max_mm = DOCUMENTED[(noise, controller)]
    assert m["rms_ss"] * 1e3 == pytest.approx(rms_mm, abs=0.1)
    assert m["max_ss"] * 1e3 == pytest.approx(max_mm, abs=0.1)


def test_slow_noise_is_a_bias_true_error_of_its_order() -> None:
    m = summary(_sim("smc", "slow"))
    # the controller tracks the corrupted measurement; the truth is off by ~the bias
    assert m["rms_meas_ss"] < 0.5 * m["rms_ss"]
    assert 0.1 < m["rms_ss"] < 0.4


def test_same_seed_same_numbers_other_seed_different() -> None:
    def run(seed: int) -> SimResult:
        cp = ControllerParams()
        sp = SimParams(
            duration=5.0, controller=cp, noise=NoiseParams(kind="fast", sigma=0.02, seed=seed)
        )
        return simulate(sp)

    a, b, c = run(7), run(7), run(8)
    for name in ("x", "y", "p3_hat", "v", "omega", "x_meas"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.x_meas, c.x_meas)


@pytest.mark.slow
def test_motion_prefilter_adds_no_lag_cv_lags() -> None:
    none = summary(_sim(prefilter="none"))
    motion = summary(_sim(prefilter="motion"))
    cv = summary(_sim(prefilter="cv"))
    assert motion["rms_ss"] < 0.005 and none["rms_ss"] < 0.005
    assert cv["rms_ss"] > 10 * motion["rms_ss"]  # constant-velocity model lags on the circle


def test_motion_prefilter_reduces_true_error_under_fast_noise() -> None:
    none = summary(_sim(noise="fast", prefilter="none"))
    motion = summary(_sim(noise="fast", prefilter="motion"))
    assert motion["rms_ss"] < 0.5 * none["rms_ss"]


def test_twist_from_wheels_tracks_and_matches_command_in_steady_state() -> None:
    from hilbridge.core.kinematics import body_twist_from_wheels

    res = _sim(duration=15.0, twist_from_wheels=True)
    assert summary(res)["rms_ss"] < 0.005
    g = res.params.controller.geometry
    for k in range(1000, len(res.t), 97):  # t >= 10 s: no steering-rate limiting
        v, omega = body_twist_from_wheels(res.wheel_speed[k], res.wheel_angle[k], g)
        assert v == pytest.approx(res.v[k], abs=1e-9)
        assert omega == pytest.approx(res.omega[k], abs=1e-9)


@pytest.mark.parametrize("kind", ["circle", "figure_eight", "straight_turn"])
def test_other_trajectories_tracked(kind: str) -> None:
    cp = ControllerParams(trajectory=TrajectorySpec(kind=kind, radius=2.0, speed=1.0))
    sp = SimParams(duration=25.0, x0=0.5, y0=0.5, controller=cp)
    m = summary(simulate(sp))
    assert m["rms_ss"] < 0.05


def test_rate_is_configurable() -> None:
    cp = replace(ControllerParams(), rate_hz=50.0)
    res = simulate(SimParams(duration=12.0, controller=cp))
    assert res.t[1] == pytest.approx(0.02)
    assert summary(res)["rms_ss"] < 0.02
