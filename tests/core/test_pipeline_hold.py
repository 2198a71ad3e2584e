"""``trajectory.on_stop``: the reference held while the robot is stopped, or catching up."""

from __future__ import annotations

import math

import pytest

from hilbridge.core.observer import arc_displacement
from hilbridge.core.params import ControllerParams, Limits, ParameterError, TrajectorySpec
from hilbridge.core.pipeline import START_TAUS, ControllerCore, TickOutput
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


def _stopped(c: ControllerCore, gap: int = 60, noise: float = 0.0) -> tuple[TickOutput, int]:
    """Track on the path for 3 s, then stop for ``gap`` periods in one interval (as a node's
    SAFE_STOP through a sensor outage: a stop tick, then one when the sensor is back)."""
    for k in range(300):
        x, y = on_path(k * DT)
        c.step(k * DT, x + noise * math.sin(10.0 * k * DT), y + noise * math.cos(10.0 * k * DT))
    c.stop(300 * DT)
    return c.stop((300 + gap) * DT), 300 + gap


def test_the_first_tick_after_a_long_stop_keeps_the_heading_where_the_model_stands() -> None:
    """Measured where the braking model stands: nothing to correct. (The observer kept only
    the last braking sub-step as its prediction and read ~0.4 m of braking as a heading
    error: 0.07 rad, ~9 s to decay.)"""
    c = core("hold")
    out, k = _stopped(c)
    nxt = c.step((k + 1) * DT, out.x_f, out.y_f)
    assert (nxt.p3_hat, nxt.p4_hat) == pytest.approx((out.p3_hat, out.p4_hat), abs=1e-9)


def test_a_robot_that_braked_further_turned_further_on_its_arc() -> None:
    """Measured ``ds`` further along the heading than the braking model (the brake began
    later): the heading estimate turns by ``kappa ds``, ``kappa = omega / v`` of the arc the
    brake began on, and the estimate moves there (noise-free: the innovations before the
    stop were ~0, the braking model's timing takes the whole difference)."""
    c = core("hold")
    out = c.step(0.0, *on_path(0.0))
    for k in range(1, 700):  # a robot that moves exactly as the model predicts
        dx, dy, _, _ = arc_displacement(out.p3_hat, out.p4_hat, out.v, out.omega, DT)
        out = c.step(k * DT, out.x_f + dx, out.y_f + dy)
    kappa = out.omega / out.v
    c.stop(700 * DT)
    out = c.stop(760 * DT)
    ds = 0.02
    z = (out.x_f + ds * out.p4_hat, out.y_f + ds * out.p3_hat)
    nxt = c.step(761 * DT, *z)
    turned = math.atan2(nxt.p3_hat, nxt.p4_hat) - math.atan2(out.p3_hat, out.p4_hat)
    assert abs(kappa * ds) > 0.002
    assert turned == pytest.approx(kappa * ds, rel=1e-3)
    assert (nxt.x_f, nxt.y_f) == pytest.approx(z, abs=1e-5)  # of the 20 mm


def _leads(c: ControllerCore, noise: float = 0.0) -> list[float]:
    """Commanded speed minus the model's (zeta) over 4 s after a stop, the robot on the
    reference."""
    out, k = _stopped(c, noise=noise)
    tau = out.t_ref
    leads = []
    for j in range(1, 400):
        x, y = on_path(tau)
        o = c.step((k + j) * DT, x, y)
        tau = o.t_ref
        leads.append(o.v - c.zeta)
    return leads


def test_the_start_phase_leads_the_drives_lag_then_ends() -> None:
    """Starting after a stop the command leads by ``drive_tau * f`` (f ~ 2 m/s^2 on the
    ramp); START_TAUS drive_tau after the ramp the steady-state model holds again."""
    leads = _leads(core("hold"))
    tau_d = ControllerParams().limits.drive_tau
    assert max(leads[10:90]) == pytest.approx(tau_d * 2.0, rel=0.5)
    assert min(leads[10:90]) > 0.0
    end = 100 + round(START_TAUS * tau_d / DT) + 5  # the 1 s ramp, then START_TAUS tau_d
    assert set(leads[end:]) == {0.0}
    lagless = ControllerCore(ControllerParams(limits=Limits(drive_tau=0.0)))
    assert set(_leads(lagless)) == {0.0}


def test_under_heavy_noise_or_with_catch_up_there_is_no_start_phase() -> None:
    """With the paper's fast noise (0.3 m) the measurement does not resolve the start."""
    assert set(_leads(core("hold"), noise=0.3)) == {0.0}
    assert set(_leads(core("catch_up"))) == {0.0}
