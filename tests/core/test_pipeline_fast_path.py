"""The tick's fast path equals the generic one: plain records and kinematics.wheel_setpoints_at.

``ControllerCore._control`` builds its records without the dataclass ``__init__`` and
inlines the wheel kinematics (it buys about 3 % of the tick in ``hilbridge bench``). The
generic version below is the readable statement of what it must compute; every output of
closed-loop runs must be identical, bit for bit.
"""

from __future__ import annotations

import math

import pytest

from hilbridge.core import pipeline
from hilbridge.core.controllers import dfl_inverse
from hilbridge.core.kinematics import wheel_setpoints_at
from hilbridge.core.params import ControllerParams, NoiseParams, SimParams
from hilbridge.core.pipeline import ControllerCore, TickOutput, WheelSetpoint
from hilbridge.core.simulate import simulate
from hilbridge.core.trajectory import RefPoint


def generic_control(self: ControllerCore, t: float, dt: float) -> TickOutput:
    """What ``_control`` computes, with plain records and the kinematics library."""
    lim = self._lim
    t_ref = self._t_ref
    ref = self._traj.ref(t_ref)
    sigma, ds = self._sigma, self._dsigma
    if sigma < 1.0:  # resuming after a stop (trajectory.on_stop = "hold"): r(tau(t))
        ref = RefPoint(
            ref.x,
            ref.y,
            sigma * ref.dx,
            sigma * ref.dy,
            sigma * sigma * ref.ddx + ds * ref.dx,
            sigma * sigma * ref.ddy + ds * ref.dy,
        )
    x_f, y_f = self._pf.x, self._pf.y
    p3, p4 = self._obs.p3, self._obs.p4
    zeta = self._zeta
    xi1, xi2 = self._law.xi(dt, x_f, y_f, p3, p4, zeta, ref)
    f, omega, sat = dfl_inverse(xi1, xi2, p3, p4, zeta, lim)
    v = zeta
    sat = sat or zeta >= self._zeta_max
    # starting after a stop ("hold"): the command leads the drives' speed lag by tau_d f
    lead = self._tau_d * f if self._starting else 0.0
    v = zeta + lead
    prev = self._angles
    setpoints = wheel_setpoints_at(v, omega, self._positions, prev)
    speeds = [s for s, _ in setpoints]
    angles = [a for _, a in setpoints]
    speed_max = self._speed_max
    s_max = max(abs(s) for s in speeds)
    if s_max > speed_max:
        k = speed_max / s_max
        v, omega = v * k, omega * k
        speeds = [s * k for s in speeds]
        lead *= k
        self._zeta = max(v - lead, self._zeta_min)
        sat = True
    elapsed = self._dt0 if self._t_out is None else max(t - self._t_out, 0.0)
    self._t_out = t
    step_max = self._rate_max * elapsed
    wheels = []
    for i in range(4):
        s, a = speeds[i], angles[i]
        if abs(a) > self._angle_max:
            a, sat = math.copysign(self._angle_max, a), True
        if abs(a - prev[i]) > step_max:
            a, sat = prev[i] + math.copysign(step_max, a - prev[i]), True
        s = min(max(s if math.isfinite(s) else 0.0, -speed_max), speed_max)
        if not math.isfinite(a):
            a = prev[i]
        wheels.append(WheelSetpoint(s, a))
        speeds[i], angles[i] = s, a
    self._angles = (angles[0], angles[1], angles[2], angles[3])
    self._speeds = (speeds[0], speeds[1], speeds[2], speeds[3])
    self._f = f
    self._v_held, self._omega_held = v - lead, omega  # the model's speed: zeta, not the lead
    fin = pipeline._fin
    return TickOutput(
        t=t,
        v=v,
        omega=omega,
        wheels=(wheels[0], wheels[1], wheels[2], wheels[3]),
        x_f=fin(x_f),
        y_f=fin(y_f),
        p3_hat=fin(p3),
        p4_hat=fin(p4),
        e_x=fin(x_f - ref.x),
        e_y=fin(y_f - ref.y),
        saturated=sat,
        t_ref=t_ref,
    )


def _ticks(sp: SimParams, *, generic: bool) -> list[str]:
    """The repr of every measured tick of a closed-loop run, on the fast or the generic path."""
    outs: list[str] = []
    step = ControllerCore.step

    def recording(self: ControllerCore, t: float, x: float, y: float) -> TickOutput:
        out = step(self, t, x, y)
        outs.append(repr(out))
        return out

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ControllerCore, "step", recording)
        if generic:
            mp.setattr(ControllerCore, "_control", generic_control)
        simulate(sp)
    return outs


@pytest.mark.parametrize(
    ("controller", "noise", "rate"),
    [("smc", "fast", 100.0), ("dfl", "slow", 100.0), ("pid", "none", 50.0), ("smc", "none", 20.0)],
)
def test_fast_path_equals_the_generic_path(controller: str, noise: str, rate: float) -> None:
    sp = SimParams(
        duration=50.0,
        controller=ControllerParams(controller=controller, rate_hz=rate),
        noise=NoiseParams(kind=noise),
    )
    fast, generic = _ticks(sp, generic=False), _ticks(sp, generic=True)
    assert len(fast) == len(generic) > 900
    assert fast == generic


def test_the_generic_path_is_really_swapped_in(monkeypatch: pytest.MonkeyPatch) -> None:
    """A broken generic path is seen (so the comparison above compares two paths)."""

    def broken(self: ControllerCore, t: float, dt: float) -> TickOutput:
        out = generic_control(self, t, dt)
        return TickOutput(**{**vars(out), "v": out.v + 1e-9})

    sp = SimParams(duration=2.0)
    monkeypatch.setattr(ControllerCore, "_control", broken)
    outs: list[str] = []
    core = ControllerCore(sp.controller)
    core.step(0.0, 3.0, 1.0)
    outs.append(repr(core.step(0.01, 3.01, 1.0)))
    monkeypatch.undo()
    ref = ControllerCore(sp.controller)
    ref.step(0.0, 3.0, 1.0)
    assert outs != [repr(ref.step(0.01, 3.01, 1.0))]


def _stop_and_resume(generic: bool) -> tuple[list[str], int]:
    """Track on the path, stop 0.5 s ("hold"), resume with the robot on the reference: the
    repr of every tick, and how many commanded a speed other than zeta (the start phase)."""
    outs: list[str] = []
    leads = 0
    with pytest.MonkeyPatch.context() as mp:
        if generic:
            mp.setattr(ControllerCore, "_control", generic_control)
        c = ControllerCore(ControllerParams())
        for k in range(300):
            r = c._traj.ref(k * 0.01)
            outs.append(repr(c.step(k * 0.01, r.x, r.y)))
        outs.append(repr(c.stop(3.0)))
        out = c.stop(3.5)
        tau = out.t_ref
        for k in range(351, 700):
            r = c._traj.ref(tau)
            out = c.step(k * 0.01, r.x, r.y)
            tau = out.t_ref
            leads += out.v != c.zeta
            outs.append(repr(out))
    return outs, leads


def test_fast_path_equals_the_generic_path_through_a_stop() -> None:
    (fast, leads), (generic, _) = _stop_and_resume(False), _stop_and_resume(True)
    assert leads > 50  # the start phase (its speed lead) ran
    assert fast == generic
