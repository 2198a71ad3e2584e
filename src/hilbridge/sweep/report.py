"""Sweep results a person can read: ``summary.md`` and one figure per swept parameter.

The spec says which rows belong to which grid block and at which level of each swept key
(a row two blocks share, such as the zero-error baseline, counts in both), so the report
is built from the spec and the results together. For every swept key of every block:

* a table per level and controller of the true steady-state error (median, p10-p90,
  max), time to converge and saturation;
* where SMC and DFL both ran, the sliding term's effect paired by seed (the same robot
  and noise): the median of ``rms_ss(smc) - rms_ss(dfl)`` and the share of seeds where
  SMC is better;
* a figure: the per-controller distribution of the error at each level (box plot) and
  the sensitivity (median and p10-p90 against the level).

Blocks that vary several keys besides the controller (a gain grid) also get the best
grid points. Figures are drawn by :mod:`hilbridge.plots.sweep` (matplotlib, lazily).
"""

from __future__ import annotations

import json
import math
import re
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hilbridge.sweep.spec import SweepSpec
from hilbridge.sweep.study import (
    CONTROLLER_KEY,
    CONTROLLER_ORDER,
    Cell,
    KeyStudy,
    as_number,
    column_of,
    label_of,
    level_of,
    study_tables,
)

__all__ = ["write_report", "level_of", "label_of", "KeyStudy", "study_tables"]


