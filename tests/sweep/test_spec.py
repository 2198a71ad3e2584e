"""Sweep specs: expansion, per-row seeds and draws, identities, and every bad input named."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import pytest

from hilbridge.sweep.spec import Dist, SpecError, load_spec, parse_spec


def spec_of(text: str, tmp_path: Path | None = None) -> Any:
    return parse_spec(tomllib.loads(text), "t.toml", tmp_path)


BASIC = """
[sweep]
seeds = 3
duration = 5.0
[set]
"noise.sigma" = 0.01
[grid]
"controller.controller" = ["smc", "dfl"]
"drive.tau_speed" = [0.05, 0.1]
"""


def test_grid_times_seeds_in_spec_order() -> None:
    spec = spec_of(BASIC)
    rows = spec.rows()
    assert len(rows) == 2 * 2 * 3
    assert [(r.values["controller.controller"], r.values["drive.tau_speed"], r.seed) for r in rows][
        :4
    ] == [("smc", 0.05, 0), ("smc", 0.05, 1), ("smc", 0.05, 2), ("smc", 0.1, 0)]
    r = rows[5]
    assert r.config.controller.controller == "smc" and r.config.drive.tau_speed == 0.1
    assert r.config.noise.seed == r.seed == 2 and r.config.noise.sigma == 0.01
    assert len({x.row_id for x in rows}) == len(rows)


def test_row_ids_are_stable_and_depend_on_everything_that_matters() -> None:
    a = [r.row_id for r in spec_of(BASIC).rows()]
    assert a == [r.row_id for r in spec_of(BASIC).rows()]
    longer = [r.row_id for r in spec_of(BASIC.replace("5.0", "6.0")).rows()]
    assert not set(a) & set(longer)
    sigma = [r.row_id for r in spec_of(BASIC.replace("0.01", "0.02")).rows()]
    assert not set(a) & set(sigma)
    # an extended grid keeps the ids of the rows it already had
    more = spec_of(BASIC.replace("[0.05, 0.1]", "[0.05, 0.1, 0.2]"))
    assert set(a) < {r.row_id for r in more.rows()}


def test_blocks_are_a_union_and_shared_rows_run_once() -> None:
    spec = spec_of(
        """
[sweep]
seeds = 2
[[grid]]
"controller.controller" = ["smc"]
"model_error.latency" = [0.0, 0.02]
[[grid]]
"controller.controller" = ["smc"]
"model_error.slip_ratio" = [0.0, 0.1]
"""
    )
    blocks = spec.block_rows()
    assert [len(b) for b in blocks] == [4, 4]
    # latency 0 and slip 0 are the same configuration: the baseline runs once
    assert len(spec.rows()) == 6
    assert blocks[0][0].row_id == blocks[1][0].row_id
    assert blocks[1][0].values == {"controller.controller": "smc", "model_error.slip_ratio": 0.0}
    assert spec.swept_keys == [
        "controller.controller",
        "model_error.latency",
        "model_error.slip_ratio",
    ]


def test_random_draws_depend_on_seed_only_common_random_numbers() -> None:
    spec = spec_of(
        """
[sweep]
seeds = 4
[grid]
"controller.controller" = ["smc", "pid"]
[random]
"model_error.wheel_radius_error" = { uniform = [-0.02, 0.02], size = 4 }
"model_error.latency" = { uniform = [0.0, 0.05] }
"""
    )
    rows = spec.rows()
    by = {(r.values["controller.controller"], r.seed): r.config.model_error for r in rows}
    for seed in range(4):
        assert by[("smc", seed)] == by[("pid", seed)]  # the same robot for both
    draws = [by[("smc", s)].wheel_radius_error for s in range(4)]
    assert len(set(draws)) == 4
    assert all(-0.02 <= x <= 0.02 for d in draws for x in d)
    assert len({by[("smc", s)].latency for s in range(4)}) == 4
    # the same draws on every parse (no global RNG, no scheduling order)
    again = spec_of(
        """
