"""TOML configuration: defaults round-trip, errors name the field, overrides, real-time knobs."""

from __future__ import annotations

import argparse
import dataclasses
import enum
import tomllib
from pathlib import Path
from typing import Any, Literal

import pytest

from hilbridge import config as cfgmod
from hilbridge.config import (
    RETIRED_KEYS,
    BusParams,
    Config,
    ConfigError,
    add_config_arguments,
    apply_overrides,
    config_from_args,
    default_toml,
    from_mapping,
    load_config,
    parse_override,
    to_mapping,
    upgrade_recorded,
)
from hilbridge.core.params import ParameterError


def _write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _error(tmp_path: Path, text: str) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_config(_write(tmp_path, text))
    return info.value


def _leaf_paths(obj: object, prefix: str = "") -> list[str]:
    out = []
    for f in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        path = f"{prefix}.{f.name}" if prefix else f.name
        if dataclasses.is_dataclass(value):
            out += _leaf_paths(value, path)
        else:
            out.append(path)
    return out


def test_default_toml_loads_back_to_the_defaults(tmp_path: Path) -> None:
    text = default_toml()
    assert from_mapping(Config, tomllib.loads(text)) == Config()
    assert load_config(_write(tmp_path, text)) == Config()
    assert load_config(None) == Config()


def test_default_toml_lists_every_field_with_its_default() -> None:
    table = tomllib.loads(default_toml())
    defaults = Config()
    for path in _leaf_paths(defaults):
        node: Any = table
        value: Any = defaults
        for part in path.split("."):
            node = node[part]  # KeyError names a field missing from the default file
            value = getattr(value, part)
        assert node == cfgmod._plain(value), path


def test_default_toml_carries_field_docs() -> None:
    text = " ".join(default_toml().replace("\n# ", " ").split())  # undo comment wrapping
    # a numpydoc Attributes entry of core params, and one of ours
    assert "Wheelbase, front to rear axle (m)" in text
    assert "SCHED_FIFO priority 1..99" in text
    assert '(one of "auto", "realtime", "lockstep")' in text
    assert "[controller.observer]" in text


def test_non_default_config_round_trips(tmp_path: Path) -> None:
    cfg = apply_overrides(
        Config(),
        **{
            "controller.rate_hz": 50,
            "controller.observer.l_o": 1.5,
            "bus.interface": "socketcan",
            "bus.channel": "can0",
            "timing.cpu_affinity": [1],
            "noise.kind": "fast",
        },
    )
    assert load_config(_write(tmp_path, default_toml(cfg))) == cfg


def test_empty_file_and_partial_tables_take_defaults(tmp_path: Path) -> None:
    assert load_config(_write(tmp_path, "")) == Config()
    cfg = load_config(_write(tmp_path, "[controller.smc]\nk1 = 4\n"))
    assert cfg.controller.smc.k1 == 4.0 and isinstance(cfg.controller.smc.k1, float)
    assert cfg.controller.smc.k2 == Config().controller.smc.k2
    assert cfg.controller.observer == Config().controller.observer


def test_unknown_key_names_path_and_suggests(tmp_path: Path) -> None:
    err = _error(tmp_path, "[controller.observer]\nl_oo = 1.2\n")
    assert err.field == "controller.observer.l_oo"
    assert "unknown key; did you mean l_o?" in str(err)
    assert str(err).startswith(str(tmp_path / "c.toml") + ": controller.observer.l_oo:")


def test_unknown_section_suggests(tmp_path: Path) -> None:
    err = _error(tmp_path, "[controlr]\nrate_hz = 10\n")
    assert err.field == "controlr"
    assert "did you mean controller?" in str(err)
    err = _error(tmp_path, "[zzz]\n")
    assert "known: controller, safety" in str(err)


@pytest.mark.parametrize(
    ("text", "field", "words"),
    [
        ('[controller]\nrate_hz = "fast"\n', "controller.rate_hz", "expected a number"),
        ("[controller]\nrate_hz = true\n", "controller.rate_hz", "expected a number"),
        ("[safety]\nstale_periods = 3.0\n", "safety.stale_periods", "expected an integer"),
        ("[drive]\nideal = 1\n", "drive.ideal", "expected true or false"),
        ("[bus]\nchannel = 0\n", "bus.channel", "expected a string"),
        ("controller = 3\n", "controller", "expected a table"),
        ("[controller]\nobserver = 1.1\n", "controller.observer", "expected a table"),
        ("[timing]\ncpu_affinity = 1\n", "timing.cpu_affinity", "expected an array"),
        ('[timing]\ncpu_affinity = [0, "1"]\n', "timing.cpu_affinity[1]", "expected an integer"),
        (
            '[timing]\nmode = "fast"\n',
            "timing.mode",
            "must be one of 'auto', 'realtime', 'lockstep'",
        ),
        ("[controller.smc]\nk1 = nan\n", "controller.smc.k1", "got nan"),
    ],
)
def test_wrong_type_names_field(tmp_path: Path, text: str, field: str, words: str) -> None:
    err = _error(tmp_path, text)
    assert err.field == field
    assert words in err.message


