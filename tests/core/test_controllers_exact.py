"""The control laws' outputs computed by hand (issue 16).

The paper's gains have ``k1 = k2`` and ``k3 = k4``, so a law that uses one for the other
passes every closed-loop test. Here every gain differs and the expected values are worked
out by hand from (34)-(40) with errata 3, 4 and 6 (paper-notes), and for the PID from its
documented structure, so that a gain wired to the wrong term fails.
"""

from __future__ import annotations

import math

import pytest

from hilbridge.config import Config, from_mapping
from hilbridge.core.controllers import PidLaw, SmcLaw, dfl_inverse, make_law
from hilbridge.core.params import ControllerParams, Limits, PidParams, SmcParams
from hilbridge.core.trajectory import RefPoint

# all-distinct gains
GAINS = SmcParams(k1=1.5, k2=2.5, k3=4.0, k4=7.0, d1=0.25, d2=0.75)
# state: measured (x, y), observer (p3, p4) = (sin, cos) of a heading, compensator zeta
X, Y, P3, P4, ZETA = 0.5, 1.5, 0.6, 0.8, 2.0
REF = RefPoint(x=0.25, y=1.0, dx=1.0, dy=0.5, ddx=-0.5, ddy=0.25)

# By hand:
#   e_x = 0.5 - 0.25 = 0.25                e_y = 1.5 - 1.0 = 0.5
#   e_x' = zeta p4 - x_d' = 1.6 - 1 = 0.6   e_y' = zeta p3 - y_d' = 1.2 - 0.5 = 0.7   (erratum 6)
#   s_x = e_x' + k1 e_x = 0.6 + 0.375 = 0.975                                           (34)
#   s_y = e_y' + k2 e_y = 0.7 + 1.25 = 1.95
#   xi_1 = x_d'' - k1 e_x' - k3 s_x = -0.5 - 0.9 - 3.9 = -5.3                           (36)
#   xi_2 = y_d'' - k2 e_y' - k4 s_y = 0.25 - 1.75 - 13.65 = -15.15               (40, erratum 3)
#   xi_r1 = -(1 + d1) tanh(s_x) = -1.25 tanh(0.975) = -1.25 * 0.750893283625167        (38)
#   xi_r2 = -(1 + d2) tanh(s_y) = -1.75 tanh(1.95)  = -1.75 * 0.960319388531845
S_X, S_Y = 0.975, 1.95
XI_DFL = (-5.3, -15.15)
XI_SMC = (-5.3 - 1.25 * 0.750893283625167, -15.15 - 1.75 * 0.960319388531845)
#   = (-6.238616604531458, -16.830558929930728)
# (30) with Theta_hat (17) = [[p4, -zeta p3], [p3, zeta p4]], det = zeta (p3^2 + p4^2) = zeta:
#   f = p4 xi1 + p3 xi2 = 0.8 (-6.2386166) + 0.6 (-16.8305589) = -15.0892286
#   omega = (-p3 xi1 + p4 xi2) / zeta = (3.7431700 - 13.4644471) / 2 = -4.8606386
F_SMC, OMEGA_SMC = -15.089228641583603, -4.8606385906128535


def test_smc_law_with_distinct_gains_matches_the_hand_computation() -> None:
    xi = SmcLaw(GAINS, sliding=True).xi(0.01, X, Y, P3, P4, ZETA, REF)
    assert xi == pytest.approx(XI_SMC, rel=1e-12)
    assert pytest.approx((-6.238616604531458, -16.830558929930728), rel=1e-12) == XI_SMC


def test_dfl_law_with_distinct_gains_matches_the_hand_computation() -> None:
    xi = SmcLaw(GAINS, sliding=False).xi(0.01, X, Y, P3, P4, ZETA, REF)
    assert xi == pytest.approx(XI_DFL, rel=1e-12)


def test_smc_inputs_with_distinct_gains_match_the_hand_computation() -> None:
    xi1, xi2 = SmcLaw(GAINS).xi(0.0, X, Y, P3, P4, ZETA, REF)
    limits = Limits(f_max=100.0, omega_max=100.0)
    f, omega, limited = dfl_inverse(xi1, xi2, P3, P4, ZETA, limits)
    assert (f, omega) == pytest.approx((F_SMC, OMEGA_SMC), rel=1e-12)
    assert not limited


