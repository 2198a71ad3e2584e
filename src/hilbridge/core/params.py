"""Frozen, validated parameter dataclasses for the numerical core.

Every dataclass validates itself in ``__post_init__`` and raises :class:`ParameterError`
whose message starts with the dotted field name (``observer.l_o: must be > l_a (0.2), got
0.1``). Defaults are those of Section 5 of the paper where it specifies them; the choices it
leaves open are documented on each field and in ``docs/reproduction.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from hilbridge.core.drive import DriveParams
    from hilbridge.core.model_error import ModelError

from hilbridge.core.validators import (
    ParameterError,
    check_choice,
    check_finite,
    check_int,
)

__all__ = [
    "ParameterError",
    "Geometry",
    "ObserverParams",
    "SmcParams",
    "PidParams",
    "PrefilterParams",
    "Limits",
    "TrajectorySpec",
    "ControllerParams",
    "NoiseParams",
    "SimParams",
]


# shorthands of this module: (table, name) instead of the dotted field


def _finite(prefix: str, name: str, value: object) -> float:
    return check_finite(f"{prefix}.{name}", value)


def _positive(prefix: str, name: str, value: object) -> None:
    if check_finite(f"{prefix}.{name}", value) <= 0.0:
        raise ParameterError(f"{prefix}.{name}", f"must be > 0, got {value!r}")


def _nonneg(prefix: str, name: str, value: object) -> None:
    if check_finite(f"{prefix}.{name}", value) < 0.0:
        raise ParameterError(f"{prefix}.{name}", f"must be >= 0, got {value!r}")


def _choice(prefix: str, name: str, value: object, choices: tuple[str, ...]) -> None:
    check_choice(f"{prefix}.{name}", value, choices)


def _int_in(prefix: str, name: str, value: object, lo: int, hi: int) -> None:
    check_int(f"{prefix}.{name}", value, lo, hi)


@dataclass(frozen=True)
class Geometry:
    """Wheel layout of the 4WIS robot (Section 2, Figure 1).

    Attributes
    ----------
    l1 : float
        Wheelbase, front to rear axle (m). Paper: 0.7.
    l2 : float
        Track width, left to right wheel (m). Paper: 0.4.
    """

    l1: float = 0.7
    l2: float = 0.4

    def __post_init__(self) -> None:
        _positive("geometry", "l1", self.l1)
        _positive("geometry", "l2", self.l2)

    @property
    def wheel_positions(self) -> tuple[tuple[float, float], ...]:
        """Body-frame wheel positions ``(a, b)`` (m), order FL, FR, RL, RR (x fwd, y left)."""
        a, b = 0.5 * self.l1, 0.5 * self.l2
        return ((a, b), (a, -b), (-a, b), (-a, -b))


@dataclass(frozen=True)
class ObserverParams:
    """Robust observer (14)-(15) of sin/cos of the heading.

    Attributes
    ----------
    l_o, l_a, l_n : float
        Gain schedule ``l(t) = (l_o - l_a) exp(-l_n t) + l_a`` (15); need ``l_o > l_a > 0``,
        ``l_n > 0``. Paper (41): 1.1, 0.2, 0.7.
    form : {"corrected", "literal"}
        ``"corrected"``: errata 1-2 of the paper notes (``p3`` driven by ``y``, ``p4`` by ``x``,
        ``l'`` terms); ``"literal"``: (14) exactly as printed (diverges in closed loop).
    discretisation : {"exact", "euler"}
        ``"exact"``: rotate the estimate by ``omega*dt`` and correct it with the measured
        displacement since the last sample; ``"euler"``: one forward-Euler step of ``p_bar``.
    p3_0, p4_0 : float
        Initial estimates of ``sin(beta)``, ``cos(beta)``; default heading guess 0 rad.
    """

    l_o: float = 1.1
    l_a: float = 0.2
    l_n: float = 0.7
    form: str = "corrected"
    discretisation: str = "exact"
    p3_0: float = 0.0
    p4_0: float = 1.0

    def __post_init__(self) -> None:
        _positive("observer", "l_a", self.l_a)
        _positive("observer", "l_o", self.l_o)
        if self.l_o <= self.l_a:
            raise ParameterError("observer.l_o", f"must be > l_a ({self.l_a}), got {self.l_o}")
        _positive("observer", "l_n", self.l_n)
        _choice("observer", "form", self.form, ("corrected", "literal"))
        _choice("observer", "discretisation", self.discretisation, ("exact", "euler"))
        for name in ("p3_0", "p4_0"):
            if abs(_finite("observer", name, getattr(self, name))) > 1.0:
                raise ParameterError(
                    f"observer.{name}", f"must be in [-1, 1], got {getattr(self, name)}"
                )


@dataclass(frozen=True)
class SmcParams:
    """Observer-based DFL with sliding-mode term, (30)-(40) with errata 3-5.

    Attributes
    ----------
    k1, k2 : float
        Sliding surface slopes ``s = e' + k e`` (34). Paper: 3.
    k3, k4 : float
        Reaching gains in ``xi = y_d'' - k e' - k3 s`` (36), (40). Paper: 2.5.
    d1, d2 : float
        Bounds of the lumped disturbances (33); robust term ``-(1 + d) tanh(s)``. Not given
        by the paper; 0.5 chosen (see docs/reproduction.md). ``dfl`` ignores them.
    zeta0 : float
        Compensator initial state ``zeta(0) = v(0)`` (m/s), erratum 5. Paper: sqrt(10).
    zeta_min : float
        Floor on ``zeta`` (m/s), Assumption 2 (v > 0 keeps Theta invertible).
    """

    k1: float = 3.0
    k2: float = 3.0
    k3: float = 2.5
    k4: float = 2.5
    d1: float = 0.5
    d2: float = 0.5
    zeta0: float = math.sqrt(10.0)
    zeta_min: float = 0.1

    def __post_init__(self) -> None:
        for name in ("k1", "k2", "k3", "k4", "zeta0", "zeta_min"):
            _positive("smc", name, getattr(self, name))
        for name in ("d1", "d2"):
            _nonneg("smc", name, getattr(self, name))
        if self.zeta0 < self.zeta_min:
            raise ParameterError(
                "smc.zeta0", f"must be >= zeta_min ({self.zeta_min}), got {self.zeta0}"
            )


@dataclass(frozen=True)
class PidParams:
    """Conventional PID on the measured position error, used as acceleration command.

    ``xi = y_d'' - kp e - ki int(e) - kd de/dt``, with ``de/dt`` the filtered finite
    difference of the measured error (first-order low pass, time constant ``tau_d``), then
    the same inversion ``U = Theta_hat^-1 xi`` as the DFL.

    Attributes
    ----------
    kp (1/s^2), ki (1/s^3), kd (1/s) : float
        Gains; defaults place the closed-loop poles near those of the SMC's linear part.
    tau_d : float
        Derivative low-pass time constant (s); 0 = raw finite difference.
    i_max : float
        Anti-windup clamp on each integral (m s).
    feedforward : bool
        Add the reference acceleration ``y_d''``.
    """

    kp: float = 9.0
    ki: float = 2.0
    kd: float = 5.0
    tau_d: float = 0.02
    i_max: float = 2.0
    feedforward: bool = True

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "tau_d"):
            _nonneg("pid", name, getattr(self, name))
        _positive("pid", "i_max", self.i_max)
        if not isinstance(self.feedforward, bool):
            raise ParameterError("pid.feedforward", f"must be a bool, got {self.feedforward!r}")


@dataclass(frozen=True)
class PrefilterParams:
    """Kalman prefilter of the measured position (filterpy).

    Attributes
    ----------
    model : {"motion", "cv", "none"}
        ``"motion"``: prediction by the robot's own motion model, the observer's displacement
        ``zeta * p_hat * dt`` as control input ``B u`` (no lag on curves); ``"cv"``: per-axis
        constant velocity (lags on curves); ``"none"``: pass through.
    q : float
        Process noise: for ``motion`` the position random-walk intensity (m^2/s), for ``cv``
        the white-acceleration intensity (m^2/s^3).
    r : float
        Measurement noise variance (m^2).
    """

    model: str = "motion"
    q: float = 0.01
    r: float = 0.1

    def __post_init__(self) -> None:
        _choice("prefilter", "model", self.model, ("motion", "cv", "none"))
        _positive("prefilter", "q", self.q)
        _positive("prefilter", "r", self.r)


@dataclass(frozen=True)
class Limits:
    """Physical limits; every :class:`~hilbridge.core.pipeline.TickOutput` respects them.

    Attributes
    ----------
    wheel_speed_max : float
        Largest wheel ground speed (m/s); the body twist is scaled down to respect it.
    steer_angle_max : float
        Largest steering angle magnitude (rad), at most pi/2 (speed sign flips instead).
    steer_rate_max : float
        Largest steering rate (rad/s), applied per tick as ``steer_rate_max * dt``.
    zeta_max : float
        Upper clamp of the compensator state ``zeta`` (m/s).
    omega_max : float
        Largest yaw rate command (rad/s).
    f_max : float
        Largest longitudinal acceleration ``f = zeta'`` (m/s^2).
    theta_min : float
        Smallest norm of ``(p3_hat, p4_hat)`` used when inverting Theta_hat (17); below it
        the estimate's direction is kept and its norm floored (near-singular Theta_hat).
    brake_decel : float
        Deceleration of the robot under a brake command (m/s^2): the controller's model of
        a stop (``trajectory.on_stop = "hold"``); the drives' ``drive.brake_decel``.
    drive_tau, drive_accel, drive_steer_rate : float
        The controller's model of the drive units' response while the robot starts again
        after a stop (``trajectory.on_stop = "hold"``, see :mod:`~hilbridge.core.pipeline`):
        speed-loop time constant (s, 0 = no lag), its rate limit (m/s^2) and the steering
        servo's rate (rad/s); the drives' ``drive.tau_speed``, ``drive.accel_max`` and
        ``drive.steer_rate_max``.
    """

    wheel_speed_max: float = 5.0  # = the DBC range of WheelCmd speed
    steer_angle_max: float = math.pi / 2
    steer_rate_max: float = 20.0
    zeta_max: float = 5.0
    omega_max: float = 6.0
    f_max: float = 20.0
    theta_min: float = 0.3
    brake_decel: float = 5.0  # = DriveParams.brake_decel
    drive_tau: float = 0.05  # = DriveParams.tau_speed
    drive_accel: float = 6.0  # = DriveParams.accel_max
    drive_steer_rate: float = 8.0  # = DriveParams.steer_rate_max

    def __post_init__(self) -> None:
        for name in (
            "wheel_speed_max",
            "steer_angle_max",
            "steer_rate_max",
            "zeta_max",
            "omega_max",
            "f_max",
            "theta_min",
            "brake_decel",
            "drive_accel",
            "drive_steer_rate",
        ):
            _positive("limits", name, getattr(self, name))
        _nonneg("limits", "drive_tau", self.drive_tau)
        if self.steer_angle_max > math.pi / 2 + 1e-12:
            raise ParameterError(
                "limits.steer_angle_max", f"must be <= pi/2, got {self.steer_angle_max}"
            )
        if self.theta_min > 1.0:
            raise ParameterError("limits.theta_min", f"must be <= 1, got {self.theta_min}")


@dataclass(frozen=True)
class TrajectorySpec:
    """Reference path (see :mod:`hilbridge.core.trajectory`).

    Attributes
    ----------
    kind : {"paper_circle", "circle", "figure_eight", "straight_turn"}
        ``paper_circle``: ``x_d = 2 sin t, y_d = 2 cos t`` (Section 5, other fields ignored).
    radius : float
        Circle radius, figure-eight half width, or turn radius (m).
    speed : float
        Path speed (m/s) for ``circle`` and ``straight_turn``; for ``figure_eight`` the
        speed at the crossing.
    cx, cy : float
        Centre (circle, figure-eight) or start point (straight_turn) (m).
    straight_length : float
        Length of the straight part of ``straight_turn`` (m).
    on_stop : {"hold", "catch_up"}
        What the reference does while the controller is not tracking (the wheels are
        commanded to zero speed: SAFE_STOP, and the zero-speed part of DEGRADED).
        ``hold``: its time follows the robot as it brakes (``limits.brake_decel``) and stands
        still once it stands; when tracking resumes it goes on from the path point nearest
        to where the robot is, at the robot's speed, ramping up to the path speed at
        ``resume_accel``. ``catch_up``: its time runs on with the sensor's (a timed
        trajectory), and the robot races to catch up.
    resume_accel : float
        ``hold``: path acceleration (m/s^2) of the reference when it resumes.
    """

    kind: str = "paper_circle"
    radius: float = 2.0
    speed: float = 2.0
    cx: float = 0.0
    cy: float = 0.0
    straight_length: float = 4.0
    on_stop: str = "hold"
    resume_accel: float = 2.0

    def __post_init__(self) -> None:
        _choice(
            "trajectory",
            "kind",
            self.kind,
            ("paper_circle", "circle", "figure_eight", "straight_turn"),
        )
        _positive("trajectory", "radius", self.radius)
        _positive("trajectory", "speed", self.speed)
        _finite("trajectory", "cx", self.cx)
        _finite("trajectory", "cy", self.cy)
        _nonneg("trajectory", "straight_length", self.straight_length)
        _choice("trajectory", "on_stop", self.on_stop, ("hold", "catch_up"))
        _positive("trajectory", "resume_accel", self.resume_accel)


@dataclass(frozen=True)
class ControllerParams:
    """Everything one :class:`~hilbridge.core.pipeline.ControllerCore` needs.

    Attributes
    ----------
    controller : {"smc", "dfl", "pid"}
        Control law (30)-(40), the same without sliding term, or conventional PID.
    rate_hz : float
        Nominal controller (= sensor) rate (Hz); the first tick's ``dt`` is ``1/rate_hz``.
    """

    controller: str = "smc"
    rate_hz: float = 100.0
    geometry: Geometry = field(default_factory=Geometry)
    observer: ObserverParams = field(default_factory=ObserverParams)
    smc: SmcParams = field(default_factory=SmcParams)
    pid: PidParams = field(default_factory=PidParams)
    prefilter: PrefilterParams = field(default_factory=PrefilterParams)
    limits: Limits = field(default_factory=Limits)
    trajectory: TrajectorySpec = field(default_factory=TrajectorySpec)

    def __post_init__(self) -> None:
        _choice("controller", "controller", self.controller, ("smc", "dfl", "pid"))
        _positive("controller", "rate_hz", self.rate_hz)
        if self.rate_hz > 100_000:
            raise ParameterError("controller.rate_hz", f"must be <= 100000, got {self.rate_hz}")
        for name, cls in (
            ("geometry", Geometry),
            ("observer", ObserverParams),
            ("smc", SmcParams),
            ("pid", PidParams),
            ("prefilter", PrefilterParams),
            ("limits", Limits),
            ("trajectory", TrajectorySpec),
        ):
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(
                    f"controller.{name}", f"must be a {cls.__name__}, got {getattr(self, name)!r}"
                )
        if self.smc.zeta0 > self.limits.zeta_max:
            raise ParameterError(
                "smc.zeta0",
                f"must be <= limits.zeta_max ({self.limits.zeta_max}), got {self.smc.zeta0}",
            )


@dataclass(frozen=True)
class NoiseParams:
    """Measurement noise of the localisation sensor (Section 5 cases + Gaussian).

    Attributes
    ----------
    kind : {"none", "slow", "fast"}
        ``slow``: ``n_x = 0.3 tanh(x), n_y = 0.2 tanh(y)``; ``fast``: ``n_x = 0.3 sin(10 t),
        n_y = 0.25 cos(10 t)`` (amplitudes and frequency below).
    sigma : float
        Standard deviation of additional white Gaussian noise per axis (m).
    seed : int
        Seed of the numpy Generator for the Gaussian part.
    slow_ax, slow_ay : float
        Amplitudes of the slow case (m). Paper: 0.3, 0.2.
    fast_ax, fast_ay : float
        Amplitudes of the fast case (m). Paper: 0.3, 0.25.
    fast_w : float
        Angular frequency of the fast case (rad/s). Paper: 10.
    """

    kind: str = "none"
    sigma: float = 0.0
    seed: int = 0
    slow_ax: float = 0.3
    slow_ay: float = 0.2
    fast_ax: float = 0.3
    fast_ay: float = 0.25
    fast_w: float = 10.0

    def __post_init__(self) -> None:
        _choice("noise", "kind", self.kind, ("none", "slow", "fast"))
        _nonneg("noise", "sigma", self.sigma)
        _int_in("noise", "seed", self.seed, 0, 2**63 - 1)
        for name in ("slow_ax", "slow_ay", "fast_ax", "fast_ay", "fast_w"):
            _nonneg("noise", name, getattr(self, name))


@dataclass(frozen=True)
class SimParams:
    """Offline sampled-data closed-loop simulation.

    Attributes
    ----------
    duration : float
        Simulated time (s).
    x0, y0 : float
        Initial position (m). Paper: (3, 1).
    beta0 : float
        Initial heading (rad). Not given by the paper; pi/4 chosen so that the observer,
        which starts from heading 0, has a real initial error to remove.
    substeps : int
        RK4 plant steps per controller period (zero-order hold of the command).
    twist_from_wheels : bool
        Feed the plant the body twist reconstructed from the wheel setpoints by least squares
        instead of the commanded ``(v, omega)``.
    t_ss : float
        Start of the steady-state window for the metrics (s).
    drive : DriveParams or None
        None: the commanded body twist moves the body (the paper's plant). Else the body
        moves on four drive units with these parameters, as the virtual robot's does
        (:class:`~hilbridge.core.plant.WheeledPlant`).
    model_error : ModelError
        Plant model error (:mod:`hilbridge.core.model_error`); any non-zero field also puts
        the body on its wheels (ideal drives when ``drive`` is None).
    """

    duration: float = 30.0
    x0: float = 3.0
    y0: float = 1.0
    beta0: float = math.pi / 4
    substeps: int = 10
    twist_from_wheels: bool = False
    t_ss: float = 10.0
    controller: ControllerParams = field(default_factory=ControllerParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    drive: DriveParams | None = None
    model_error: ModelError = field(default_factory=lambda: _model_error_type()())

    def __post_init__(self) -> None:
        from hilbridge.core.drive import DriveParams

        _positive("sim", "duration", self.duration)
        for name in ("x0", "y0", "beta0"):
            _finite("sim", name, getattr(self, name))
        _int_in("sim", "substeps", self.substeps, 1, 10_000)
        if not isinstance(self.twist_from_wheels, bool):
            raise ParameterError(
                "sim.twist_from_wheels", f"must be a bool, got {self.twist_from_wheels!r}"
            )
        _nonneg("sim", "t_ss", self.t_ss)
        if not isinstance(self.controller, ControllerParams):
            raise ParameterError(
                "sim.controller", f"must be ControllerParams, got {self.controller!r}"
            )
        if not isinstance(self.noise, NoiseParams):
            raise ParameterError("sim.noise", f"must be NoiseParams, got {self.noise!r}")
        if self.drive is not None and not isinstance(self.drive, DriveParams):
            raise ParameterError("sim.drive", f"must be DriveParams or None, got {self.drive!r}")
        if not isinstance(self.model_error, _model_error_type()):
            raise ParameterError("sim.model_error", f"must be ModelError, got {self.model_error!r}")
        if self.duration * self.controller.rate_hz > 10_000_000:
            raise ParameterError("sim.duration", "too many samples (duration * rate_hz > 1e7)")


def _model_error_type() -> type[ModelError]:
    # model_error.py builds on this module's checks: import it when first needed
    from hilbridge.core.model_error import ModelError

    return ModelError
