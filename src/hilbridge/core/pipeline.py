"""One controller tick: prefilter -> observer -> control law -> wheel kinematics.

:class:`ControllerCore` is the single object the offline simulator, the CAN controller node
and the offline re-run call, so all three compute bit-identical commands from the same
sequence of ``(t, x_meas, y_meas)``.

Per tick at sensor time ``t_k`` (``dt = t_k - t_{k-1}``):

1. the observer propagates over the interval with the command that was held over it
   (``v = zeta_{k-1}``, ``omega_{k-1}``), giving the model displacement ``d``;
2. the prefilter predicts (motion model: ``B u = d``) and updates with the measurement;
3. the observer corrects with the prefiltered position (corrected (14), exact rotation);
4. the compensator (6) advances, ``zeta_k = zeta_{k-1} + f_{k-1} dt``, floored at
   ``zeta_min`` (Assumption 2);
5. the law gives ``xi + xi_r`` at the reference ``r(tau_k)``; ``U = Theta_hat^-1(...)`` (30);
6. ``(v, omega) = (zeta_k, omega_k)`` -> wheel setpoints (exact rigid body), with the body
   twist scaled down to respect the wheel speed limit and the steering angles rate limited.

The reference's time ``tau`` advances with the sensor's time ``t`` over every interval the
robot is commanded to move. With ``trajectory.on_stop = "hold"`` (default), after a
:meth:`ControllerCore.stop` tick the model brakes the robot as the drive units do: each
wheel ramps from its last commanded speed to zero at ``limits.brake_decel``, steering held
(the observer and prefilter propagate the resulting rigid-body motion, ``zeta`` follows the
speed, floored at ``zeta_min``), and ``tau`` follows the robot along the path (path time =
distance / path speed), standing still once it stands. The first measured tick after
stops re-anchors ``tau`` on the path point nearest to the robot (within
``RESUME_SEARCH_S`` of path time from where the stop began), the
observer's gain schedule (15) restarts (a robot that stood still told nothing about its
heading), and the reference resumes at the robot's speed: ``tau' = sigma`` ramps up to 1 at
``trajectory.resume_accel`` (path acceleration), its derivatives time-scaled (``r' sigma``,
``r'' sigma^2 + r' sigma'``). The robot continues from where it stopped instead of racing to
catch up. ``"catch_up"``: ``tau = t`` always, and a stop is a standstill of the model.

Starting again after a stop (``"hold"``)
    The steady-state model (the robot moves at the held twist ``(zeta, omega)``) is wrong
    while the drives start from rest, and the observer (14) turns every model error into a
    heading error that decays only as ``exp(-l zeta t)`` (23), with ``l -> l_a`` slowly: a
    0.07 rad heading error at the restart left a 20 mm tracking error that took ~9 s to go.
    The model errors that made it are removed where they arise:

    0. *Sub-steps.* A stop spanning several periods is integrated in sub-steps; the observer
       kept only the last one's displacement as its predicted position, so the first
       correction after the stop read the whole braking distance as a heading error
       (``l * 0.37 m``). Sub-steps of one interval now add up
       (:meth:`~.observer.RobustObserver.predict`).
    1. *When the brake began.* The model brakes from the first stop tick; the drives from
       when the command reached them. The first measurement after the stop, ``z``, is off
       the braking model's position ``x_pred``, mostly along the arc the held steering
       drove. Its part that the braking timing explains is weighed as a Kalman update of
       that timing: ``d = K (z - x_pred)``, ``K = s_b^2 / (s_b^2 + s_z^2)`` with
       ``s_b = |v_0| dt`` (a period's travel at the speed the brake began at) and
       ``s_z^2`` the running mean square of the prefilter's innovation per axis (time
       constant ``INNOVATION_WINDOW_S``: the measurement's spread as seen). ``d`` moves the
       prefilter's estimate and the observer's predicted position alike
       (:meth:`~.prefilter.Prefilter.shift`, :meth:`~.observer.RobustObserver.shift`), so
       the correction that follows does not read it as heading information; and since the
       robot drove ``ds = d . p_hat`` further on the arc of curvature
       ``kappa = omega_0 / v_0`` (the twist of the wheel speeds and angles the brake began
       with), its heading turned by ``kappa ds`` more: ``p_hat`` is rotated by it
       (``|ds| <= |v_0| (t - t_stop)``). Without noise ``K ~ 1``; under the paper's fast
       noise ``K ~ 0.01`` (the update is what it was).
    2. *The drives' response.* While starting, the model's twist over an interval is not the
       command but what the drive units make of it: each wheel's speed follows its last
       setpoint ``s_c`` through the speed loop's first-order lag
       ``s(t + dt) = s + clip((s_c - s)(1 - exp(-dt / tau_d)), +-a_d dt)``, its angle
       moves to the commanded one at ``<= w_d dt``, from the wheel state the braking model
       ends in (``limits.drive_tau``, ``drive_accel``, ``drive_steer_rate``). The twist of
       the interval is the least-squares rigid-body twist of the wheels' mean state
       (:func:`~.kinematics.body_twist_from_wheels`). Near standstill the law asks for fast
       turns the wheels cannot make at once (they must steer first); a model that assumed
       them rotated ``p_hat`` by 0.03 rad that the robot never turned.
    3. *The speed loop's lag under acceleration.* The law's model is ``x' = zeta p``: for a
       first-order lag the speed lags ``zeta`` by ``tau_d zeta' = tau_d f``, a bias of
       0.1 m/s on the 2 m/s^2 ramp that left the robot ~60-100 mm behind. The command leads
       by it (feed-forward), ``v_c = zeta + tau_d f``: then ``s' = (v_c - s) / tau_d = f``
       when ``s = zeta``, i.e. the drives' speed follows ``zeta``. The model keeps ``zeta``
       as its speed.

    Items 2 and 3 form the start phase. It is entered when the measurements resolve the
    start (``s_z <=`` a period's travel at path speed): under heavy noise the start is lost
    in it, and ``tau_d f`` would feed the noise of ``f`` forward (with the paper's fast
    noise the phase made the tracking after an outage worse). It ends ``START_TAUS tau_d``
    after ``sigma`` reached 1 (the lag's transient is then ``e^-10`` of its start); from
    there the steady-state model holds again. Runs without a stop enter neither it nor
    item 1 (bit for bit the same ticks as ``"catch_up"``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hilbridge.core.controllers import dfl_inverse, make_law
from hilbridge.core.kinematics import SPEED_EPS, body_twist_from_wheels
from hilbridge.core.observer import RobustObserver
from hilbridge.core.params import ControllerParams
from hilbridge.core.plant import compensator_step
from hilbridge.core.prefilter import Prefilter
from hilbridge.core.trajectory import RefPoint, make_trajectory, nearest_time

__all__ = ["WheelSetpoint", "TickOutput", "ControllerCore", "POSITION_MAX"]

#: A measured coordinate beyond this magnitude (m) is rejected as a lost measurement.
POSITION_MAX = 1.0e6
#: ``on_stop = "hold"``: on resuming, the path point nearest to the robot is searched within
#: this much path time after the reference time at which the stop began (s): a robot braking
#: from path speed stands within it.
RESUME_SEARCH_S = 2.0
#: ``on_stop = "hold"``: time constant (s) of the running mean square of the prefilter's
#: innovation, the measurement's spread the braking model's position is weighed against.
INNOVATION_WINDOW_S = 0.5
#: ``on_stop = "hold"``: the start phase after a stop lasts this many ``limits.drive_tau``
#: after the resume ramp reached the path speed.
START_TAUS = 10.0

_HALF_PI = 0.5 * math.pi
_HALF_PI_TOL = _HALF_PI + 1e-12  # as in kinematics.nearest_equivalent


@dataclass(frozen=True)
class WheelSetpoint:
    """Command for one drive unit: signed ``speed`` (m/s), steering ``angle`` (rad)."""

    speed: float
    angle: float


@dataclass(frozen=True)
class TickOutput:
    """Result of one controller tick (all finite, within :class:`~.params.Limits`).

    Attributes
    ----------
    t : float
        Controller time (s).
    v, omega : float
        Commanded body twist (m/s, rad/s).
    wheels : tuple of 4 WheelSetpoint
        FL, FR, RL, RR.
    x_f, y_f : float
        Prefiltered position (m).
    p3_hat, p4_hat : float
        Observer estimates of ``sin(beta)``, ``cos(beta)``.
    e_x, e_y : float
        Tracking error, prefiltered position minus reference (m).
    saturated : bool
        Any limit (or the singularity guard) acted this tick.
    t_ref : float
        Reference time of this tick (s): ``t`` unless the reference was held while stopped
        (``trajectory.on_stop = "hold"``).
    """

    t: float
    v: float
    omega: float
    wheels: tuple[WheelSetpoint, WheelSetpoint, WheelSetpoint, WheelSetpoint]
    x_f: float
    y_f: float
    p3_hat: float
    p4_hat: float
    e_x: float
    e_y: float
    saturated: bool
    t_ref: float


def _fin(v: float, fallback: float = 0.0) -> float:
    return v if math.isfinite(v) else fallback


# The tick's fast path (what `hilbridge bench` shows buys about 3 % of the tick: records
# filled without the frozen dataclass __init__, and kinematics.wheel_setpoints inlined in
# _control). tests/core/test_pipeline_fast_path.py checks that every output equals the
# generic path's (plain records, kinematics.wheel_setpoints_at) over closed-loop runs.
# A frozen dataclass's generated __init__ sets each field through object.__setattr__;
# filling the instance dict directly gives the same object (equal, hashable, same repr).
# Neither class has a __post_init__, so nothing is skipped.
_new = object.__new__


def _setpoint(speed: float, angle: float) -> WheelSetpoint:
    """``WheelSetpoint(speed, angle)`` (hot path)."""
    w = _new(WheelSetpoint)
    d = w.__dict__
    d["speed"] = speed
    d["angle"] = angle
    return w


def _tick_output(
    t: float,
    v: float,
    omega: float,
    wheels: tuple[WheelSetpoint, WheelSetpoint, WheelSetpoint, WheelSetpoint],
    x_f: float,
    y_f: float,
    p3_hat: float,
    p4_hat: float,
    e_x: float,
    e_y: float,
    saturated: bool,
    t_ref: float,
) -> TickOutput:
    """``TickOutput(...)`` with the fields in declaration order (hot path)."""
    o = _new(TickOutput)
    d = o.__dict__
    d["t"] = t
    d["v"] = v
    d["omega"] = omega
    d["wheels"] = wheels
    d["x_f"] = x_f
    d["y_f"] = y_f
    d["p3_hat"] = p3_hat
    d["p4_hat"] = p4_hat
    d["e_x"] = e_x
    d["e_y"] = e_y
    d["saturated"] = saturated
    d["t_ref"] = t_ref
    return o


class ControllerCore:
    """The controller tick shared by sim, controller node and re-run (see module doc).

    Parameters
    ----------
    params : ControllerParams
        All parameters; validated at their construction.

    Attributes
    ----------
    ticks, coasts, stops, rejected_inputs : int
        Counters: measured ticks, ticks without a measurement, stop ticks, and measurements
        refused (non-finite or beyond ``POSITION_MAX``; they are coasted).
    """

    def __init__(self, params: ControllerParams) -> None:
        self.params = params
        self._dt0 = 1.0 / params.rate_hz
        self._traj = make_trajectory(params.trajectory)
        self._law = make_law(params)
        # the parameters the tick reads, looked up once (frozen: they cannot change)
        lim = params.limits
        self._lim = lim
        self._positions: tuple[tuple[float, float], ...] = params.geometry.wheel_positions
        self._zeta_min = params.smc.zeta_min
        self._zeta_max = lim.zeta_max
        self._speed_max = lim.wheel_speed_max
        self._angle_max = lim.steer_angle_max
        self._rate_max = lim.steer_rate_max
        self._hold = params.trajectory.on_stop == "hold"
        self._resume_accel = params.trajectory.resume_accel
        self._brake = lim.brake_decel
        self._innov_a = min(1.0, self._dt0 / INNOVATION_WINDOW_S)
        self._tau_d = lim.drive_tau
        self._accel_d = lim.drive_accel
        self._steer_rate_d = lim.drive_steer_rate
        self._geometry = params.geometry
        self.reset()

    def reset(self) -> None:
        """Back to the initial state; the next :meth:`step` is the first sample."""
        p = self.params
        self._obs = RobustObserver(p.observer)
        self._pf = Prefilter(p.prefilter)
        self._law.reset()
        self._started = False
        self._t = 0.0
        self._zeta = p.smc.zeta0
        self._f = 0.0
        self._v_held = 0.0  # command held over the interval that follows this tick
        self._omega_held = 0.0
        self._angles: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._speeds: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # last commanded
        self._t_out: float | None = None  # time of the last output (steering rate limit)
        self._t_ref = 0.0  # reference time (tau): = _t unless held while stopped
        self._stopped = False  # the last tick was a stop (its command is held now)
        self._t_ref_stop = 0.0  # reference time when the robot was stopped ("hold")
        self._t_stop = 0.0  # sensor time of that first stop tick
        self._sigma = 1.0  # reference time rate d(tau)/dt (< 1 while resuming)
        self._dsigma = 0.0  # its rate of change (1/s)
        self._brake_speeds = self._speeds  # "hold": wheel speeds (m/s) when the brake began
        self._innov2 = p.prefilter.r  # mean square innovation per axis (m^2), as configured
        self._starting = False  # "hold": the drives start again after a stop (module doc)
        self._start_left = 0.0  # s of the start phase left once sigma = 1
        self._drive_speeds = [0.0, 0.0, 0.0, 0.0]  # the start phase's model wheels (m/s)
        self._drive_angles = [0.0, 0.0, 0.0, 0.0]  # (rad)
        self.ticks = 0
        self.coasts = 0
        self.stops = 0
        self.rejected_inputs = 0

    # ------------------------------------------------------------------ ticks
    def step(self, t: float, x_meas: float, y_meas: float) -> TickOutput:
        """One tick with a position measurement at sensor time ``t``.

        Parameters
        ----------
        t : float
            Sensor time (s), 0 at the first sample.
        x_meas, y_meas : float
            Measured position (m). Non-finite or absurd (``> POSITION_MAX``) values are a
            lost measurement: the tick coasts and ``rejected_inputs`` counts it. At a ``t`` not
            after the last tick's (no time passed) the model is neither propagated nor
            corrected (likewise in :meth:`coast` and :meth:`stop`).

        Returns
        -------
        TickOutput
        """
        ok = math.isfinite(x_meas) and math.isfinite(y_meas)
        if not ok or abs(x_meas) > POSITION_MAX or abs(y_meas) > POSITION_MAX:
            self.rejected_inputs += 1
            return self.coast(t)
        if not self._started:
            t0 = _fin(t)
            self._started = True
            self._t = self._t_ref = t0
            self._pf.reset(x_meas, y_meas)
            self._obs.reset(t0, x_meas, y_meas)
            self.ticks += 1
            return self._control(t0, 0.0)
        dt = self._advance(t)
        if self._stopped and self._hold:
            self._restart_estimates(x_meas, y_meas)
        if dt > 0.0:
            if not self._stopped:
                # mean square of the innovation per axis (m^2), for _restart_estimates
                ix, iy = x_meas - self._pf.x, y_meas - self._pf.y
                self._innov2 += self._innov_a * (0.5 * (ix * ix + iy * iy) - self._innov2)
            x_f, y_f = self._pf.update(x_meas, y_meas)
            self._obs.correct(x_f, y_f)
        # else: same time stamp again (or earlier): no time has passed, keep the state
        if self._stopped:
            self._resume(x_meas, y_meas)
        self.ticks += 1
        return self._control(self._t, dt)

    def coast(self, t: float) -> TickOutput:
        """A tick without a measurement (lost frame): propagate on the model (DEGRADED)."""
        if not self._started:
            return self._idle(_fin(t))
        dt = self._advance(t)
        if dt > 0.0:
            # (at dt = 0 the observer keeps its last correction: its predicted position is
            # that of the previous interval)
            self._obs.coast()
        self._stopped = False
        self.coasts += 1
        return self._control(self._t, dt)

    def stop(self, t: float) -> TickOutput:
        """Zero-speed wheels, steering held at the last angles (SAFE_STOP).

        The model is told that the robot stands still from now on (zero held twist); ``zeta``
        keeps its value so that Theta_hat stays invertible when tracking resumes. With
        ``on_stop = "hold"`` the reference's time stands still from here until tracking
        resumes (see the module docstring).
        """
        self.stops += 1
        if not self._started:
            return self._idle(_fin(t))
        if self._advance(t) > 0.0:
            self._obs.coast()
        if not self._stopped:
            self._stopped = True
            self._t_ref_stop = self._t_ref
            self._t_stop = self._t
            self._brake_speeds = self._speeds  # "hold": the model brakes from these
            self._starting = False  # the braking model takes over (a new start follows)
        self._v_held = self._omega_held = 0.0
        self._f = 0.0
        return self._idle(self._t)

    # --------------------------------------------------------------- internals
    def _advance(self, t: float) -> float:
        """Propagate observer, prefilter and compensator from the last tick to ``t``."""
        dt = t - self._t if math.isfinite(t) else self._dt0
        if not dt > 0.0:
            return 0.0
        if self._hold and self._stopped:
            return self._advance_braking(dt)
        if self._starting:
            v, omega = self._drive_twist(dt)
        else:
            v, omega = self._v_held, self._omega_held
        dx, dy = self._obs.predict(v, omega, dt)
        self._pf.predict(dt, dx, dy)
        self._zeta = compensator_step(self._zeta, self._f, dt, self._zeta_min, self._zeta_max)
        self._t += dt
        sigma = self._sigma
        if sigma < 1.0:
            # resuming: sigma ramps up linearly (to 1) over the interval
            t_full = (1.0 - sigma) / self._dsigma
            if dt < t_full:
                self._t_ref += (sigma + 0.5 * self._dsigma * dt) * dt
                self._sigma = sigma + self._dsigma * dt
            else:
                self._t_ref += 0.5 * (1.0 + sigma) * t_full + (dt - t_full)
                self._sigma = 1.0
        else:
            self._t_ref += dt
        if self._starting and self._sigma >= 1.0:
            self._start_left -= dt
            if self._start_left <= 0.0:
                self._starting = False
        return dt

    def _drive_twist(self, dt: float) -> tuple[float, float]:
        """ "hold", starting after a stop: the model's body twist over the next ``dt`` (s).

        Each wheel follows its setpoint as a drive unit does (module docstring, item 2);
        the twist is that of the wheels' mean state over the interval.
        """
        tau = self._tau_d
        lag = -math.expm1(-dt / tau) if tau > 0.0 else 1.0
        dv = self._accel_d * dt
        da = self._steer_rate_d * dt
        s0, a0 = self._drive_speeds, self._drive_angles
        s1 = [s + min(max((c - s) * lag, -dv), dv) for s, c in zip(s0, self._speeds, strict=True)]
        a1 = [a + min(max(c - a, -da), da) for a, c in zip(a0, self._angles, strict=True)]
        self._drive_speeds, self._drive_angles = s1, a1
        return body_twist_from_wheels(
            [0.5 * (p + q) for p, q in zip(s0, s1, strict=True)],
            [0.5 * (p + q) for p, q in zip(a0, a1, strict=True)],
            self._geometry,
        )

    def _restart_estimates(self, x_meas: float, y_meas: float) -> None:
        """First measured tick after stops ("hold"): module docstring, item 1."""
        v0, w0 = body_twist_from_wheels(self._brake_speeds, self._angles, self._geometry)
        if not abs(v0) > SPEED_EPS:
            return  # the robot stood when stopped: the braking model had nothing to time
        var_b = (v0 * self._dt0) ** 2
        gain = var_b / (var_b + self._innov2)
        dx, dy = gain * (x_meas - self._pf.x), gain * (y_meas - self._pf.y)
        if not (math.isfinite(dx) and math.isfinite(dy)):
            return
        obs = self._obs
        ds = dx * obs.p4 + dy * obs.p3
        reach = abs(v0) * max(self._t - self._t_stop, 0.0)
        obs.turn(w0 / v0 * min(max(ds, -reach), reach))
        self._pf.shift(dx, dy)
        obs.shift(dx, dy)

    def _brake_twist(self, t: float) -> tuple[float, float]:
        """ "hold": the model's body twist (m/s, rad/s) at sensor time ``t`` of a stop.

        Each wheel ramps from its last commanded speed to zero at ``limits.brake_decel``,
        steering held (as the drive units do under a brake command); the twist is their
        least-squares rigid-body twist.
        """
        dv = self._brake * max(t - self._t_stop, 0.0)
        speeds = [math.copysign(max(abs(s) - dv, 0.0), s) for s in self._brake_speeds]
        return body_twist_from_wheels(speeds, self._angles, self._geometry)

    def _advance_braking(self, dt: float) -> float:
        """``_advance`` over an interval of a stop ("hold"): the robot brakes, tau follows.

        Integrated in steps of at most one period (twist at each step's midpoint).
        """
        n = max(1, math.ceil(dt / self._dt0 - 1e-9))
        h = dt / n
        t0 = self._t
        for j in range(n):
            v, omega = self._brake_twist(t0 + (j + 0.5) * h)
            dx, dy = self._obs.predict(v, omega, h)
            self._pf.predict(h, dx, dy)
            if v > 0.0:
                # the reference follows the braking robot along the path
                r = self._traj.ref(self._t_ref)
                speed = math.hypot(r.dx, r.dy)
                if speed > SPEED_EPS:
                    self._t_ref += v * h / speed
        self._t = t0 + dt
        v_end, _ = self._brake_twist(self._t)
        self._zeta = min(max(v_end, self._zeta_min), self._zeta_max)
        return dt

    def _resume(self, x_meas: float, y_meas: float) -> None:
        """First measured tick after stops: the reference goes on from where the robot is."""
        self._stopped = False
        if not self._hold:
            return
        t0 = self._t_ref_stop
        window = min(RESUME_SEARCH_S, max(self._t - self._t_stop, 0.0))
        tau = nearest_time(self._traj, x_meas, y_meas, t0, t0 + window, self._dt0)
        self._t_ref = tau
        # the robot stood still: its heading is as uncertain as at the start
        self._obs.restart_gain()
        # resume at the robot's speed; the path speed ramps up at resume_accel
        r = self._traj.ref(tau)
        speed = math.hypot(r.dx, r.dy)
        if speed > SPEED_EPS:
            v, _ = self._brake_twist(self._t)
            self._sigma = min(1.0, max(v, 0.0) / speed)
            self._dsigma = self._resume_accel / speed
        else:
            self._sigma = 1.0
        # the drives start from the state the brake left them in (module doc, item 2), when
        # the measurements resolve it (spread below a period's travel at path speed)
        self._starting = self._innov2 <= (speed * self._dt0) ** 2
        self._start_left = START_TAUS * self._tau_d
        dv = self._brake * max(self._t - self._t_stop, 0.0)
        self._drive_speeds = [math.copysign(max(abs(s) - dv, 0.0), s) for s in self._brake_speeds]
        self._drive_angles = list(self._angles)

    def _idle(self, t: float) -> TickOutput:
        self._t_out = t
        wheels = tuple(WheelSetpoint(0.0, a) for a in self._angles)
        x_f, y_f = (self._pf.x, self._pf.y) if self._started else (0.0, 0.0)
        t_ref = self._t_ref if self._started else t
        ref = self._traj.ref(t_ref)
        return TickOutput(
            t=t,
            v=0.0,
            omega=0.0,
            wheels=wheels,  # type: ignore[arg-type]
            x_f=_fin(x_f),
            y_f=_fin(y_f),
            p3_hat=_fin(self._obs.p3),
            p4_hat=_fin(self._obs.p4),
            e_x=_fin(x_f - ref.x),
            e_y=_fin(y_f - ref.y),
            saturated=False,
            t_ref=t_ref,
        )

    def _control(self, t: float, dt: float) -> TickOutput:
        lim = self._lim
        t_ref = self._t_ref
        ref = self._traj.ref(t_ref)
        sigma = self._sigma
        if sigma < 1.0:
            # time-scaled reference r(tau(t)), tau' = sigma, sigma' = dsigma: resuming
            ds = self._dsigma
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
        # starting after a stop: the command leads the drives' lag (module doc, item 3)
        lead = self._tau_d * f if self._starting else 0.0
        if lead:
            v = zeta + lead

        # kinematics.wheel_setpoints (exact rigid body, nearest equivalent angle), inlined:
        # the same operations in the same order, without the per-wheel calls and tuples
        prev = self._angles
        speeds = [0.0, 0.0, 0.0, 0.0]
        angles = [0.0, 0.0, 0.0, 0.0]
        hypot, atan2, isfinite = math.hypot, math.atan2, math.isfinite
        pi = math.pi
        for i, (a_i, b_i) in enumerate(self._positions):
            gx = v - omega * b_i
            gy = omega * a_i
            s = hypot(gx, gy)
            a_prev = prev[i]
            if s < SPEED_EPS:
                # direction undefined at standstill: hold the previous angle, zero speed
                speeds[i], angles[i] = 0.0, a_prev
                continue
            a = atan2(gy, gx)
            # kinematics.nearest_equivalent(s, a, a_prev), inlined
            if a > _HALF_PI:
                s, a = -s, a - pi
            elif a < -_HALF_PI:
                s, a = -s, a + pi
            alt = a - pi if a > 0.0 else a + pi
            if abs(alt) <= _HALF_PI_TOL and abs(alt - a_prev) < abs(a - a_prev):
                s, a = -s, alt
            speeds[i], angles[i] = s, a
        speed_max = self._speed_max
        s_max = max(abs(speeds[0]), abs(speeds[1]), abs(speeds[2]), abs(speeds[3]))
        if s_max > speed_max:
            # scale the twist: keeps the path curvature, respects every wheel's speed limit
            k = speed_max / s_max
            v, omega = v * k, omega * k
            speeds = [s * k for s in speeds]
            if lead:
                lead *= k
            self._zeta = max(v - lead if lead else v, self._zeta_min)  # compensator anti-windup
            sat = True
        # steering rate limit over the time since the last output (nominal period at first)
        elapsed = self._dt0 if self._t_out is None else max(t - self._t_out, 0.0)
        self._t_out = t
        step_max = self._rate_max * elapsed
        angle_max = self._angle_max
        wheels = []
        for i in range(4):
            # (s, a) is already the equivalent nearest a_prev: the first loop chose it, the
            # speed scaling (k > 0) does not change it; nearest_equivalent is idempotent
            s, a = speeds[i], angles[i]
            a_prev = prev[i]
            if abs(a) > angle_max:
                a, sat = math.copysign(angle_max, a), True
            if abs(a - a_prev) > step_max:
                a, sat = a_prev + math.copysign(step_max, a - a_prev), True
            s = min(max(s if isfinite(s) else 0.0, -speed_max), speed_max)
            if not isfinite(a):
                a = a_prev
            wheels.append(_setpoint(s, a))
            speeds[i], angles[i] = s, a
        self._angles = (angles[0], angles[1], angles[2], angles[3])
        self._speeds = (speeds[0], speeds[1], speeds[2], speeds[3])
        self._f = f
        # the model's speed is zeta (scaled), not the lead command
        self._v_held, self._omega_held = (v - lead if lead else v), omega
        return _tick_output(
            t,
            v,
            omega,
            (wheels[0], wheels[1], wheels[2], wheels[3]),
            x_f if isfinite(x_f) else 0.0,
            y_f if isfinite(y_f) else 0.0,
            p3 if isfinite(p3) else 0.0,
            p4 if isfinite(p4) else 0.0,
            _fin(x_f - ref.x),
            _fin(y_f - ref.y),
            sat,
            t_ref,
        )

    @property
    def zeta(self) -> float:
        """Compensator state (m/s)."""
        return self._zeta