[sweep]
seeds = [2]
[grid]
"controller.controller" = ["pid"]
[random]
"model_error.wheel_radius_error" = { uniform = [-0.02, 0.02], size = 4 }
"model_error.latency" = { uniform = [0.0, 0.05] }
"""
    ).rows()
    assert again[0].config.model_error == by[("smc", 2)]


def test_distribution_levels_in_a_grid_scale_the_same_draws() -> None:
    spec = spec_of(
        """
[sweep]
seeds = 3
[grid]
"model_error.steer_offset" = [
    { uniform = [-0.01, 0.01], size = 4 },
    { uniform = [-0.03, 0.03], size = 4 },
]
"""
    )
    rows = spec.rows()
    small = [r.config.model_error.steer_offset for r in rows[:3]]
    large = [r.config.model_error.steer_offset for r in rows[3:]]
    for a, b in zip(small, large, strict=True):
        assert b == pytest.approx(tuple(3 * x for x in a))
    assert isinstance(rows[0].values["model_error.steer_offset"], Dist)
    assert rows[0].values["model_error.steer_offset"].level == pytest.approx(0.01)


def test_zipped_keys_move_together() -> None:
    spec = spec_of(
        """
[grid]
"controller.smc.k1, controller.smc.k2" = [[1.5, 1.5], [6.0, 6.0]]
"""
    )
    ks = [(r.config.controller.smc.k1, r.config.controller.smc.k2) for r in spec.rows()]
    assert ks == [(1.5, 1.5), (6.0, 6.0)]


def test_nested_tables_are_dotted_keys_and_distributions() -> None:
    spec = spec_of(
        """
