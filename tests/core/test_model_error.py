"""Plant model error parameters: zero by default, validated, loaded from the config."""

from __future__ import annotations

import math

import pytest

from hilbridge.config import Config, ConfigError, apply_overrides
from hilbridge.core.drive import DriveParams
from hilbridge.core.model_error import ModelError
from hilbridge.core.params import Geometry, ParameterError
from hilbridge.core.plant import UnicycleState, WheeledPlant

# ----------------------------------------------------------------------------- validation


def test_defaults_are_zero_and_inactive() -> None:
    me = ModelError()
    assert not me.active and not me.drives_differ
    assert me.sensor_period(0.01) == 0.01
    d = DriveParams()
    assert me.drive_params(d, 2) is d


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"wheel_radius_error": (0.0, 0.6, 0.0, 0.0)}, "model_error.wheel_radius_error"),
        ({"wheel_radius_error": (0.0, 0.0, 0.0)}, "model_error.wheel_radius_error"),
        ({"steer_offset": (0.0, math.nan, 0.0, 0.0)}, "model_error.steer_offset"),
        ({"drive_tau_error": (-1.0, 0.0, 0.0, 0.0)}, "model_error.drive_tau_error"),
        ({"drive_accel_error": "fast"}, "model_error.drive_accel_error"),
        ({"slip_ratio": 0.95}, "model_error.slip_ratio"),
        ({"slip_accel": -0.1}, "model_error.slip_accel"),
        ({"latency": 1.5}, "model_error.latency"),
        ({"sensor_rate_error": 0.6}, "model_error.sensor_rate_error"),
        ({"latency": True}, "model_error.latency"),
    ],
)
def test_bad_values_name_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ParameterError) as exc:
        ModelError(**kwargs)  # type: ignore[arg-type]
    assert exc.value.field == field
    assert str(exc.value).startswith(field + ":")


def test_config_section_loads_validates_and_suggests() -> None:
    cfg = apply_overrides(
        Config(), **{"model_error.steer_offset": [0.01, 0, 0, -0.01], "model_error.latency": 0.02}
    )
    assert cfg.model_error.steer_offset == (0.01, 0.0, 0.0, -0.01)
    assert cfg.model_error.latency == 0.02 and cfg.model_error.active
    with pytest.raises(ConfigError, match=r"^model_error\.latency: must be in"):
        apply_overrides(Config(), **{"model_error.latency": -1})
    with pytest.raises(ConfigError, match="did you mean latency"):
        apply_overrides(Config(), **{"model_error.latncy": 0.1})
    with pytest.raises(ConfigError, match=r"^model_error\.wheel_radius_error: expected an array"):
        apply_overrides(Config(), **{"model_error.wheel_radius_error": 0.01})


def test_per_wheel_drive_parameters() -> None:
    me = ModelError(
        drive_tau_error=(1.0, 0.0, 0.0, -0.5),
        drive_accel_error=(0.0, -0.5, 0.0, 0.0),
        drive_speed_error=(0.0, 0.0, 0.2, 0.0),
    )
    d = DriveParams(tau_speed=0.1, accel_max=4.0, speed_max=5.0)
    p = [me.drive_params(d, i) for i in range(4)]
    assert [q.tau_speed for q in p] == pytest.approx([0.2, 0.1, 0.1, 0.05])
    assert [q.accel_max for q in p] == pytest.approx([4.0, 2.0, 4.0, 4.0])
    assert [q.speed_max for q in p] == pytest.approx([5.0, 5.0, 6.0, 5.0])
    plant = WheeledPlant(d, me, Geometry(), UnicycleState(0.0, 0.0, 0.0), 0.01)
    assert [u.params.tau_speed for u in plant.drives] == pytest.approx([0.2, 0.1, 0.1, 0.05])