@pytest.mark.parametrize(
    ("text", "field", "words"),
    [
        # the core dataclass's own ParameterError, prefixed with the table path
        ("[controller.observer]\nl_o = 0.1\n", "controller.observer.l_o", "must be > l_a"),
        ("[controller.smc]\nk1 = -1\n", "controller.smc.k1", "> 0"),
        ('[controller]\ncontroller = "lqr"\n', "controller.controller", "must be one of"),
        # a cross-field check of the parent (ControllerParams names "smc.zeta0")
        ("[controller.smc]\nzeta0 = 9.0\n", "controller.smc.zeta0", "limits.zeta_max"),
        ("[safety]\ncoast_periods = 9\n", "safety.coast_periods", "stale_periods"),
        ("[drive]\nspeed_max = -1\n", "drive.speed_max", "> 0"),
        ("[bus]\nbitrate = 5000000\n", "bus.bitrate", "[10000, 1000000]"),
        ("[timing]\nsched_fifo = 100\n", "timing.sched_fifo", "1..99"),
        ("[timing]\ncpu_affinity = [1, 1]\n", "timing.cpu_affinity", "repeats"),
        ("[robot]\nsensor_rate_hz = 50.0\n", "robot.sensor_rate_hz", "controller.rate_hz"),
        ("[safety]\nsensor_period = 0.02\n", "safety.sensor_period", "controller.rate_hz"),
    ],
)
def test_validation_error_names_dotted_field(
    tmp_path: Path, text: str, field: str, words: str
) -> None:
    err = _error(tmp_path, text)
    assert err.field == field, str(err)
    assert words in err.message
    assert f": {field}: " in str(err)


def test_file_level_errors(tmp_path: Path) -> None:
    err = _error(tmp_path, "[controller]\nrate_hz = 100\nk1 = = 3\n")
    assert "TOML syntax error" in str(err) and "line 3" in str(err)
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="is a directory"):
        load_config(tmp_path)
    bad = tmp_path / "latin1.toml"
    bad.write_bytes(b"# caf\xe9\n")
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_config(bad)


def test_config_error_is_a_value_error_not_a_crash(tmp_path: Path) -> None:
    # arrays of tables where a scalar is expected, deep nesting: always a ConfigError
    for text in ("[[controller]]\nrate_hz = 1\n", "[controller.rate_hz]\nx = 1\n"):
        assert isinstance(_error(tmp_path, text), ValueError)


def test_the_rate_is_stored_once(tmp_path: Path) -> None:
    """controller.rate_hz is the one rate: no other key of the configuration holds it."""
    text = default_toml()
    assert text.count("rate_hz =") == 1 and "sensor_period =" not in text
    assert "sensor_rate_hz =" not in text
    cfg = load_config(_write(tmp_path, "[controller]\nrate_hz = 200\n"))
    assert cfg.controller.rate_hz == 200.0
    cfg2 = apply_overrides(Config(), **{"controller.rate_hz": 50})
    assert cfg2.controller.rate_hz == 50.0
    with pytest.raises(ConfigError, match="robot.sensor_rate_hz: not a setting"):
        apply_overrides(Config(), **{"robot.sensor_rate_hz": 50})


@pytest.mark.parametrize("key", sorted(RETIRED_KEYS))
def test_retired_keys_are_not_settings(key: str) -> None:
    section, name = key.split(".")
    assert name not in to_mapping(Config())[section]
    with pytest.raises(ConfigError, match=rf"^overrides: {key}: not a setting: its value is "):
        config_from_args(argparse.Namespace(config=None, config_set=[f"{key}=1.0"]))


def test_a_recorded_table_with_retired_keys_is_upgraded_with_notes() -> None:
    table = to_mapping(Config())
    table["robot"]["sensor_rate_hz"] = 50.0  # disagrees with controller.rate_hz = 100
    table["safety"]["sensor_period"] = 0.01
    upgraded, notes = upgrade_recorded(table)
    assert table["safety"]["sensor_period"] == 0.01  # the input is not modified
    assert from_mapping(Config, upgraded, "config") == Config()
    assert notes == (
        "config.robot.sensor_rate_hz = 50.0 dropped: no longer a setting, and it DISAGREES "
        "with controller.rate_hz = 100, which is used instead",
        "config.safety.sensor_period = 0.01 dropped: no longer a setting, "
        "1 / controller.rate_hz = 0.01 gives the same",
    )
    # derived from the recorded rate, not the default one
    table = {"controller": {"rate_hz": 50}, "safety": {"sensor_period": 0.02}}
    assert upgrade_recorded(table)[1] == (
        "config.safety.sensor_period = 0.02 dropped: no longer a setting, "
        "1 / controller.rate_hz = 0.02 gives the same",
    )
    current = to_mapping(Config())
    assert upgrade_recorded(current) == (current, ())


