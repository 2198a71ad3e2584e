"""The [drives] table: defaults per protocol, overrides, errors that name the field."""

from __future__ import annotations

import dataclasses

import pytest

from hilbridge.config import (
    Config,
    ConfigError,
    default_toml,
    from_mapping,
    to_mapping,
    upgrade_recorded,
)
from hilbridge.drives.base import drives_class
from hilbridge.drives.config import AxisConfig, DrivesConfig, WheelConfig
from hilbridge.drives.units import AxisScaling


def test_defaults_per_protocol() -> None:
    c = DrivesConfig(protocol="cia402")
    assert [a.node_id for _, _, a in c.axes()] == list(range(1, 9))
    # 0x60FF in the drive's velocity units: increments/s without a factor group (changed from
    # rpm, which stays an option for hub drives that take rpm)
    assert c.axes()[0][2].scaling.speed_unit == "counts/s"
    o = DrivesConfig(protocol="odrive")
    assert [a.node_id for _, _, a in o.axes()] == list(range(0x10, 0x18))
    assert o.axes()[0][2].scaling.speed_unit == "rev/s"
    assert o.axes()[1][2].scaling.position_unit == "rev"
    assert c.axes()[3][:2] == ("FR", "steering")
    # changing the protocol alone changes the layout (node ID 0 and unit auto resolve late)
    assert dataclasses.replace(c, protocol="odrive").axes() == o.axes()


def test_from_the_config_file_table() -> None:
    c = from_mapping(
        Config,
        {
            "drives": {
                "protocol": "cia402",
                "consumer_ms": 200,
                "FR": {"steering": {"node_id": 44, "scaling": {"offset": 1000.0, "direction": -1}}},
                "startup": {"retries": 5},
            }
        },
    ).drives
    axes = {(u, k): a for u, k, a in c.axes()}
    assert axes["FR", "steering"].node_id == 44 and axes["FR", "steering"].scaling.direction == -1
    assert axes["FR", "traction"].node_id == 3 and c.startup.retries == 5
    assert c.consumer_ms == 200


def test_default_toml_round_trips_with_drives() -> None:
    import tomllib

    text = default_toml()
    assert "[drives.FL.traction.scaling]" in text
    assert from_mapping(Config, tomllib.loads(text)) == Config()


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ({"protocol": "ethercat"}, "drives.protocol"),
        ({"bogus": 1}, "drives.bogus"),
        (
            {"protocol": "cia402", "FL": {"traction": {"node_id": 200}}},
            "drives.FL.traction.node_id",
        ),
        ({"protocol": "odrive", "RR": {"steering": {"node_id": 64}}}, "drives.RR.steering.node_id"),
        ({"protocol": "cia402", "RR": {"steering": {"node_id": 1}}}, "drives.RR.steering.node_id"),
        ({"FL": {"traction": {"scaling": {"gear": 3}}}}, "drives.FL.traction.scaling.gear"),
        (
            {"FL": {"traction": {"scaling": {"gear_ratio": -3}}}},
            "drives.FL.traction.scaling.gear_ratio",
        ),
        (
            {"protocol": "odrive", "FL": {"traction": {"scaling": {"speed_unit": "rpm"}}}},
            "drives.FL.traction.scaling.speed_unit",
        ),
        (
            {"protocol": "cia402", "RL": {"steering": {"scaling": {"position_unit": "rev"}}}},
            "drives.RL.steering.scaling.position_unit",
        ),
        ({"FL": {"wheel": {}}}, "drives.FL.wheel"),
        ({"consumer_ms": 40}, "drives.consumer_ms"),  # not above the master heartbeat
        ({"heartbeat_loss_ms": 50}, "drives.heartbeat_loss_ms"),
        ({"startup": {"boot_timeout": -1}}, "drives.startup.boot_timeout"),
        ({"master_node_id": 128}, "drives.master_node_id"),
        ({"cyclic": "yes"}, "drives.cyclic"),
    ],
)
def test_bad_table_names_the_field(table: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        from_mapping(Config, {"drives": table})
    assert str(info.value).startswith(field), str(info.value)


def test_registry() -> None:
    assert drives_class("odrive").name == "odrive" and drives_class("cia402").name == "cia402"
    with pytest.raises(ValueError, match="unknown protocol 'can-open'"):
        drives_class("can-open")


def test_ramps_are_wheel_units_written_in_each_axis_unit() -> None:
    """accel / decel / quick_stop_decel: m/s^2 (traction), rad/s^2 (steering), by hand."""
    c = DrivesConfig(protocol="cia402", accel=6.0, decel=4.0, quick_stop_decel=10.0)
    (_, _, trac), (_, _, steer) = c.axes()[:2]
    # traction: gear 10, radius 0.1 m, 4096 counts: 1 m/s = 10 / (2 pi 0.1) motor rev/s
    # = 15.9155 rev/s = 65189.9 counts/s; 6 m/s^2 = 391139.2 counts/s^2
    assert c.ramps(trac, "traction") == (391139, 260759, 651899)
    # steering: gear 50, 4096 counts: 1 rad = 50 / (2 pi) rev = 32594.9 counts
    assert c.ramps(steer, "steering") == (195570, 130380, 325949)
    # the same physical ramp in rpm: 1 m/s = 954.93 rpm; 6 m/s^2 = 5729.6 rpm/s
    rpm = DrivesConfig(
        protocol="cia402",
        FL=WheelConfig(
            traction=AxisConfig(0, AxisScaling(gear_ratio=10.0, wheel_radius=0.1, speed_unit="rpm"))
        ),
    )
    assert rpm.ramps(rpm.axes()[0][2], "traction") == (5730, 5730, 9549)
    # direction does not flip a ramp
    rev = dataclasses.replace(trac.scaling, direction=-1)
    assert c.ramps(AxisConfig(1, rev), "traction") == c.ramps(trac, "traction")


@pytest.mark.parametrize(
    ("field", "value"), [("quick_stop_decel", 1e9), ("accel", 1e-9), ("decel", 1e300)]
)
def test_a_ramp_outside_unsigned32_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ConfigError, match=rf"drives\.{field}"):
        from_mapping(Config, {"drives": {"protocol": "cia402", field: value}})
    DrivesConfig(protocol="odrive", **{field: value})  # ODrive has no such objects


def test_rpm_is_an_option_and_what_older_recordings_ran() -> None:
    c = from_mapping(Config, {"drives": {"protocol": "cia402", "cia402_speed_unit": "rpm"}})
    assert {a.scaling.speed_unit for _, k, a in c.drives.axes() if k == "traction"} == {"rpm"}
    with pytest.raises(ConfigError, match=r"drives\.cia402_speed_unit"):
        from_mapping(Config, {"drives": {"cia402_speed_unit": "rev/s"}})
    # a sidecar from before the key (CiA 402 traction was in rpm then) re-runs in rpm
    table = to_mapping(Config())
    table["drives"]["protocol"] = "cia402"
    del table["drives"]["cia402_speed_unit"]
    upgraded, notes = upgrade_recorded(table)
    assert upgraded["drives"]["cia402_speed_unit"] == "rpm"
    assert notes == (
        "config.drives.cia402_speed_unit = 'rpm' added: recorded before the setting existed, "
        "and that is what the run did",
    )
    old = from_mapping(Config, upgraded, "config").drives
    assert old.axes()[0][2].scaling.speed_unit == "rpm"
    assert Config().drives.cia402_speed_unit == "counts/s"  # not the default
