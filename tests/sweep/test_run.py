"""One sweep row: metrics, every parameter as a column, sim and lockstep HIL on one plant."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hilbridge.config import Config, apply_overrides
from hilbridge.sweep import run as sweep_run
from hilbridge.sweep.run import METRICS, Task, error_metrics, param_columns, run_row


def task(mode: str = "sim", duration: float = 12.0, **overrides: object) -> Task:
    cfg = apply_overrides(Config(), **overrides) if overrides else Config()
    return Task("t" + mode, 0, mode, duration, 10.0, 0.05, cfg)


def test_error_metrics_convergence_and_windows() -> None:
    t = np.arange(0, 20, 1.0)
    e = np.zeros((20, 2))
    e[:, 0] = np.where(t < 5, 1.0, 0.01)
    e[12, 0] = 0.2  # one excursion after the window start
    m = error_metrics(t, e, e, None, [True, False, False, False], 10.0, 0.05)
    assert m["t_converge"] == 13.0  # stays in the band from the sample after the excursion
    assert m["max_ss"] == pytest.approx(0.2)
    assert m["rms_ss"] == pytest.approx(math.sqrt((9 * 0.01**2 + 0.2**2) / 10))
    assert m["saturated_ticks"] == 1 and m["saturated_fraction"] == 0.25 and m["ticks"] == 4
    assert math.isnan(m["est_rms_ss"])
    never = error_metrics(t, np.ones((20, 2)), e, None, [], 10.0, 0.05)
    assert math.isnan(never["t_converge"])
    diverged = e.copy()
    diverged[-1, 0] = math.nan
    assert math.isnan(error_metrics(t, diverged, e, None, [], 10.0, 0.05)["t_converge"])


def test_param_columns_are_every_parameter_flat() -> None:
    cols = param_columns(Config())
    assert cols["controller.observer.l_o"] == 1.1
    assert cols["model_error.steer_offset"] == "[0.0, 0.0, 0.0, 0.0]"
    assert "drive.tau_speed" in cols and "noise.seed" in cols
    assert not any(k.startswith(("bus.", "timing.")) for k in cols)


def test_sim_row_has_every_metric_and_is_deterministic() -> None:
    a = run_row(task(**{"noise.sigma": 0.01}))
    assert a["error"] == ""
    for name in METRICS:
        assert name in a
    assert 0 < a["rms_ss"] < a["max_ss"] < 0.05
    assert 0 < a["t_converge"] < 10 and a["ticks"] == 1201
    assert a == run_row(task(**{"noise.sigma": 0.01}))


def test_a_run_that_raises_is_a_row_with_the_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(*args: object, **kwargs: object) -> None:
        raise FloatingPointError("diverged")

    monkeypatch.setattr(sweep_run, "_run_sim", boom)
    r = run_row(task())
    assert r["error"].startswith("FloatingPointError: diverged")
    assert math.isnan(r["rms_ss"]) and r["ticks"] == -1


@pytest.mark.slow
@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"model_error.latency": 0.02, "model_error.wheel_radius_error": [0.01, -0.01, 0.0, 0.0]},
        {"model_error.sensor_rate_error": 0.02, "model_error.steer_offset": [0.02, 0, 0, -0.02]},
    ],
)
def test_sim_and_lockstep_hil_agree_on_the_same_plant(overrides: dict[str, object]) -> None:
    # the same plant class and event order; the HIL adds the DBC's quantisation and the
    # controller node's safety logic, so the figures agree closely, not bit for bit
    sim = run_row(task("sim", **overrides))
    hil = run_row(task("hil", **overrides))
    assert sim["error"] == hil["error"] == ""
    assert hil["safe_stops"] == 0 and hil["lockstep_timeouts"] == 0
    assert hil["rms_ss"] == pytest.approx(sim["rms_ss"], rel=0.25, abs=1e-3)
    assert hil["ticks"] == sim["ticks"]
    assert hil["est_rms_ss"] == pytest.approx(sim["est_rms_ss"], rel=0.5, abs=2e-3)


def test_a_hil_row_with_lockstep_timeouts_is_flagged(monkeypatch: pytest.MonkeyPatch) -> None:
    def starved(task: Task) -> dict[str, object]:
        return {"rms_ss": 0.002, "lockstep_timeouts": 3, "stale_stops": 1, "ticks": 10}

    monkeypatch.setattr(sweep_run, "_run_hil", starved)
    r = run_row(task("hil"))
    assert r["error"].startswith("LockstepTimeout: 4 lockstep waits timed out")
    assert r["rms_ss"] == 0.002 and r["lockstep_timeouts"] == 3  # the figures are kept