def test_a_recorded_table_without_on_stop_gets_the_behaviour_it_was_recorded_with() -> None:
    """Recordings from before trajectory.on_stop ran the reference on during stops."""
    table = to_mapping(Config())
    del table["controller"]["trajectory"]["on_stop"]
    upgraded, notes = upgrade_recorded(table)
    assert "on_stop" not in table["controller"]["trajectory"]  # the input is not modified
    assert upgraded["controller"]["trajectory"]["on_stop"] == "catch_up"
    assert Config().controller.trajectory.on_stop == "hold"  # not the default
    assert notes == (
        "config.controller.trajectory.on_stop = 'catch_up' added: recorded before the "
        "setting existed, and that is what the run did",
    )
    # and with a retired key too: both notes
    table["safety"]["sensor_period"] = 0.01
    assert len(upgrade_recorded(table)[1]) == 2
    # a table that does not record the trajectory at all is left to the loader's defaults
    bare = {"controller": {"rate_hz": 50}}
    assert upgrade_recorded(bare) == (bare, ())


def test_upgrading_a_bad_recorded_table_leaves_the_error_to_the_loader() -> None:
    bad = {"controller": {"rate_hz": "fast"}, "safety": {"sensor_period": 0.01}}
    upgraded, notes = upgrade_recorded(bad)
    assert notes == (
        "config.safety.sensor_period = 0.01 dropped: no longer a setting (1 / controller.rate_hz)",
    )
    with pytest.raises(ConfigError, match=r"^config\.controller\.rate_hz: expected a number"):
        from_mapping(Config, upgraded, "config")
    # a retired value that is not a number disagrees (it is not taken for the same)
    notes = upgrade_recorded({"safety": {"sensor_period": "0.01"}})[1]
    assert notes == (
        "config.safety.sensor_period = '0.01' dropped: no longer a setting, and it "
        "DISAGREES with 1 / controller.rate_hz = 0.01, which is used instead",
    )


def test_apply_overrides_revalidates_and_skips_none() -> None:
    base = Config()
    assert apply_overrides(base, **{"bus.channel": None}) is base
    cfg = apply_overrides(base, **{"bus.channel": "can0", "controller.smc.k3": 2})
    assert cfg.bus.channel == "can0" and cfg.controller.smc.k3 == 2.0
    assert base.bus.channel == "auto"  # the original is untouched (frozen)
    with pytest.raises(ConfigError, match=r"controller\.smc\.k33: unknown key; did you mean k3"):
        apply_overrides(base, **{"controller.smc.k33": 1.0})
    with pytest.raises(ConfigError) as info:
        apply_overrides(base, **{"controller.observer.l_o": 0.1})
    assert info.value.field == "controller.observer.l_o"
    with pytest.raises(ConfigError, match="is not a table"):
        apply_overrides(base, **{"bus.channel.x": 1})


def test_parse_override_values() -> None:
    assert parse_override("controller.rate_hz=50") == ("controller.rate_hz", 50)
    assert parse_override("bus.channel=can0") == ("bus.channel", "can0")
    assert parse_override("drive.ideal = true") == ("drive.ideal", True)
    assert parse_override("timing.cpu_affinity=[2, 3]") == ("timing.cpu_affinity", [2, 3])
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_override("controller.rate_hz")


def test_config_arguments_and_flags_on_top(tmp_path: Path) -> None:
    path = _write(tmp_path, '[bus]\ninterface = "socketcan"\nchannel = "can1"\n')
    parser = argparse.ArgumentParser()
    add_config_arguments(parser)
    args = parser.parse_args(["--config", str(path), "--set", "bus.bitrate=250000"])
    cfg = config_from_args(args, **{"bus.channel": "can0", "controller.rate_hz": None})
    assert (cfg.bus.interface, cfg.bus.channel, cfg.bus.bitrate) == ("socketcan", "can0", 250000)
    args = parser.parse_args(["--set", "timing.mode=slow"])
    with pytest.raises(ConfigError, match="overrides: timing.mode"):
        config_from_args(args)


def test_to_mapping_rejects_non_dataclass() -> None:
    with pytest.raises(TypeError):
        to_mapping(3)


