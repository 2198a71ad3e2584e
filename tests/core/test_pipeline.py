"""ControllerCore: finite, limited outputs for any finite input; determinism; coast/stop."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from hilbridge.core.params import (
    ControllerParams,
    Limits,
    ObserverParams,
    PrefilterParams,
    TrajectorySpec,
)
from hilbridge.core.pipeline import ControllerCore, TickOutput

LIM = Limits(wheel_speed_max=3.0, steer_angle_max=1.2, steer_rate_max=5.0, omega_max=2.0)

coord = st.one_of(
    st.floats(-50.0, 50.0),
    st.floats(allow_nan=False, allow_infinity=False),  # anything finite, incl. 1e308
    st.sampled_from([math.nan, math.inf, -math.inf]),
)
gaps = st.sampled_from([0.01, 0.01, 0.01, 0.02, 0.0, 0.5, 1e-9, 3.0])
actions = st.sampled_from(["step", "step", "step", "step", "coast", "stop"])


def _check(out: TickOutput, prev_angles: list[float], dt: float, lim: Limits) -> None:
    fields = [out.t, out.v, out.omega, out.x_f, out.y_f, out.p3_hat, out.p4_hat, out.e_x, out.e_y]
    assert all(math.isfinite(v) for v in fields), out
    assert abs(out.omega) <= lim.omega_max
    assert 0.0 <= out.v <= lim.zeta_max
    step = lim.steer_rate_max * dt + 1e-12
    for w, a0 in zip(out.wheels, prev_angles, strict=True):
        assert math.isfinite(w.speed) and math.isfinite(w.angle)
        assert abs(w.speed) <= lim.wheel_speed_max + 1e-12
        assert abs(w.angle) <= lim.steer_angle_max + 1e-12
        assert abs(w.angle - a0) <= step


@settings(max_examples=60, deadline=None)
@given(
    controller=st.sampled_from(["smc", "dfl", "pid"]),
    prefilter=st.sampled_from(["motion", "cv", "none"]),
    form=st.sampled_from(["corrected", "literal"]),
    seq=st.lists(st.tuples(actions, gaps, coord, coord), min_size=1, max_size=60),
)
def test_outputs_finite_and_within_limits_for_any_input(
    controller: str, prefilter: str, form: str, seq: list[tuple[str, float, float, float]]
) -> None:
    p = ControllerParams(
        controller=controller,
        limits=LIM,
        prefilter=PrefilterParams(model=prefilter),
        observer=ObserverParams(form=form),
    )
    core = ControllerCore(p)
    t = 0.0
    dt = 0.01  # time since the previous call (the nominal period before the first)
    angles = [0.0] * 4
    for action, gap, x, y in seq:
        if action == "step":
            out = core.step(t, x, y)
        elif action == "coast":
            out = core.coast(t)
        else:
            out = core.stop(t)
            assert all(w.speed == 0.0 for w in out.wheels)
            assert [w.angle for w in out.wheels] == angles  # steering held
        _check(out, angles, dt, LIM)
        angles = [w.angle for w in out.wheels]
        t += gap
        dt = gap


def _trace(core: ControllerCore, n: int = 300) -> list[TickOutput]:
    outs = []
    x, y = 3.0, 1.0
    for k in range(n):
        out = core.step(k * 0.01, x, y) if k % 17 else core.coast(k * 0.01)
        outs.append(out)
        x += 0.01 * out.v * out.p4_hat
        y += 0.01 * out.v * out.p3_hat
    return outs


def test_same_inputs_bit_identical_outputs_and_reset() -> None:
    a = ControllerCore(ControllerParams())
    b = ControllerCore(ControllerParams())
    ta, tb = _trace(a), _trace(b)
    assert ta == tb  # dataclass equality: every float identical
    a.reset()
    assert _trace(a) == ta


def test_non_finite_measurement_is_counted_and_coasted() -> None:
    core = ControllerCore(ControllerParams())
    core.step(0.0, 3.0, 1.0)
    out = core.step(0.01, math.nan, 1.0)
    assert core.rejected_inputs == 1 and core.coasts == 1
    assert math.isfinite(out.x_f)
    core.step(0.02, 1e300, 0.0)
    assert core.rejected_inputs == 2


def test_before_first_measurement_wheels_stand_still() -> None:
    core = ControllerCore(ControllerParams())
    for out in (core.coast(0.0), core.stop(0.0)):
        assert out.v == 0.0 and all(w.speed == 0.0 for w in out.wheels)


def test_first_tick_starts_compensator_at_zeta0() -> None:
    core = ControllerCore(ControllerParams())
    out = core.step(0.0, 3.0, 1.0)
    assert out.v == math.sqrt(10.0)
    assert (out.p3_hat, out.p4_hat) == (0.0, 1.0)
    assert (out.e_x, out.e_y) == (3.0, -1.0)  # reference at t=0 is (0, 2)


def test_stop_holds_model_still_then_resumes() -> None:
    # the stop model of on_stop="catch_up" (a standstill); "hold" brakes the model instead:
    # tests/core/test_pipeline_hold.py
    core = ControllerCore(
        ControllerParams(
            prefilter=PrefilterParams(model="none"),
            trajectory=TrajectorySpec(on_stop="catch_up"),
        )
    )
    for k in range(50):
        core.step(k * 0.01, 3.0 + 0.01 * k, 1.0)
    before = core.step(0.5, 3.5, 1.0)
    stopped = core.stop(0.51)
    assert [w.angle for w in stopped.wheels] == [w.angle for w in before.wheels]
    assert stopped.v == 0.0 and stopped.omega == 0.0
    # the model knows the robot stood still: the same position again is no innovation
    again = core.step(0.52, stopped.x_f, stopped.y_f)
    assert (again.p3_hat, again.p4_hat) == (stopped.p3_hat, stopped.p4_hat)
    assert again.v > 0.0  # tracking resumes (zeta kept >= zeta_min)
    assert core.stops == 1


def test_tick_output_is_an_ordinary_frozen_record() -> None:
    """The tick builds its records without the dataclass __init__: still equal, frozen."""
    import dataclasses

    import pytest

    from hilbridge.core.params import ControllerParams
    from hilbridge.core.pipeline import ControllerCore, TickOutput, WheelSetpoint

    core = ControllerCore(ControllerParams())
    core.step(0.0, 3.0, 1.0)
    out = core.step(0.01, 3.01, 1.0)
    fields = {f.name: getattr(out, f.name) for f in dataclasses.fields(TickOutput)}
    rebuilt = TickOutput(**fields)
    assert out == rebuilt and hash(out) == hash(rebuilt) and repr(out) == repr(rebuilt)
    w = out.wheels[0]
    assert w == WheelSetpoint(w.speed, w.angle) and hash(w) == hash(WheelSetpoint(w.speed, w.angle))
    assert dataclasses.asdict(out)["wheels"][0] == {"speed": w.speed, "angle": w.angle}
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.v = 0.0  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        w.speed = 0.0  # type: ignore[misc]


def _closed_loop(extra: str | None, n: int = 200, at: int = 50) -> list[TickOutput]:
    """Noise-free closed loop; at tick ``at`` also call ``extra`` at the same time stamp."""
    from hilbridge.core.plant import Unicycle, UnicycleState

    core = ControllerCore(ControllerParams())
    state, plant, outs = UnicycleState(3.0, 1.0, math.pi / 4), Unicycle(), []
    for k in range(n):
        t = k * 0.01
        out = core.step(t, state.x, state.y)
        if k == at and extra == "step":
            assert core.step(t, state.x, state.y) == out  # nothing new: the same tick again
        elif k == at and extra == "coast":
            core.coast(t)
        outs.append(out)
        state = plant.step(state, out.v, out.omega, 0.01, 10)
    return outs


def test_repeated_time_stamp_keeps_the_state() -> None:
    """No time passed: the observer keeps its last correction (was: reverted to the prediction)."""
    ref = _closed_loop(None)
    assert _closed_loop("step") == ref
    assert _closed_loop("coast") == ref


def test_stop_at_the_last_tick_time_keeps_the_last_correction() -> None:
    """The node stops at the time of its last tick; the measurement of that tick must stay in
    the model, so a robot standing where it was last measured is no innovation."""
    # (the standstill stop model of on_stop="catch_up"; "hold" brakes the model)
    core = ControllerCore(
        ControllerParams(
            prefilter=PrefilterParams(model="none"),
            trajectory=TrajectorySpec(on_stop="catch_up"),
        )
    )
    x = y = 0.0
    for k in range(51):
        x, y = 3.0 + 0.02 * k, 1.0 + 0.001 * k * k  # not what the model predicts
        last = core.step(k * 0.01, x, y)
    stopped = core.stop(0.5)  # same time as the last tick
    assert (stopped.p3_hat, stopped.p4_hat) == (last.p3_hat, last.p4_hat)
    core.stop(0.51)
    again = core.step(0.52, x, y)
    assert (again.p3_hat, again.p4_hat) == (last.p3_hat, last.p4_hat)
