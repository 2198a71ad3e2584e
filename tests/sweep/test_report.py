"""Sweep report: grouping by block / level / controller, the paired sliding-term table,
the ranked gains, and the files written."""

from __future__ import annotations

import tomllib
from pathlib import Path

from hilbridge.sweep.report import label_of, level_of, study_tables, write_report
from hilbridge.sweep.spec import Dist, parse_spec

SPEC = """
[sweep]
seeds = 3
[[grid]]
"controller.controller" = ["smc", "dfl"]
"model_error.latency" = [0.0, 0.02]
[[grid]]
"controller.controller" = ["smc", "dfl"]
"controller.smc.k1, controller.smc.k2" = [[3.0, 3.0], [6.0, 6.0]]
"""


def _rows(spec, rms):  # type: ignore[no-untyped-def]
    out = []
    for r in spec.rows():
        ctrl = r.config.controller.controller
        out.append(
            {
                "row_id": r.row_id,
                "seed": r.seed,
                "controller.controller": ctrl,
                "rms_ss": rms(r),
                "max_ss": 2 * rms(r),
                "t_converge": 4.0,
                "saturated_ticks": 10,
                "error": "",
            }
        )
    return out


def test_tables_pair_smc_and_dfl_by_seed_and_rank_gains(tmp_path: Path) -> None:
    spec = parse_spec(tomllib.loads(SPEC), "r.toml")

    def rms(r):  # type: ignore[no-untyped-def]
        base = 0.010 + 0.001 * r.seed + r.config.model_error.latency
        base /= r.config.controller.smc.k1 / 3.0
        return base * (0.5 if r.config.controller.controller == "smc" else 1.0)

    rows = _rows(spec, rms)
    studies = study_tables(spec, rows)
    lat = next(s for s in studies if s.key == "model_error.latency")
    assert lat.controllers == ["smc", "dfl"] and lat.levels == [0.0, 0.02]
    assert len(lat.cells[1]["smc"].rows) == 3  # 3 seeds at latency 0.02
    files = write_report(spec, rows, tmp_path)
    assert {p.name for p in files} >= {"summary.md", "model_error_latency.png", "overview.png"}
    text = (tmp_path / "summary.md").read_text()
    # SMC = DFL / 2 on every seed: SMC better on 3 of 3, by half the DFL median
    assert "| 0.02 | -15.50 | 100 % | 3 |" in text
    assert "| 0 | -5.50 | 100 % | 3 |" in text
    ranked = text[text.index("Grid points ranked") :]
    lines = [ln for ln in ranked.splitlines() if ln.startswith("| 1 ")]
    assert lines and "smc: k1=k2=6" in lines[0]


def test_levels_and_labels() -> None:
    d = Dist("uniform", (-0.01, 0.01), 4)
    assert level_of(d) == 0.01 and label_of(d) == "\u00b10.01 x4"
    assert level_of([0.01, -0.03, 0.0, 0.0]) == 0.03
    assert level_of(0.2) == 0.2 and level_of("fast") != level_of("fast")  # NaN: categorical
    assert label_of(Dist("normal", (0.0, 0.02))) == "normal(0, 0.02)"
