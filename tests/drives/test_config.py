"""The [drives] table: defaults per protocol, overrides, errors that name the field."""

from __future__ import annotations

import pytest

from hilbridge.core.params import ParameterError
from hilbridge.drives.base import drives_class
from hilbridge.drives.config import DrivesConfig


def test_defaults_per_protocol() -> None:
    c = DrivesConfig(protocol="cia402")
    assert [a.node_id for _, _, a in c.axes()] == list(range(1, 9))
    o = DrivesConfig(protocol="odrive")
    assert [a.node_id for _, _, a in o.axes()] == list(range(0x10, 0x18))
    assert o.wheels[0].traction.scaling.speed_unit == "rev/s"
    assert c.axes()[3][:2] == ("FR", "steering")


def test_from_table_overrides() -> None:
    c = DrivesConfig.from_table(
        {
            "protocol": "cia402",
            "consumer_ms": 200,
            "FR": {"steering": {"node_id": 44, "offset": 1000.0, "direction": -1}},
            "startup": {"retries": 5},
        }
    )
    assert c.wheels[1].steering.node_id == 44 and c.wheels[1].steering.scaling.direction == -1
    assert c.wheels[1].traction.node_id == 3 and c.startup.retries == 5
    assert DrivesConfig.from_table({}, protocol="odrive").protocol == "odrive"


@pytest.mark.parametrize(
    ("table", "field"),
    [
        ({"protocol": "ethercat"}, "drives.protocol"),
        ({"bogus": 1}, "drives.bogus"),
        ({"protocol": "cia402", "FL": {"traction": {"node_id": 0}}}, "drives.FL.traction.node_id"),
        ({"protocol": "odrive", "RR": {"steering": {"node_id": 64}}}, "drives.RR.steering.node_id"),
        ({"FL": {"traction": {"gear": 3}}}, "drives.FL.traction.gear"),
        ({"FL": {"traction": {"gear_ratio": -3}}}, "drives.FL.traction.gear_ratio"),
        ({"FL": {"wheel": {}}}, "drives.FL.wheel"),
        ({"consumer_ms": 40}, "drives.consumer_ms"),  # not above the master heartbeat
        ({"heartbeat_loss_ms": 50}, "drives.heartbeat_loss_ms"),
        ({"startup": {"boot_timeout": -1}}, "drives.startup.boot_timeout"),
        ({"startup": {"x": 1}}, "drives.startup.x"),
        ({"master_node_id": 128}, "drives.master_node_id"),
        ({"cyclic": "yes"}, "drives.cyclic"),
    ],
)
def test_bad_table_names_the_field(table: dict[str, object], field: str) -> None:
    with pytest.raises(ParameterError) as info:
        DrivesConfig.from_table(table)
    assert str(info.value).startswith(field)


def test_registry() -> None:
    assert drives_class("odrive").name == "odrive"
    with pytest.raises(ValueError, match="unknown protocol 'can-open'"):
        drives_class("can-open")