@pytest.mark.parametrize(
    ("field", "value"),
    [("k1", 1.0), ("k2", 1.0), ("k3", 1.0), ("k4", 1.0), ("d1", 0.0), ("d2", 0.0)],
)
def test_each_gain_acts_on_its_own_term(field: str, value: float) -> None:
    """Changing one gain moves exactly the terms (36)-(38) say it moves."""
    base = SmcLaw(GAINS).xi(0.0, X, Y, P3, P4, ZETA, REF)
    kw = {name: getattr(GAINS, name) for name in ("k1", "k2", "k3", "k4", "d1", "d2")}
    old = kw[field]
    kw[field] = value
    got = SmcLaw(SmcParams(**kw)).xi(0.0, X, Y, P3, P4, ZETA, REF)
    e_x, e_y, de_x, de_y = 0.25, 0.5, 0.6, 0.7
    if field == "k1":  # k1 is in the surface s_x (34) and the damping term of (36)
        s_x = de_x + value * e_x
        want = (REF.ddx - value * de_x - GAINS.k3 * s_x - 1.25 * math.tanh(s_x), base[1])
    elif field == "k2":
        s_y = de_y + value * e_y
        want = (base[0], REF.ddy - value * de_y - GAINS.k4 * s_y - 1.75 * math.tanh(s_y))
    else:  # k3, k4, d1, d2 each scale one term of one axis
        d = value - old
        want = {
            "k3": (base[0] - d * S_X, base[1]),
            "k4": (base[0], base[1] - d * S_Y),
            "d1": (base[0] - d * math.tanh(S_X), base[1]),
            "d2": (base[0], base[1] - d * math.tanh(S_Y)),
        }[field]
    assert got == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_user_gains_from_the_config_reach_the_law() -> None:
    """[controller.smc] k1..k4, d1, d2 from a config table land in their own terms."""
    table = {"controller": {"smc": {"k1": 1.5, "k2": 2.5, "k3": 4.0, "k4": 7.0,
                                    "d1": 0.25, "d2": 0.75}}}  # fmt: skip
    config = from_mapping(Config, table, "config")
    law = make_law(config.controller)
    assert isinstance(law, SmcLaw) and law.sliding
    assert law.xi(0.0, X, Y, P3, P4, ZETA, REF) == pytest.approx(XI_SMC, rel=1e-12)


def test_make_law_picks_the_law() -> None:
    smc = make_law(ControllerParams(controller="smc", smc=GAINS))
    dfl = make_law(ControllerParams(controller="dfl", smc=GAINS))
    pid = make_law(ControllerParams(controller="pid", pid=PidParams(kp=1.0)))
    assert isinstance(smc, SmcLaw) and smc.sliding and smc.params == GAINS
    assert isinstance(dfl, SmcLaw) and not dfl.sliding
    assert isinstance(pid, PidLaw) and pid.params == PidParams(kp=1.0)
    smc.reset()  # stateless: no effect
    assert smc.xi(0.0, X, Y, P3, P4, ZETA, REF) == pytest.approx(XI_SMC, rel=1e-12)


# -- Theta_hat^-1 (30), the singularity guard and the limits -----------------------------


def test_dfl_inverse_floors_a_small_estimate_keeping_its_direction() -> None:
    lim = Limits(f_max=100.0, omega_max=100.0, theta_min=0.3)
    # |p| = 0.1 < 0.3: scaled by 3 to (0.18, 0.24), n2 = 0.09
    f, omega, limited = dfl_inverse(0.09, 0.18, 0.06, 0.08, 1.5, lim)
    # f = (0.24 * 0.09 + 0.18 * 0.18) / 0.09 = 0.6
    # omega = (-0.18 * 0.09 + 0.24 * 0.18) / (1.5 * 0.09) = 0.2
    assert (f, omega) == pytest.approx((0.6, 0.2), rel=1e-12) and limited
    # exactly on the floor: not limited, no scaling
    f, omega, limited = dfl_inverse(0.09, 0.18, 0.18, 0.24, 1.5, lim)
    assert (f, omega) == pytest.approx((0.6, 0.2), rel=1e-12) and not limited


