"""Unit mapping: a worked example by hand, hypothesis round trips, saturation, validation."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hilbridge.core.params import ParameterError
from hilbridge.drives.units import AxisScaling


def test_encoder_count_and_gear_example_by_hand() -> None:
    # wheel of circumference 1 m (r = 0.5/pi), gear 16:1, 4096-count encoder:
    # 1 m/s = 1 wheel rev/s = 16 motor rev/s = 960 rpm = 16 * 4096 = 65536 counts/s
    r = 0.5 / math.pi
    rpm = AxisScaling(gear_ratio=16, counts_per_rev=4096, wheel_radius=r, speed_unit="rpm")
    cps = AxisScaling(gear_ratio=16, counts_per_rev=4096, wheel_radius=r, speed_unit="counts/s")
    rps = AxisScaling(gear_ratio=16, wheel_radius=r, speed_unit="rev/s")
    assert rpm.speed_to_raw(1.0).raw == 960.0
    assert cps.speed_to_raw(1.0).raw == 65536.0
    assert rps.speed_to_raw(1.0).raw == pytest.approx(16.0, rel=1e-12)
    assert cps.speed_to_raw(-0.25).raw == -16384.0  # reverse: a quarter of it, negative
    # mounted the other way round: the same wheel speed is the opposite motor speed
    flipped = AxisScaling(
        gear_ratio=16, counts_per_rev=4096, wheel_radius=r, direction=-1, speed_unit="rpm"
    )
    assert flipped.speed_to_raw(1.0).raw == -960.0
    # an unresolved "auto" maps as CiA 402's default, counts/s
    auto = AxisScaling(gear_ratio=16, counts_per_rev=4096, wheel_radius=r, direction=-1)
    assert auto.speed_to_raw(1.0).raw == -65536.0
    # steering: gear 100:1, 4096 counts/rev, straight ahead at 1000 counts, mounted reversed;
    # +90 deg = 1/4 steering rev = 25 motor rev = 102400 counts -> 1000 - 102400
    st_ = AxisScaling(
        gear_ratio=100,
        counts_per_rev=4096,
        direction=-1,
        offset=1000,
        angle_min=-math.pi / 2,
        angle_max=math.pi / 2,
    )
    assert st_.angle_to_raw(math.pi / 2).raw == 1000 - 102400
    assert st_.angle_to_raw(0.0).raw == 1000
    assert st_.raw_to_angle(1000 - 102400) == pytest.approx(math.pi / 2, rel=1e-12)
    # feedback: 480 rpm is half a wheel rev/s on a 1 m circumference: 0.5 m/s
    assert rpm.raw_to_speed(480) == pytest.approx(0.5, rel=1e-12)


def test_saturation_like_the_codec() -> None:
    s = AxisScaling(angle_min=-1.0, angle_max=0.5)
    m = s.angle_to_raw(2.0)
    assert m.saturated and m.raw == s.angle_to_raw(0.5).raw
    assert not s.angle_to_raw(0.5).saturated
    assert s.angle_to_raw(-3.0).raw == s.angle_to_raw(-1.0).raw
    for bad in (math.nan, math.inf, -math.inf):
        assert s.speed_to_raw(bad).raw == 0.0 and s.speed_to_raw(bad).saturated
        assert s.angle_to_raw(bad).raw == s.offset and s.angle_to_raw(bad).saturated
    huge = AxisScaling(counts_per_rev=1e9, speed_unit="counts/s", wheel_radius=0.01)
    assert huge.speed_to_raw(1e6).raw == 2**31 - 1 and huge.speed_to_raw(1e6).saturated
    assert huge.speed_to_raw(-1e6).raw == -(2**31)
    f = AxisScaling(speed_unit="rev/s", wheel_radius=1e-300)
    assert f.speed_to_raw(1e300).saturated and math.isfinite(f.speed_to_raw(1e300).raw)
    assert math.isnan(s.raw_to_speed(math.nan)) and math.isnan(s.raw_to_angle(math.inf))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"gear_ratio": 0}, "scaling.gear_ratio"),
        ({"gear_ratio": math.nan}, "scaling.gear_ratio"),
        ({"counts_per_rev": -1}, "scaling.counts_per_rev"),
        ({"wheel_radius": "0.1"}, "scaling.wheel_radius"),
        ({"direction": 0}, "scaling.direction"),
        ({"direction": True}, "scaling.direction"),
        ({"speed_unit": "m/s"}, "scaling.speed_unit"),
        ({"position_unit": "deg"}, "scaling.position_unit"),
        ({"angle_min": 1.0, "angle_max": 1.0}, "scaling.angle_max"),
        ({"offset": math.inf}, "scaling.offset"),
    ],
)
def test_bad_scaling_names_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ParameterError) as info:
        AxisScaling(**kwargs)  # type: ignore[arg-type]
    assert str(info.value).startswith(field)


scalings = st.builds(
    AxisScaling,
    gear_ratio=st.floats(0.1, 200),
    counts_per_rev=st.sampled_from([1.0, 500.0, 2048.0, 4096.0, 10000.0, 131072.0]),
    direction=st.sampled_from([1, -1]),
    wheel_radius=st.floats(0.02, 0.5),
    speed_unit=st.sampled_from(["rpm", "counts/s", "rev/s"]),
    position_unit=st.sampled_from(["counts", "rev"]),
    offset=st.floats(-1e5, 1e5).map(round).map(float),
)


@settings(max_examples=300)
@given(s=scalings, v=st.floats(-5.0, 5.0))
def test_speed_round_trip(s: AxisScaling, v: float) -> None:
    m = s.speed_to_raw(v)
    assert not m.saturated
    back = s.raw_to_speed(m.raw)
    # an integer unit loses at most half a raw unit
    tol = 0.5 / abs(s.speed_factor) if s.speed_is_int else 1e-9 * max(1.0, abs(v))
    assert abs(back - v) <= tol + 1e-12


@settings(max_examples=300)
@given(s=scalings, delta=st.floats(-1.6, 1.6))
def test_angle_round_trip_and_sign(s: AxisScaling, delta: float) -> None:
    m = s.angle_to_raw(delta)
    assert not m.saturated
    tol = 0.5 / abs(s.position_factor) if s.position_is_int else 1e-9
    assert abs(s.raw_to_angle(m.raw) - delta) <= tol + 1e-9
    # direction: the raw position moves with the angle times the direction
    if abs(delta) * abs(s.position_factor) > 1:
        assert math.copysign(1, (m.raw - s.offset) * s.direction) == math.copysign(1, delta)


@settings(max_examples=200)
@given(s=scalings, x=st.floats(allow_nan=True, allow_infinity=True))
def test_any_input_gives_a_finite_raw_in_range(s: AxisScaling, x: float) -> None:
    v, a = s.speed_to_raw(x), s.angle_to_raw(x)
    assert math.isfinite(v.raw) and math.isfinite(a.raw)
    if s.speed_is_int:
        assert v.raw.is_integer() and -(2**31) <= v.raw <= 2**31 - 1
    if s.position_is_int:
        assert a.raw.is_integer() and -(2**31) <= a.raw <= 2**31 - 1
    if math.isfinite(x):
        # within the software limits, up to the rounding to whole counts
        slack = 0.5 / abs(s.position_factor) if s.position_is_int else 1e-9
        assert s.angle_min - slack <= s.raw_to_angle(a.raw) <= s.angle_max + slack


def test_bad_scaling_messages() -> None:
    for kwargs, text in [
        ({"gear_ratio": 0}, "scaling.gear_ratio: must be a positive finite number, got 0"),
        ({"offset": math.inf}, "scaling.offset: must be a finite number, got inf"),
        ({"wheel_radius": "0.1"}, "scaling.wheel_radius: must be a number, got '0.1'"),
    ]:
        with pytest.raises(ParameterError) as info:
            AxisScaling(**kwargs)  # type: ignore[arg-type]
        assert str(info.value) == text


_F32 = 3.4028234663852886e38  # float32's largest finite value


@pytest.mark.parametrize(
    ("unit", "offset", "raw", "saturated"),
    [
        # the integer range's own limits are sent as they are; beyond them, saturated
        ("counts", -(2.0**31), -(2.0**31), False),
        ("counts", 2.0**31 - 1, 2.0**31 - 1, False),
        ("counts", -(2.0**31) - 1, -(2.0**31), True),
        ("counts", 2.0**31, 2.0**31 - 1, True),
        ("counts", 1000.4, 1000.0, False),  # whole counts
        # float32 turns: its largest finite value is sent; beyond it, saturated
        ("rev", _F32, _F32, False),
        ("rev", -_F32, -_F32, False),
        ("rev", 3.5e38, _F32, True),
        ("rev", -3.5e38, -_F32, True),
    ],
)
def test_raw_range_limits_are_inclusive(
    unit: str, offset: float, raw: float, saturated: bool
) -> None:
    """Straight ahead maps to the offset itself: the raw range's edges, exactly."""
    s = AxisScaling(position_unit=unit, offset=offset)  # type: ignore[arg-type]
    m = s.angle_to_raw(0.0)
    assert (m.raw, m.saturated) == (raw, saturated)
    # a non-finite angle maps to the same safe raw value, reported
    bad = s.angle_to_raw(math.nan)
    assert (bad.raw, bad.saturated) == (raw, True)


