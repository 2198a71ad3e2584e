"""The [drives] table: defaults per protocol, overrides, errors that name the field."""

from __future__ import annotations

import dataclasses

import pytest

from hilbridge.config import Config, ConfigError, default_toml, from_mapping
from hilbridge.drives.base import drives_class
from hilbridge.drives.config import DrivesConfig


def test_defaults_per_protocol() -> None:
    c = DrivesConfig(protocol="cia402")
    assert [a.node_id for _, _, a in c.axes()] == list(range(1, 9))
    assert c.axes()[0][2].scaling.speed_unit == "rpm"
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