@pytest.mark.parametrize(("p3", "p4"), [(0.0, 0.0), (1e-13, -1e-13), (math.nan, 0.5)])
def test_dfl_inverse_takes_a_vanishing_estimate_as_heading_zero(p3: float, p4: float) -> None:
    lim = Limits(f_max=100.0, omega_max=100.0, theta_min=0.3)
    f, omega, limited = dfl_inverse(0.6, -0.45, p3, p4, 1.5, lim)
    # p = (0, 0.3): f = 0.3 xi1 / 0.09 = 2, omega = 0.3 xi2 / (1.5 * 0.09) = -1
    assert (f, omega) == pytest.approx((2.0, -1.0), rel=1e-12) and limited


def test_dfl_inverse_limits_keep_the_sign() -> None:
    lim = Limits(f_max=2.0, omega_max=1.0)
    assert dfl_inverse(-50.0, 0.0, 0.0, 1.0, 1.0, lim) == (-2.0, 0.0, True)
    assert dfl_inverse(50.0, 0.0, 0.0, 1.0, 1.0, lim) == (2.0, 0.0, True)
    assert dfl_inverse(0.0, -50.0, 0.0, 1.0, 1.0, lim) == (0.0, -1.0, True)
    assert dfl_inverse(0.0, 50.0, 0.0, 1.0, 1.0, lim) == (0.0, 1.0, True)
    # exactly at the limits: not limited
    assert dfl_inverse(2.0, 1.0, 0.0, 1.0, 1.0, lim) == (2.0, 1.0, False)


def test_dfl_inverse_non_finite_input_gives_zero() -> None:
    lim = Limits()
    assert dfl_inverse(math.nan, 0.5, 0.6, 0.8, 1.0, lim) == (0.0, 0.0, True)
    # xi2 = inf: f = p4 xi1 + p3 inf = inf, omega = inf: both zeroed
    assert dfl_inverse(0.5, math.inf, 0.6, 0.8, 1.0, lim) == (0.0, 0.0, True)
    # only f overflows (1.2e308 + 1.05e308): f zeroed, omega (0.15e308 / 1.13) clamped
    assert dfl_inverse(1.5e308, 1.5e308, 0.7, 0.8, 1.0, lim) == (0.0, lim.omega_max, True)
    # only omega overflows: omega zeroed, f clamped
    assert dfl_inverse(1e308, -1e308, 0.6, 0.8, 1e-300, lim) == (lim.f_max, 0.0, True)


# -- 7. the PID, term by term ------------------------------------------------------------

