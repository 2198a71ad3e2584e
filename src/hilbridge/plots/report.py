"""PNG plots of ``hilbridge report`` from a decoded CAN log (``ReportData``).

matplotlib is imported inside :func:`plot_report` (object-oriented ``Figure`` API, no
pyplot, no GUI backend), so importing this module costs nothing. Time is the controller's
time base ``t`` (s, sensor time of the latest position frame).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hilbridge.core.safety import ControllerState

if TYPE_CHECKING:
    from hilbridge.report import ReportData

__all__ = ["plot_report"]

_WHEELS = ("FL", "FR", "RL", "RR")
_STATE_NAMES = tuple(s.name for s in sorted(ControllerState))  # y tick i = state value i


def _fig(rows: int, cols: int, w: float, h: float, title: str) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100, layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    fig.suptitle(title)
    return fig, axes


def _arr(values: list[float]) -> np.ndarray:
    return np.asarray(values, dtype=float)


def _empty(ax: Any, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in the log", ha="center", va="center", transform=ax.transAxes)


def plot_report(data: ReportData, out: str | Path) -> list[Path]:
    """Write the report's PNGs into directory ``out`` and return their paths.

    Files: ``path.png`` (measured path against the reference), ``errors.png`` (x/y
    errors, measured minus reference, and the controller's own error), ``wheels.png``
    (commanded and reported speed (m/s) and steering angle (rad) of the four wheels),
    ``observer.png`` (observer estimates of sin/cos(beta), eq. (14)-(15), against the
    heading of the measured path), ``rejections.png`` (rejected and lost frames over time,
    controller state).
    """
    from hilbridge.core.trajectory import make_trajectory
    from hilbridge.report import tracking_errors

    out = Path(out)
    written: list[Path] = []
    name = "hilbridge report"
    pos = data.position
    t = _arr(pos["t"])
    x, y = _arr(pos["x"]), _arr(pos["y"])
    traj = make_trajectory(data.trajectory)
    t_ref = np.linspace(0.0, max(data.t_end, data.period), 2000)
    ref = traj.positions(t_ref)

    # --- path against reference
    fig, axes = _fig(1, 1, 7.0, 6.5, f"{name}: path (reference from {data.source})")
    ax = axes[0, 0]
    ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1.0, label="reference r(t)")
    if len(t):
        ax.plot(x, y, color="tab:blue", lw=0.8, label="measured (Position frames)")
        ax.plot(x[:1], y[:1], "o", color="tab:green", label="start")
    else:
        _empty(ax, "position frames")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    written.append(_save(fig, out / "path.png"))

    # --- x/y errors
    te, e = tracking_errors(data)
    fig, axes = _fig(2, 1, 9.0, 6.0, f"{name}: tracking error, measured - reference")
    ax = axes[0, 0]
    if len(te):
        ax.plot(te, e[:, 0] * 1e3, lw=0.7, label="e_x")
        ax.plot(te, e[:, 1] * 1e3, lw=0.7, label="e_y")
        ax.set_ylabel("error (mm)")
        ax.set_yscale("symlog", linthresh=10.0)  # transient in metres, steady state in mm
        ax.legend(loc="upper right", fontsize=8)
    else:
        _empty(ax, "position frames")
    ax.grid(True, alpha=0.3)
    ax = axes[1, 0]
    norm = np.linalg.norm(e, axis=1) if len(te) else np.zeros(0)
    if len(te):
        ax.semilogy(te, np.maximum(norm, 1e-5), lw=0.7, label="|e| measured")
    st = data.status
    if st["t"]:
        ax.semilogy(
            _arr(st["t"]),
            np.maximum(_arr(st["error"]), 1e-5),
            lw=0.7,
            label="controller's error (ControllerStatus, prefiltered)",
        )
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|e| (m)")
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8)
    written.append(_save(fig, out / "errors.png"))

    # --- wheels
    fig, axes = _fig(4, 2, 11.0, 9.0, f"{name}: wheel speeds (m/s) and steering angles (rad)")
    for i, w in enumerate(_WHEELS):
        c, d = data.commands[w], data.drives[w]
        for j, (key, unit) in enumerate((("speed", "m/s"), ("angle", "rad"))):
            ax = axes[i, j]
            if c["t"]:
                ax.step(_arr(c["t"]), _arr(c[key]), where="post", lw=0.8, label="commanded")
            if d["t"]:
                ax.plot(_arr(d["t"]), _arr(d[key]), lw=0.8, alpha=0.8, label="drive status")
            if not c["t"] and not d["t"]:
                _empty(ax, f"{w} frames")
            ax.set_ylabel(f"{w} {key} ({unit})")
            ax.grid(True, alpha=0.3)
            if i == 0 and ax.get_legend_handles_labels()[0]:
                ax.legend(loc="upper right", fontsize=8)
    axes[3, 0].set_xlabel("t (s)")
    axes[3, 1].set_xlabel("t (s)")
    written.append(_save(fig, out / "wheels.png"))

    # --- observer estimates
    fig, axes = _fig(2, 1, 9.0, 6.0, f"{name}: observer estimates of sin/cos(beta)")
    if len(t) > 2:
        # heading of the measured path: a noisy but independent look at beta
        beta = np.arctan2(np.gradient(y, t), np.gradient(x, t)) if np.ptp(t) > 0 else None
    else:
        beta = None
    for ax, key, fn, label in (
        (axes[0, 0], "p3_hat", np.sin, "sin"),
        (axes[1, 0], "p4_hat", np.cos, "cos"),
    ):
        if beta is not None:
            ax.plot(t, fn(beta), color="0.7", lw=0.6, label=f"{label}(heading of measured path)")
        if st["t"]:
            ax.plot(_arr(st["t"]), _arr(st[key]), lw=0.9, label=f"{key} (ControllerStatus)")
        else:
            _empty(ax, "ControllerStatus frames")
        ax.set_ylabel(key)
        ax.set_ylim(-1.3, 1.3)
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8)
    axes[1, 0].set_xlabel("t (s)")
    written.append(_save(fig, out / "observer.png"))

    # --- rejections, lost frames, controller state
    fig, axes = _fig(2, 1, 9.0, 6.0, f"{name}: rejected and lost frames, controller state")
    ax = axes[0, 0]
    reasons = Counter(r for _, r, _ in data.rejections)
    plotted = False
    for reason in sorted(reasons):
        tr = np.sort(_arr([tk for tk, r, _ in data.rejections if r == reason]))
        tr = np.where(np.isfinite(tr), tr, 0.0)
        ax.step(tr, np.arange(1, len(tr) + 1), where="post", label=f"{reason} ({len(tr)})")
        plotted = True
    if len(t):
        lost = np.cumsum(_arr(pos["lost"]))
        if lost[-1] > 0:
            ax.step(t, lost, where="post", ls="--", label=f"lost (E2E counter) ({int(lost[-1])})")
            plotted = True
    if not plotted:
        _empty(ax, "rejected or lost frames")
    ax.set_ylabel("cumulative frames")
    ax.grid(True, alpha=0.3)
    if plotted:
        ax.legend(loc="upper left", fontsize=8)
    ax = axes[1, 0]
    if st["t"]:
        ax.step(_arr(st["t"]), _arr(st["state"]), where="post", lw=1.0)
        ax.set_yticks(range(len(_STATE_NAMES)), _STATE_NAMES)
        ax.set_ylim(-0.5, len(_STATE_NAMES) - 0.5)
    else:
        _empty(ax, "ControllerStatus frames")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("controller state")
    ax.grid(True, alpha=0.3)
    written.append(_save(fig, out / "rejections.png"))
    return written


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path)
    return path
