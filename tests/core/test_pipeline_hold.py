"""``trajectory.on_stop``: the reference held while the robot is stopped, or catching up."""

from __future__ import annotations

import math

import pytest

from hilbridge.core.params import ControllerParams, ParameterError, TrajectorySpec
from hilbridge.core.pipeline import ControllerCore
from hilbridge.core.trajectory import PaperCircle, nearest_time

DT = 0.01


def core(on_stop: str) -> ControllerCore:
    return ControllerCore(ControllerParams(trajectory=TrajectorySpec(on_stop=on_stop)))


def on_path(t: float) -> tuple[float, float]:
    r = PaperCircle().ref(t)
    return r.x, r.y


def test_on_stop_is_validated() -> None:
    assert TrajectorySpec().on_stop == "hold"
    with pytest.raises(ParameterError, match="trajectory.on_stop"):
        TrajectorySpec(on_stop="wait")
    with pytest.raises(ParameterError, match="trajectory.resume_accel"):
        TrajectorySpec(resume_accel=0.0)


def test_without_stops_hold_is_catch_up_bit_for_bit() -> None:
    a, b = core("hold"), core("catch_up")
    for k in range(600):
        x, y = on_path(k * DT)
        oa = a.step(k * DT, x + 0.01 * math.sin(k), y)
        ob = b.step(k * DT, x + 0.01 * math.sin(k), y)
        assert oa == ob
        assert oa.t_ref == oa.t
    assert a.coast(600 * DT) == b.coast(600 * DT)


def _track(c: ControllerCore, n: int) -> int:
    for k in range(n):
        c.step(k * DT, *on_path(k * DT))
    return n


def test_catch_up_reference_runs_on_during_a_stop() -> None:
    c = core("catch_up")
    k = _track(c, 300)
    outs = [c.stop((k + j) * DT) for j in range(50)]
    assert [o.t_ref for o in outs] == [o.t for o in outs]
    out = c.step((k + 50) * DT, *on_path((k - 1) * DT))  # the robot stood where it stopped
    assert out.t_ref == out.t


def test_hold_reference_follows_the_braking_robot_then_stands_still() -> None:
    """SAFE_STOP for 0.5 s: tau follows the modelled braking, then stands; zero speed out."""
    c = core("hold")
    k = _track(c, 300)
    t_stop = (k - 1) * DT
    outs = [c.stop((k + j) * DT) for j in range(80)]
    taus = [o.t_ref for o in outs]
    assert all(w.speed == 0.0 for o in outs for w in o.wheels)
    assert taus == sorted(taus)  # never backwards
    # each wheel brakes at limits.brake_decel (5 m/s^2) from its speed (about 2 m/s, the
    # outer ones faster): about 0.4-0.5 m, 0.2-0.25 s of path time, after the period that
    # ended at the first stop tick
    assert 0.2 <= taus[-1] - t_stop <= 0.3
    # standing (the outer wheels are still by 0.5 s): the reference's time stands still
    # while the sensor's runs on
    standing = [o for o in outs if o.t >= t_stop + 0.55]
    assert len(standing) > 20 and len({o.t_ref for o in standing}) == 1
    assert outs[-1].t - outs[-1].t_ref > 0.5
    assert c.zeta == c.params.smc.zeta_min  # the model's robot stands


def test_hold_resumes_from_where_the_robot_is_at_its_speed() -> None:
    c = core("hold")
    k = _track(c, 300)
    t_stop = (k - 1) * DT
    for j in range(50):
        c.stop((k + j) * DT)
    # the robot stands at the path point 0.15 s of path time after where the stop began
    tau_star = t_stop + 0.15
    out = c.step((k + 50) * DT, *on_path(tau_star))
    assert out.t_ref == pytest.approx(tau_star, abs=1e-6)
    # from rest: the reference's time rate ramps up at resume_accel (path speed 2 m/s)
    rate = []
    prev = out.t_ref
    for j in range(1, 150):
        t = (k + 50 + j) * DT
        o = c.step(t, *on_path(prev))
        rate.append((o.t_ref - prev) / DT)
        prev = o.t_ref
    accel = c.params.trajectory.resume_accel
    assert rate[0] == pytest.approx(0.5 * accel / 2.0 * DT, abs=1e-6)  # sigma(0) = 0
    assert all(b >= a - 1e-9 for a, b in zip(rate, rate[1:], strict=False))
    assert rate[-1] == pytest.approx(1.0)
    ramp_ticks = next(i for i, r in enumerate(rate) if r == pytest.approx(1.0))
    assert ramp_ticks == pytest.approx(2.0 / accel / DT, abs=2)


def test_a_short_stop_resumes_near_full_speed() -> None:
    """One zero-speed tick (DEGRADED): the robot hardly slowed; the reference barely pauses."""
    c = core("hold")
    k = _track(c, 300)
    c.stop(k * DT)
    out = c.step((k + 1) * DT, *on_path((k + 1) * DT - 0.0005))
    nxt = c.step((k + 2) * DT, *on_path((k + 2) * DT))
    assert (nxt.t_ref - out.t_ref) / DT > 0.9


def test_nearest_time() -> None:
    traj = PaperCircle()
    x, y = on_path(3.2)
    assert nearest_time(traj, x, y, 3.0, 4.0, DT) == pytest.approx(3.2, abs=1e-7)
    assert nearest_time(traj, x, y, 3.3, 4.0, DT) == pytest.approx(3.3, abs=1e-6)  # behind
    assert nearest_time(traj, x, y, 3.0, 3.0, DT) == 3.0
    # the first local minimum, not one a lap later
    assert nearest_time(traj, x, y, 3.0, 3.0 + 2 * math.pi + 0.5, DT) == pytest.approx(
        3.2, abs=1e-6
    )