ZERO = RefPoint(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def _pid(**kw: object) -> PidLaw:
    base: dict[str, object] = {"kp": 0.0, "ki": 0.0, "kd": 0.0, "feedforward": False}
    base.update(kw)
    return PidLaw(PidParams(**base))  # type: ignore[arg-type]


def test_pid_derivative_is_a_first_order_low_pass_of_the_difference() -> None:
    """tau_d = 20 ms, dt = 10 ms: a = dt / (tau_d + dt) = 1/3 per tick.

    Error ramps of +1 m/s (x) and -2 m/s (y): the filtered derivative goes
    0, 1/3, 5/9, 19/27 (x) and 0, -2/3, -10/9, -38/27 (y), i.e. 1 - (2/3)^n of the slope.
    """
    law = _pid(kd=1.0, tau_d=0.02)
    got = [law.xi(0.01, 0.01 * n, -0.02 * n, 0.0, 1.0, 1.0, ZERO) for n in range(4)]
    want_dx = [0.0, 1 / 3, 5 / 9, 19 / 27]
    assert [g[0] for g in got] == pytest.approx([-d for d in want_dx], rel=1e-12, abs=1e-15)
    assert [g[1] for g in got] == pytest.approx([2 * d for d in want_dx], rel=1e-12, abs=1e-15)


def test_pid_derivative_without_filter_is_the_raw_difference() -> None:
    law = _pid(kd=2.0, tau_d=0.0)
    law.xi(0.02, 0.0, 0.0, 0.0, 1.0, 1.0, ZERO)
    xi1, xi2 = law.xi(0.02, 0.01, 0.03, 0.0, 1.0, 1.0, ZERO)
    assert (xi1, xi2) == pytest.approx((-2.0 * 0.5, -2.0 * 1.5), rel=1e-12)


def test_pid_integral_and_proportional_terms() -> None:
    law = _pid(kp=3.0, ki=2.0, i_max=10.0)
    ref = RefPoint(1.0, -1.0, 0.0, 0.0, 0.0, 0.0)
    # errors e_x = 0.5, e_y = -0.25, constant; the first tick integrates nothing
    out = [law.xi(0.1, 1.5, -1.25, 0.0, 1.0, 1.0, ref) for _ in range(3)]
    assert out[0] == pytest.approx((-1.5, 0.75), rel=1e-12)
    # integral after n ticks: e * 0.1 * n
    assert out[1] == pytest.approx((-1.5 - 2.0 * 0.05, 0.75 + 2.0 * 0.025), rel=1e-12)
    assert out[2] == pytest.approx((-1.5 - 2.0 * 0.10, 0.75 + 2.0 * 0.050), rel=1e-12)


def test_pid_integral_clamped_on_both_sides_and_unwinds() -> None:
    law = _pid(ki=1.0, i_max=0.05)
    for _ in range(20):
        law.xi(0.1, 1.0, -1.0, 0.0, 1.0, 1.0, ZERO)
    assert law.xi(0.1, 1.0, -1.0, 0.0, 1.0, 1.0, ZERO) == pytest.approx((-0.05, 0.05))
    # the error changes sign: the integral unwinds from the clamp at once
    assert law.xi(0.1, -0.2, 0.2, 0.0, 1.0, 1.0, ZERO) == pytest.approx((-0.03, 0.03))


def test_pid_feedforward_and_a_repeated_tick() -> None:
    ref = RefPoint(0.0, 0.0, 0.0, 0.0, 0.7, -0.3)
    on = PidLaw(PidParams(kp=0.0, ki=0.0, kd=0.0, feedforward=True))
    off = PidLaw(PidParams(kp=0.0, ki=0.0, kd=0.0, feedforward=False))
    assert on.xi(0.01, 0.0, 0.0, 0.0, 1.0, 1.0, ref) == (0.7, -0.3)
    assert off.xi(0.01, 0.0, 0.0, 0.0, 1.0, 1.0, ref) == (0.0, 0.0)
    # dt = 0 (a repeated tick time): neither the derivative nor the integral moves
    law = _pid(ki=1.0, kd=1.0, tau_d=0.0)
    law.xi(0.01, 0.0, 0.0, 0.0, 1.0, 1.0, ZERO)
    assert law.xi(0.0, 0.5, 0.5, 0.0, 1.0, 1.0, ZERO) == (0.0, 0.0)


def test_pid_default_gains_together() -> None:
    """Defaults kp 9, ki 2, kd 5, tau_d 20 ms, feedforward: one tick after a step."""
    law = PidLaw(PidParams())
    ref = RefPoint(0.0, 0.0, 0.0, 0.0, 1.0, 2.0)
    law.xi(0.01, 0.1, 0.2, 0.0, 1.0, 1.0, ref)
    xi1, xi2 = law.xi(0.01, 0.13, 0.14, 0.0, 1.0, 1.0, ref)
    # x: e 0.1 -> 0.13, de/dt 3, filtered 1; integral 0.0013
    # y: e 0.2 -> 0.14, de/dt -6, filtered -2; integral 0.0014
    assert xi1 == pytest.approx(1.0 - 9 * 0.13 - 2 * 0.0013 - 5 * 1.0, rel=1e-12)
    assert xi2 == pytest.approx(2.0 - 9 * 0.14 - 2 * 0.0014 - 5 * -2.0, rel=1e-12)
    law.reset()
    # after a reset the first tick again has no derivative and no integral
    assert law.xi(0.01, 0.13, 0.14, 0.0, 1.0, 1.0, ref) == pytest.approx(
        (1.0 - 9 * 0.13, 2.0 - 9 * 0.14), rel=1e-12
    )


def test_dfl_inverse_flags_a_non_finite_f_alone() -> None:
    # p3 = p4: f = 0.8 (xi1 + xi2) overflows, omega = 0.8 (xi2 - xi1) / zeta = 0 is fine
    assert dfl_inverse(1.5e308, 1.5e308, 0.8, 0.8, 1.0, Limits()) == (0.0, 0.0, True)