def _mm(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{x * 1000:.1f}"


def _pct(a: np.ndarray, q: float) -> float:
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else math.nan


def _paired(study: KeyStudy, i: int) -> tuple[float, float, int] | None:
    """SMC - DFL rms_ss paired by seed at level ``i``: (median diff, share SMC better, n)."""
    by_c = study.cells.get(i, {})
    if "smc" not in by_c or "dfl" not in by_c:
        return None

    def by_seed(cell: Cell) -> dict[tuple[Any, ...], float]:
        return {
            (r.get("seed"), *(column_of(r, k) for k in study.others)): as_number(r.get("rms_ss"))
            for r in cell.rows
        }

    smc, dfl = by_seed(by_c["smc"]), by_seed(by_c["dfl"])
    common = [k for k in smc if k in dfl and math.isfinite(smc[k]) and math.isfinite(dfl[k])]
    if not common:
        return None
    d = np.array([smc[k] - dfl[k] for k in common])
    return float(np.median(d)), float(np.mean(d < 0)), len(common)


def _slug(key: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", key).strip("_")


def _key_section(study: KeyStudy, figure: str | None) -> list[str]:
    if study.random:
        lines = [f"### `{study.key}` (drawn per seed: {label_of(study.levels[0])})"]
    else:
        lines = [f"### `{study.key}`" + (f" (block {study.block})" if study.others else "")]
    if study.others:
        lines.append(f"Marginalised over {', '.join(f'`{k}`' for k in study.others)}.")
    lines += [
        "",
        "| level | controller | n | rms_ss median (mm) | p10-p90 (mm) | max_ss max (mm) "
        "| t_converge median (s) | not converged | saturated ticks (median) | errors |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for i, level in enumerate(study.levels):
        for ctrl in study.controllers:
            cell = study.cells.get(i, {}).get(ctrl)
            if cell is None:
                continue
            rms = cell.values("rms_ss")
            tc = cell.values("t_converge")
            sat = cell.values("saturated_ticks")
            errors = sum(1 for r in cell.rows if r.get("error"))
            lines.append(
                f"| {label_of(level)} | {ctrl} | {len(cell.rows)} | {_mm(_pct(rms, 50))} "
                f"| {_mm(_pct(rms, 10))}-{_mm(_pct(rms, 90))} "
                f"| {_mm(_pct(cell.values('max_ss'), 100))} "
                f"| {_fmt(_pct(tc, 50))} | {int(np.sum(~np.isfinite(tc)))} "
                f"| {_fmt(_pct(sat, 50), '.0f')} | {errors} |"
            )
    pairs = [(label_of(lv), _paired(study, i)) for i, lv in enumerate(study.levels)]
    if any(p is not None for _, p in pairs):
        lines += [
            "",
            "Sliding term, paired by seed (same robot, same noise): SMC - DFL.",
            "",
            "| level | median rms_ss(SMC) - rms_ss(DFL) (mm) | SMC better | pairs |",
            "|---|---:|---:|---:|",
        ]
        for label, p in pairs:
            if p is not None:
                lines.append(f"| {label} | {p[0] * 1000:+.2f} | {p[1] * 100:.0f} % | {p[2]} |")
    if figure:
        lines += ["", f"![{study.key}]({figure})"]
    return [*lines, ""]


def _overview_table(studies: list[KeyStudy]) -> list[str]:
    """One line per swept key and level: median (p90) rms_ss per controller, and the
    sliding term paired by seed."""
    ctrls = sorted({c for s in studies for by_c in s.cells.values() for c in by_c}, key=_rank)
    head = " | ".join(f"{c.upper()} median (p90)" for c in ctrls)
    lines = [
        "### Overview: true rms_ss in mm, median (p90) over the seeds",
        "",
        f"| uncertainty | level | {head} | SMC - DFL, paired (mm) | SMC better |",
        "|---|---|" + "---:|" * len(ctrls) + "---:|---:|",
    ]
    for study in studies:
        for i, level in enumerate(study.levels):
            by_c = study.cells.get(i, {})
            cols = []
            for c in ctrls:
                cell = by_c.get(c)
                if cell is None:
                    cols.append("-")
                    continue
                v = cell.values("rms_ss")
                cols.append(f"{_mm(_pct(v, 50))} ({_mm(_pct(v, 90))})")
            p = _paired(study, i)
            paired = f"{p[0] * 1000:+.2f} | {p[1] * 100:.0f} %" if p else "- | -"
            lines.append(f"| `{study.key}` | {label_of(level)} | {' | '.join(cols)} | {paired} |")
    return [*lines, ""]


def _rank(ctrl: str) -> tuple[int, str]:
    return (CONTROLLER_ORDER.get(ctrl, 9), ctrl)


def _fmt(x: float, spec: str = ".2f") -> str:
    return "-" if not math.isfinite(x) else format(x, spec)


def _is_gain(key: str) -> bool:
    return key != CONTROLLER_KEY and all(
        k.strip().startswith("controller.") for k in key.split(",")
    )


def _point_label(key: str, value: Any) -> str:
    names = [k.strip().rsplit(".", 1)[-1] for k in key.split(",")]
    if len(names) > 1 and isinstance(value, list) and len(set(map(str, value))) == 1:
        return f"{'='.join(names)}={label_of(value[0])}"
    return f"{','.join(names)}={label_of(value)}"


def _best_points(spec: SweepSpec, rows: Sequence[dict[str, Any]]) -> list[str]:
    """Grid points ranked by median rms_ss, over every block (when gains are swept)."""
    if not any(_is_gain(k) for b in spec.blocks for k in b):
        return []
    by_id = {str(r["row_id"]): r for r in rows}
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for b, brows in enumerate(spec.block_rows()):
        keys = [k for k in spec.blocks[b] if k != CONTROLLER_KEY]
        for row in brows:
            result = by_id.get(row.row_id)
            if result is None:
                continue
            ctrl = str(result.get(CONTROLLER_KEY, "?"))
            point = ", ".join(_point_label(k, row.values[k]) for k in keys) or "defaults"
            groups[f"{ctrl}: {point}"].append(result)
    ranked = []
    for g, rs in groups.items():
        rms = np.array([as_number(r.get("rms_ss")) for r in rs])
        worst = np.array([as_number(r.get("max_ss")) for r in rs])
        ranked.append((_pct(rms, 50), _pct(rms, 90), _pct(worst, 100), g, len(rs)))
    ranked.sort(key=lambda x: (math.inf if not math.isfinite(x[0]) else x[0], x[3]))
    lines = [
        "### Grid points ranked by median rms_ss",
        "",
        "| rank | controller: grid point | n | rms_ss median (mm) | p90 (mm) | max_ss max (mm) |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for rank, (med, p90, top, g, n) in enumerate(ranked, 1):
        lines.append(f"| {rank} | {g} | {n} | {_mm(med)} | {_mm(p90)} | {_mm(top)} |")
    return [*lines, ""]


def write_report(
    spec: SweepSpec, rows: Sequence[dict[str, Any]], out_dir: Path, *, figures: bool = True
) -> list[Path]:
    """Write ``summary.md`` and the figures to ``out_dir``; return the files written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    studies = study_tables(spec, rows)
    files: list[Path] = []
    n_err = sum(1 for r in rows if r.get("error"))
    lines = [
        f"# Sweep report: {Path(spec.source).name}",
        "",
        f"Mode {'/'.join(sorted({r.mode for r in spec.rows()}))}, {spec.duration:g} s per run, "
        f"steady state t >= {spec.t_ss:g} s, "
        f"{len(spec.seeds)} seeds, convergence band {spec.converge_tol * 1000:g} mm. "
        f"{len(rows)} rows ({n_err} with errors). Errors are true position errors against "
        "the reference at the controller's sample times.",
        "",
    ]
    if spec.sets:
        fixed = ", ".join(f"`{k} = {json.dumps(v)}`" for k, v in spec.sets.items())
        lines += [f"Fixed: {fixed}.", ""]
    singles = [s for s in studies if not s.others and s.key != CONTROLLER_KEY]
    if figures and len(singles) > 1:
        from hilbridge.plots.sweep import plot_overview

        files.append(plot_overview(singles, out_dir / "overview.png"))
        lines += ["![overview](overview.png)", ""]
    if singles:
        lines += _overview_table(singles)
    seen: set[str] = set()
    for study in studies:
        figure = None
        if figures and any(study.cells.values()):
            block = f"_b{study.block}" if study.others and not study.random else ""
            name = f"{_slug(study.key)}{block}"
            if name in seen:
                name = f"{name}_b{study.block}"
            seen.add(name)
            from hilbridge.plots.sweep import plot_key_study

            path = out_dir / f"{name}.png"
            plot_key_study(study, path)
            files.append(path)
            figure = path.name
        lines += _key_section(study, figure)
    lines += _best_points(spec, rows)
    summary = out_dir / "summary.md"
    summary.write_text("\n".join(lines), encoding="utf-8")
    files.append(summary)
    return files