[grid.controller]
controller = ["smc", "dfl"]
[random.noise]
sigma = { normal = [0.01, 0.001] }
"""
    )
    rows = spec.rows()
    assert [r.config.controller.controller for r in rows] == ["smc", "dfl"]
    assert rows[0].config.noise.sigma == rows[1].config.noise.sigma != 0.01


def test_base_config_file_relative_to_the_spec(tmp_path: Path) -> None:
    (tmp_path / "base.toml").write_text("[controller]\ncontroller = 'pid'\n")
    (tmp_path / "s.toml").write_text("[sweep]\nconfig = 'base.toml'\nseeds = 2\n")
    spec = load_spec(tmp_path / "s.toml")
    assert [r.config.controller.controller for r in spec.rows()] == ["pid", "pid"]


@pytest.mark.parametrize(
    ("text", "start"),
    [
        ('[grid]\n"controller.controler" = ["smc"]\n', "t.toml: controller.controler: unknown key"),
        ('[grid]\n"drive.tau_speed" = [0.1, -1.0]\n', "t.toml: drive.tau_speed: must be finite"),
        ('[grid]\n"drive.tau_speed" = []\n', "t.toml: grid.drive.tau_speed: empty list"),
        ("[grid]\n", "t.toml: grid: empty grid"),
        ("[[grid]]\n[[grid]]\n", "t.toml: grid[0]: empty grid"),
        ('[grid]\n"drive.tau_speed" = 0.1\n', "t.toml: grid.drive.tau_speed: expected an array"),
        ('[grid]\n"drive.tau_speed" = [0.1, 0.1]\n', "t.toml: grid.drive.tau_speed: repeats"),
        ('[set]\n"noise.kind" = "loud"\n', "t.toml: noise.kind: must be one of"),
        ("[sweep]\nseeds = 0\n", "t.toml: sweep.seeds: expected a count"),
        ("[sweep]\nseeds = [1, 1]\n", "t.toml: sweep.seeds: repeats a seed"),
        ('[sweep]\nmode = "hw"\n', "t.toml: sweep.mode: must be one of"),
        ("[sweep]\nduration = -1\n", "t.toml: sweep.duration: expected a finite number > 0"),
        ("[sweep]\nspeed = 1\n", "t.toml: sweep.speed: unknown key"),
        ('[sweep]\noutput = "x.txt"\n', "t.toml: sweep.output: must end in .parquet or .csv"),
        ("[runs]\n", "t.toml: runs: unknown section"),
        ('[random]\n"noise.sigma" = 0.1\n', "t.toml: random.noise.sigma: expected a distribution"),
        (
            '[random]\n"noise.sigma" = { normal = [0, 1], seed = 3 }\n',
            "t.toml: random.noise.sigma: a distribution is one of",
        ),
        (
            '[random]\n"noise.sigma" = { uniform = [1, 0] }\n',
            "t.toml: random.noise.sigma.uniform: expected lo <= hi",
        ),
        (
            '[random]\n"noise.sigma" = { normal = [0, 0.1] }\n',
            "t.toml: noise.sigma: must be >= 0",  # a draw below 0 fails validation
        ),
        ('[grid]\n"noise.seed" = [1, 2]\n', "t.toml: noise.seed: is a seed key"),
        (
            '[grid]\n"smc.k1, smc.k2" = [[1.0]]\n',
            "t.toml: grid.smc.k1, smc.k2[0]: expected an array of 2 values",
        ),
        ('[sweep]\nconfig = "nope.toml"\n', "t.toml: sweep.config: "),
    ],
)
def test_bad_spec_is_one_clear_error(text: str, start: str, tmp_path: Path) -> None:
    with pytest.raises(SpecError) as exc:
        parse_spec(
            tomllib.loads(text.replace("[sweep]\n", "[sweep]\nseeds = 20\n", 1))
            if "seeds" not in text and "[sweep]" in text
            else tomllib.loads(text),
            "t.toml",
            tmp_path,
        )
    msg = str(exc.value)
    assert msg.startswith(start), msg
    assert "\n" not in msg


def test_load_spec_file_errors(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match="no such file"):
        load_spec(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[grid\n")
    with pytest.raises(SpecError, match="TOML syntax error"):
        load_spec(bad)


def test_validation_error_names_the_row() -> None:
    with pytest.raises(SpecError) as exc:
        spec_of('[grid]\n"controller.controller" = ["smc"]\n"drive.accel_max" = [1.0, 0.0]\n')
    assert "drive.accel_max" in str(exc.value) and "drive.accel_max=0.0" in str(exc.value)


def test_row_identity_ignores_values_at_their_default() -> None:
    from hilbridge.config import Config, apply_overrides
    from hilbridge.sweep.spec import row_identity

    settings = {"mode": "sim", "duration": 30.0}
    base = row_identity(settings, Config())
    # setting a value to its default is the same run; any other value is another run
    assert row_identity(settings, apply_overrides(Config(), **{"drive.tau_speed": 0.05})) == base
    assert row_identity(settings, apply_overrides(Config(), **{"drive.tau_speed": 0.1})) != base
    assert row_identity({**settings, "duration": 20.0}, Config()) != base


def test_mode_as_a_grid_axis_runs_each_row_both_ways() -> None:
    spec = spec_of('[sweep]\nseeds = 2\n[grid]\n"sweep.mode" = ["sim", "hil"]\n')
    rows = spec.rows()
    assert [(r.mode, r.seed) for r in rows] == [("sim", 0), ("sim", 1), ("hil", 0), ("hil", 1)]
    assert rows[0].config == rows[2].config and rows[0].row_id != rows[2].row_id
    assert "sweep.mode" not in rows[0].overrides
    # the same row as a plain spec of that mode: results are shared
    plain = spec_of('[sweep]\nseeds = 2\nmode = "hil"\n').rows()
    assert plain[0].row_id == rows[2].row_id
    with pytest.raises(SpecError, match=r"^t\.toml: sweep\.mode: must be one of"):
        spec_of('[grid]\n"sweep.mode" = ["sim", "hw"]\n')
