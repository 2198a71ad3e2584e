"""Parameter dataclasses: defaults valid, bad values raise ParameterError naming the field."""

from __future__ import annotations

import math

import pytest

from hilbridge.core.params import (
    ControllerParams,
    Geometry,
    Limits,
    NoiseParams,
    ObserverParams,
    ParameterError,
    PidParams,
    PrefilterParams,
    SimParams,
    SmcParams,
    TrajectorySpec,
)


def test_defaults_follow_the_paper() -> None:
    p = ControllerParams()
    assert (p.observer.l_o, p.observer.l_a, p.observer.l_n) == (1.1, 0.2, 0.7)
    assert (p.smc.k1, p.smc.k2, p.smc.k3, p.smc.k4) == (3.0, 3.0, 2.5, 2.5)
    assert p.smc.zeta0 == math.sqrt(10.0)
    assert (p.geometry.l1, p.geometry.l2) == (0.7, 0.4)
    assert p.geometry.wheel_positions == ((0.35, 0.2), (0.35, -0.2), (-0.35, 0.2), (-0.35, -0.2))
    assert p.prefilter.model == "motion" and p.observer.form == "corrected"


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: ObserverParams(l_o=0.1), "observer.l_o"),
        (lambda: ObserverParams(l_o=0.2), "observer.l_o"),
        (lambda: ObserverParams(l_a=-1.0), "observer.l_a"),
        (lambda: ObserverParams(l_n=0.0), "observer.l_n"),
        (lambda: ObserverParams(form="paper"), "observer.form"),
        (lambda: ObserverParams(discretisation="rk4"), "observer.discretisation"),
        (lambda: ObserverParams(p4_0=2.0), "observer.p4_0"),
        (lambda: SmcParams(k1=-3.0), "smc.k1"),
        (lambda: SmcParams(k4=0.0), "smc.k4"),
        (lambda: SmcParams(d1=-0.1), "smc.d1"),
        (lambda: SmcParams(zeta_min=0.0), "smc.zeta_min"),
        (lambda: SmcParams(k3=math.nan), "smc.k3"),
        (lambda: PidParams(kp=-1.0), "pid.kp"),
        (lambda: PrefilterParams(model="ekf"), "prefilter.model"),
        (lambda: PrefilterParams(r=0.0), "prefilter.r"),
        (lambda: Limits(steer_angle_max=2.0), "limits.steer_angle_max"),
        (lambda: Limits(wheel_speed_max=-1.0), "limits.wheel_speed_max"),
        (lambda: Geometry(l1=0.0), "geometry.l1"),
        (lambda: TrajectorySpec(kind="spiral"), "trajectory.kind"),
        (lambda: TrajectorySpec(radius=math.inf), "trajectory.radius"),
        (lambda: ControllerParams(rate_hz=0.0), "controller.rate_hz"),
        (lambda: ControllerParams(controller="lqr"), "controller.controller"),
        (lambda: ControllerParams(smc=SmcParams(zeta0=9.0)), "smc.zeta0"),
        (lambda: NoiseParams(kind="pink"), "noise.kind"),
        (lambda: NoiseParams(sigma=-0.1), "noise.sigma"),
        (lambda: NoiseParams(seed=-1), "noise.seed"),
        (lambda: SimParams(duration=0.0), "sim.duration"),
        (lambda: SimParams(substeps=0), "sim.substeps"),
        (lambda: SmcParams(k1="3"), "smc.k1"),  # type: ignore[arg-type]
    ],
)
def test_bad_value_names_the_field(build: object, field: str) -> None:
    with pytest.raises(ParameterError) as info:
        build()  # type: ignore[operator]
    assert info.value.field == field
    assert str(info.value).startswith(field + ": ")
    assert isinstance(info.value, ValueError)


def test_l_o_message_matches_design_example() -> None:
    with pytest.raises(ParameterError, match=r"^observer\.l_o: must be > l_a \(0\.2\), got 0\.1$"):
        ObserverParams(l_o=0.1)


def test_params_are_frozen() -> None:
    p = ObserverParams()
    with pytest.raises(AttributeError):
        p.l_o = 2.0  # type: ignore[misc]


HUGE = 10**400  # an int beyond the float range: float() and math.isfinite raise OverflowError


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: SmcParams(k1=HUGE), "smc.k1"),
        (lambda: SimParams(x0=HUGE), "sim.x0"),
        (lambda: _drive(watchdog_periods=HUGE), "drive.watchdog_periods"),
        (lambda: _robot(x0=HUGE), "robot.x0"),
        (lambda: _robot(substeps=True), "robot.substeps"),
        (lambda: _safety(max_speed=HUGE), "safety.max_speed"),
        (lambda: _safety(stale_periods=HUGE), "safety.stale_periods"),
        (lambda: _safety(fault_burst=2**64), "safety.fault_burst"),
        (lambda: _backoff(maximum=HUGE), "backoff.maximum"),
        (lambda: _backoff(initial=True), "backoff.initial"),
    ],
)
def test_huge_or_bool_values_are_parameter_errors(build: object, field: str) -> None:
    """Not an OverflowError (and, for the counts, not a crash of the monitor later)."""
    with pytest.raises(ParameterError) as info:
        build()  # type: ignore[operator]
    assert info.value.field == field


def _drive(**kw: object) -> object:
    from hilbridge.core.drive import DriveParams

    return DriveParams(**kw)  # type: ignore[arg-type]


def _robot(**kw: object) -> object:
    from hilbridge.core.drive import RobotParams

    return RobotParams(**kw)  # type: ignore[arg-type]


def _safety(**kw: object) -> object:
    from hilbridge.core.safety import SafetyParams

    return SafetyParams(**kw)  # type: ignore[arg-type]


def _backoff(**kw: object) -> object:
    from hilbridge.core.safety import Backoff

    return Backoff(**kw)  # type: ignore[arg-type]