def test_integer_saturation_is_reported_on_both_sides() -> None:
    huge = AxisScaling(counts_per_rev=1e9, speed_unit="counts/s", wheel_radius=0.01)
    for v, raw in ((1e6, 2**31 - 1), (-1e6, -(2**31))):
        m = huge.speed_to_raw(v)
        assert (m.raw, m.saturated) == (raw, True)


@pytest.mark.parametrize(
    ("kwargs", "text"),
    [
        ({"wheel_radius": 0.0}, "scaling.wheel_radius: must be a positive finite number, got 0.0"),
        ({"counts_per_rev": 0}, "scaling.counts_per_rev: must be a positive finite number, got 0"),
        ({"angle_min": math.nan}, "scaling.angle_min: must be a finite number, got nan"),
        ({"angle_max": -math.inf}, "scaling.angle_max: must be a finite number, got -inf"),
        ({"direction": 2}, "scaling.direction: must be 1 or -1, got 2"),
        (
            {"speed_unit": "m/s"},
            "scaling.speed_unit: must be auto, rpm, counts/s or rev/s, got 'm/s'",
        ),
        ({"position_unit": "deg"}, "scaling.position_unit: must be auto, counts or rev, got 'deg'"),
        (
            {"angle_min": 0.5, "angle_max": -0.5},
            "scaling.angle_max: must be > angle_min (0.5), got -0.5",
        ),
    ],
)
def test_each_field_is_checked_with_its_message(kwargs: dict[str, object], text: str) -> None:
    with pytest.raises(ParameterError) as info:
        AxisScaling(**kwargs)  # type: ignore[arg-type]
    assert str(info.value) == text
