"""Robust observer (14)-(15): decay rate, the paper-literal erratum, discretisation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilbridge.core.metrics import summary
from hilbridge.core.observer import RobustObserver, arc_displacement
from hilbridge.core.params import ControllerParams, ObserverParams, PrefilterParams, SimParams
from hilbridge.core.plant import Unicycle, UnicycleState
from hilbridge.core.simulate import simulate


def _open_loop(
    params: ObserverParams, zeta: float, omega: float, beta0: float, n: int, dt: float
) -> np.ndarray:
    """Exact positions of a unicycle under constant (zeta, omega); estimation error norms."""
    obs = RobustObserver(params)
    plant = Unicycle()
    s = UnicycleState(1.0, -2.0, beta0)
    obs.reset(0.0, s.x, s.y)
    errs = [math.hypot(math.sin(s.beta) - obs.p3, math.cos(s.beta) - obs.p4)]
    for _ in range(n):
        obs.predict(zeta, omega, dt)
        s = plant.step(s, zeta, omega, dt, 4)
        obs.correct(s.x, s.y)
        errs.append(math.hypot(math.sin(s.beta) - obs.p3, math.cos(s.beta) - obs.p4))
    return np.array(errs)


@pytest.mark.parametrize(
    ("zeta", "omega", "beta0"), [(2.0, 0.5, 2.0), (1.0, -1.0, -2.5), (3.0, 0.0, 1.0)]
)
def test_error_decays_at_least_as_fast_as_exp_minus_l_a_zeta_t(
    zeta: float, omega: float, beta0: float
) -> None:
    dt, n = 0.01, 1500
    errs = _open_loop(ObserverParams(), zeta, omega, beta0, n, dt)
    t = np.arange(n + 1) * dt
    bound = errs[0] * np.exp(-0.2 * zeta * t)
    assert errs[0] > 0.5  # a real initial error (heading guess 0)
    assert np.all(errs <= bound * 1.001 + 1e-9)
    # sharper: |e| = |e0| exp(-zeta int_0^t l) (rotation keeps the norm; 1 - x <= exp(-x))
    int_l = 0.2 * t + (1.1 - 0.2) / 0.7 * (1.0 - np.exp(-0.7 * t))
    assert np.all(errs <= errs[0] * np.exp(-zeta * int_l) * 1.001 + 1e-9)
    assert errs[-1] < 0.5 * bound[-1]


def test_literal_form_diverges_corrected_converges_in_closed_loop() -> None:
    def run(form: str, disc: str) -> dict[str, float]:
        cp = ControllerParams(observer=ObserverParams(form=form, discretisation=disc))
        return summary(simulate(SimParams(duration=20.0, controller=cp)))

    literal = run("literal", "euler")
    corrected = run("corrected", "euler")  # same discretisation: only the form differs
    assert literal["est_rms_ss"] > 1.0  # estimate far off the unit circle
    assert literal["rms_ss"] > 1.0
    assert corrected["est_rms_ss"] < 0.05
    assert corrected["rms_ss"] < 0.05


def test_exact_discretisation_beats_forward_euler() -> None:
    def run(disc: str) -> dict[str, float]:
        cp = ControllerParams(
            observer=ObserverParams(discretisation=disc), prefilter=PrefilterParams(model="none")
        )
        return summary(simulate(SimParams(controller=cp)))

    exact, euler = run("exact"), run("euler")
    assert exact["rms_ss"] < 0.002
    assert euler["rms_ss"] > 5 * exact["rms_ss"]  # ~15 mm vs < 1 mm (docs/reproduction.md)
    assert euler["est_rms_ss"] > 0.005 > exact["est_rms_ss"]
    # the documented figures (docs/reproduction.md, "Observer: errata and discretisation",
    # prefilter none), to their printed precision: Euler 14.7 mm / 0.0135, exact 0.8 mm /
    # 0.0006. (A wrong sign of Euler's l' term gives 20.1 mm; exact has no l' term.)
    assert euler["rms_ss"] == pytest.approx(0.0147, abs=0.05e-3)
    assert euler["est_rms_ss"] == pytest.approx(0.0135, abs=0.05e-3)
    assert exact["rms_ss"] == pytest.approx(0.0008, abs=0.05e-3)
    assert exact["est_rms_ss"] == pytest.approx(0.0006, abs=0.05e-3)


def test_arc_displacement_matches_rk4_plant() -> None:
    plant = Unicycle()
    for omega in (0.0, 1e-7, 0.8, -3.0):
        b = 0.7
        dx, dy, p3, p4 = arc_displacement(math.sin(b), math.cos(b), 2.0, omega, 0.05)
        s = plant.step(UnicycleState(0.0, 0.0, b), 2.0, omega, 0.05, 50)
        assert math.isclose(dx, s.x, abs_tol=1e-9)
        assert math.isclose(dy, s.y, abs_tol=1e-9)
        assert math.isclose(p3, math.sin(s.beta), abs_tol=1e-12)
        assert math.isclose(p4, math.cos(s.beta), abs_tol=1e-12)


def test_gain_schedule_eq15() -> None:
    obs = RobustObserver(ObserverParams())
    assert math.isclose(obs.gain(0.0), 1.1)
    assert math.isclose(obs.gain(100.0), 0.2)
    assert math.isclose(obs.gain(1.0), 0.9 * math.exp(-0.7) + 0.2)
    h = 1e-6
    assert math.isclose(
        obs.gain_dot(1.0), (obs.gain(1.0 + h) - obs.gain(1.0 - h)) / (2 * h), rel_tol=1e-6
    )


def test_closed_loop_estimation_error_within_exp_bound() -> None:
    # noise-free, no prefilter: the error obeys (21) whatever the controller does, so
    # |e(t)| <= |e(0)| exp(-l_a int_0^t zeta) with zeta the speed actually applied
    cp = ControllerParams(prefilter=PrefilterParams(model="none"))
    res = simulate(SimParams(duration=15.0, controller=cp))
    e = np.hypot(res.est_p3, res.est_p4)
    dt = res.t[1] - res.t[0]
    int_zeta = np.concatenate([[0.0], np.cumsum(res.v[:-1]) * dt])
    bound = e[0] * np.exp(-0.2 * int_zeta)
    assert e[0] > 0.5
    assert np.all(e <= bound * 1.001 + 1e-9)