def test_bus_kwargs() -> None:
    assert BusParams().bus_kwargs() == {}
    assert BusParams(channel="vcan1").bus_kwargs() == {"channel": "vcan1"}
    assert BusParams(interface="socketcan", channel="can0").bus_kwargs() == {
        "interface": "socketcan",
        "channel": "can0",
        "bitrate": 500_000,
    }
    fd = BusParams(interface="socketcan", channel="can0", fd=True, data_bitrate=4_000_000)
    assert fd.bus_kwargs()["data_bitrate"] == 4_000_000
    with pytest.raises(ParameterError, match=r"^bus\.data_bitrate"):
        BusParams(fd=True, data_bitrate=100_000)
    with pytest.raises(ParameterError, match=r"^bus\.interface"):
        BusParams(interface=" ")


class Colour(enum.IntEnum):
    RED = 1
    GREEN = 2


@dataclasses.dataclass(frozen=True)
class Inner:
    """Test table.

    Attributes
    ----------
    gain : float
        A gain (1/s).
    """

    gain: float = 1.0
    pair: tuple[float, float] = (0.0, 1.0)  # a point (m)


@dataclasses.dataclass(frozen=True)
class Outer:
    name: str
    colour: Colour = Colour.RED
    limit: float | None = None
    path: Path = Path("x.log")
    kind: Literal["a", "b"] = "a"
    inner: Inner = dataclasses.field(default_factory=Inner)
    derived: int = dataclasses.field(default=0, init=False)


def test_generic_loader_types() -> None:
    out = from_mapping(
        Outer,
        {
            "name": "n",
            "colour": "green",
            "limit": 2,
            "path": "a/b.asc",
            "inner": {"pair": [1, 2]},
        },
    )
    assert out.colour is Colour.GREEN
    assert out.limit == 2.0 and out.path == Path("a/b.asc")
    assert out.inner.pair == (1.0, 2.0) and isinstance(out.inner.pair, tuple)
    assert from_mapping(Outer, {"name": "n", "colour": 2}).colour is Colour.GREEN
    with pytest.raises(ConfigError, match="^name: required key missing"):
        from_mapping(Outer, {})
    with pytest.raises(ConfigError, match="^derived: unknown key"):
        from_mapping(Outer, {"name": "n", "derived": 1})  # init=False fields are not settable
    with pytest.raises(ConfigError, match=r"^inner\.pair: expected an array of 2 items"):
        from_mapping(Outer, {"name": "n", "inner": {"pair": [1, 2, 3]}})
    with pytest.raises(ConfigError, match="^colour: must be one of 'red', 'green'"):
        from_mapping(Outer, {"name": "n", "colour": "blue"})
    with pytest.raises(ConfigError, match="^kind: must be one of 'a', 'b'"):
        from_mapping(Outer, {"name": "n", "kind": "c"})


def test_field_docs_from_comments_and_numpydoc() -> None:
    docs = cfgmod._field_docs(Inner)
    assert docs == {"gain": "A gain (1/s).", "pair": "a point (m)"}


def test_merge_path_does_not_double_the_table() -> None:
    assert cfgmod._merge_path("controller.observer", "observer.l_o") == "controller.observer.l_o"
    assert cfgmod._merge_path("controller", "smc.zeta0") == "controller.smc.zeta0"
    assert cfgmod._merge_path("controller", "controller.rate_hz") == "controller.rate_hz"
    assert cfgmod._merge_path("robot", "x0") == "robot.x0"
    assert cfgmod._merge_path("", "bus.bitrate") == "bus.bitrate"


@pytest.mark.parametrize(
    ("text", "field", "words"),
    [
        # a float field given an integer beyond the float range (was an OverflowError)
        ("[controller]\nrate_hz = 1" + "0" * 400 + "\n", "controller.rate_hz", "out of range"),
        ("[drive]\nwatchdog_periods = 1" + "0" * 400 + "\n", "drive.watchdog_periods", "range"),
        # integer counts that the monitor multiplies by floats / sizes into C (were accepted,
        # then crashed the controller node at its first tick / at start-up)
        ("[safety]\nstale_periods = 1" + "0" * 30 + "\n", "safety.stale_periods", "<="),
        ("[safety]\nfault_burst = 1" + "0" * 30 + "\n", "safety.fault_burst", "<="),
    ],
)
def test_huge_numbers_name_the_field(tmp_path: Path, text: str, field: str, words: str) -> None:
    err = _error(tmp_path, text)
    assert err.field == field, str(err)
    assert words in err.message


def test_integer_beyond_the_str_limit_is_a_config_error(tmp_path: Path) -> None:
    # tomllib lets int()'s ValueError through for more than 4300 digits
    err = _error(tmp_path, "[noise]\nseed = 1" + "0" * 5000 + "\n")
    assert err.field == "" and "4300 digits" in err.message
    key, value = parse_override("noise.seed=1" + "0" * 5000)  # a bare word, then rejected
    assert key == "noise.seed" and isinstance(value, str)
    with pytest.raises(ConfigError, match="noise.seed: expected an integer"):
        apply_overrides(Config(), **{key: value})
