"""Figures of a sweep report (:mod:`hilbridge.sweep.report`): one per swept parameter.

Left: the per-controller distribution of the true steady-state error at each level (box
plots, log scale). Right: the sensitivity, median and p10-p90 band against the level.
matplotlib is imported inside the functions (``Figure`` API, no pyplot, no GUI backend).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from hilbridge.sweep.study import KeyStudy

__all__ = ["plot_key_study", "plot_overview"]

_COLORS = {"smc": "tab:blue", "dfl": "tab:orange", "pid": "tab:green"}


def _figure(w: float, h: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=72, layout="constrained")


def plot_key_study(study: KeyStudy, path: Path) -> Path:
    """Write the distribution + sensitivity figure of one swept key to ``path`` (PNG)."""
    from hilbridge.sweep.study import label_of, level_of

    fig = _figure(10.0, 3.6)
    ax_box, ax_sens = fig.subplots(1, 2)
    ctrls = study.controllers
    n_lv = len(study.levels)
    width = 0.8 / max(1, len(ctrls))
    for j, ctrl in enumerate(ctrls):
        data, pos = [], []
        for i in range(n_lv):
            cell = study.cells.get(i, {}).get(ctrl)
            if cell is None:
                continue
            v = cell.values("rms_ss") * 1000.0
            v = v[np.isfinite(v) & (v > 0)]
            if v.size:
                data.append(v)
                pos.append(i + (j - (len(ctrls) - 1) / 2) * width)
        if not data:
            continue
        color = _COLORS.get(ctrl, "0.5")
        bp = ax_box.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True)
        for box in bp["boxes"]:
            box.set(facecolor=color, alpha=0.5, edgecolor=color)
        for part in ("whiskers", "caps", "medians"):
            for line in bp[part]:
                line.set(color=color)
        for flier in bp["fliers"]:
            flier.set(markeredgecolor=color, markersize=3)
        ax_box.plot([], [], color=color, lw=6, alpha=0.5, label=ctrl.upper())
    labels = [label_of(v) for v in study.levels]
    ax_box.set_xticks(range(n_lv), labels, rotation=15 if n_lv > 3 else 0, fontsize=8)
    ax_box.set_yscale("log")
    ax_box.set_ylabel("rms_ss, true (mm)")
    ax_box.set_title(f"{study.key}: error distribution per controller", fontsize=9)
    ax_box.legend(fontsize=8)

    if study.random:
        _scatter(ax_sens, study)
        fig.savefig(path)
        return path
    numeric = study.numeric
    xs = [level_of(v) for v in study.levels] if numeric else list(range(n_lv))
    for ctrl in ctrls:
        x, med, lo, hi = [], [], [], []
        for i in range(n_lv):
            cell = study.cells.get(i, {}).get(ctrl)
            if cell is None:
                continue
            v = cell.values("rms_ss") * 1000.0
            v = v[np.isfinite(v)]
            if not v.size:
                continue
            x.append(xs[i])
            med.append(np.median(v))
            lo.append(np.percentile(v, 10))
            hi.append(np.percentile(v, 90))
        if not x:
            continue
        order = np.argsort(x)
        xa = np.asarray(x)[order]
        color = _COLORS.get(ctrl, "0.5")
        ax_sens.plot(xa, np.asarray(med)[order], "o-", color=color, label=ctrl.upper())
        ax_sens.fill_between(
            xa, np.asarray(lo)[order], np.asarray(hi)[order], color=color, alpha=0.15
        )
    if not numeric:
        ax_sens.set_xticks(range(n_lv), labels, fontsize=8)
    ax_sens.set_yscale("log")
    ax_sens.set_xlabel(f"{study.key} (level)" if numeric else study.key)
    ax_sens.set_ylabel("rms_ss median, p10-p90 (mm)")
    ax_sens.set_title("sensitivity", fontsize=9)
    ax_sens.legend(fontsize=8)
    fig.savefig(path)
    return path


def _scatter(ax: Any, study: KeyStudy) -> None:
    """Error against the drawn value (its largest |entry| for a per-wheel array)."""
    import json

    from hilbridge.sweep.study import level_of

    for ctrl, cell in sorted(study.cells.get(0, {}).items()):
        xs, ys = [], []
        for r in cell.rows:
            v = r.get(study.key)
            if isinstance(v, str) and v.startswith("["):
                v = json.loads(v)
            x, y = level_of(v), float(r.get("rms_ss", float("nan"))) * 1000.0
            if np.isfinite(x) and np.isfinite(y) and y > 0:
                xs.append(x)
                ys.append(y)
        ax.scatter(xs, ys, s=10, color=_COLORS.get(ctrl, "0.5"), alpha=0.7, label=ctrl.upper())
    ax.set_yscale("log")
    ax.set_xlabel(f"{study.key}: drawn value (largest |entry|)")
    ax.set_ylabel("rms_ss, true (mm)")
    ax.set_title("sensitivity to the draw", fontsize=9)
    ax.legend(fontsize=8)


def plot_overview(studies: list[KeyStudy], path: Path) -> Path:
    """Median error per controller at each swept key's last (largest) level: one bar group
    per key, the zero-error baseline (the first level, when shared) as a dashed line."""
    from hilbridge.sweep.study import label_of

    items = [s for s in studies if s.levels and s.cells.get(len(s.levels) - 1)]
    fig = _figure(10.0, 3.8)
    ax = fig.subplots()
    ctrls = sorted({c for s in items for c in s.cells[len(s.levels) - 1]}, key=_order)
    width = 0.8 / max(1, len(ctrls))
    for j, ctrl in enumerate(ctrls):
        xs, ys = [], []
        for i, s in enumerate(items):
            cell = s.cells[len(s.levels) - 1].get(ctrl)
            if cell is None:
                continue
            v = cell.values("rms_ss") * 1000.0
            v = v[np.isfinite(v)]
            if v.size:
                xs.append(i + (j - (len(ctrls) - 1) / 2) * width)
                ys.append(float(np.median(v)))
        ax.bar(xs, ys, width=width * 0.95, color=_COLORS.get(ctrl, "0.5"), label=ctrl.upper())
    names = [f"{s.key.rsplit('.', 1)[-1]}\n{label_of(s.levels[-1])}" for s in items]
    ax.set_xticks(range(len(items)), names, fontsize=7)
    ax.set_yscale("log")
    ax.set_ylabel("rms_ss median, true (mm)")
    ax.set_title("each uncertainty at its largest level", fontsize=9)
    ax.legend(fontsize=8)
    fig.savefig(path)
    return path


def _order(ctrl: str) -> tuple[int, str]:
    return ({"smc": 0, "dfl": 1, "pid": 2}.get(ctrl, 9), ctrl)
