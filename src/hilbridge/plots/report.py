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
from hilbridge.plots.style import caption, draw_reference, positive_only, trajectory_name

if TYPE_CHECKING:
    from hilbridge.report import ReportData

__all__ = ["plot_report", "report_figures"]

_WHEELS = ("FL", "FR", "RL", "RR")
_STATE_NAMES = tuple(s.name for s in sorted(ControllerState))  # y tick i = state value i


def _fig(rows: int, cols: int, w: float, h: float, title: str) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), dpi=100, layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, sharex=rows > 1)  # one time axis
    fig.suptitle(title)
    return fig, axes


def _arr(values: list[float]) -> np.ndarray:
    return np.asarray(values, dtype=float)


def _empty(ax: Any, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in the log", ha="center", va="center", transform=ax.transAxes)


def plot_report(data: ReportData, out: str | Path) -> list[Path]:
    """Write :func:`report_figures` as PNGs into directory ``out``; return their paths."""
    out = Path(out)
    written = []
    for name, fig in report_figures(data).items():
        fig.savefig(out / name)
        written.append(out / name)
    return written


def report_figures(data: ReportData) -> dict[str, Any]:
    """The report's figures (matplotlib ``Figure``), by file name, not saved.

    Files: ``path.png`` (measured path, the reference dashed on top), ``errors.png`` (x/y
    errors, measured minus reference, and the norm with the controller's own error; log
    axes leave exact zeros out), ``wheels.png`` (commanded and reported speed (m/s) and
    steering angle (rad) of the four wheels), ``observer.png`` (the observer's heading
    estimate, eq. (14)-(15), against the heading of the measured path),
    ``rejections.png`` (rejected and lost frames over time, controller state).

    Without a known reference (``data.trajectory`` None: no sidecar) the path has no
    reference and the error figure is not written.
    """
    from hilbridge.core.trajectory import make_trajectory

    figs: dict[str, Any] = {}
    name = "hilbridge report"
    pos = data.position
    t = _arr(pos["t"])
    x, y = _arr(pos["x"]), _arr(pos["y"])
    known_ref = data.trajectory is not None
    st = data.status

    # --- path against reference
    what = (
        f"{trajectory_name(data.trajectory)} (reference from the {data.source})"
        if known_ref
        else "reference unknown (no sidecar)"
    )
    fig, axes = _fig(1, 1, 7.0, 6.8, f"{name}: path, {what}")
    ax = axes[0, 0]
    if len(t):
        ax.plot(x, y, color="tab:blue", lw=1.4, label="measured (Position frames)")
        ax.plot(x[:1], y[:1], "o", color="tab:green", zorder=6, label="start")
    else:
        _empty(ax, "position frames")
    if known_ref:
        traj = make_trajectory(data.trajectory)
        t_ref = np.linspace(0.0, max(data.t_end, data.period), 2000)
        ref = traj.positions(t_ref)
        draw_reference(ax, ref[:, 0], ref[:, 1], "reference r(t)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    figs["path.png"] = fig

    if known_ref:
        figs["errors.png"] = _errors(data, name)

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
    figs["wheels.png"] = fig

    # --- observer estimates
    fig, axes = _fig(2, 1, 9.0, 6.4, f"{name}: the observer's heading estimate")
    if len(t) > 2:
        # heading of the measured path: a noisy but independent look at beta
        beta = np.arctan2(np.gradient(y, t), np.gradient(x, t)) if np.ptp(t) > 0 else None
    else:
        beta = None
    for ax, key, fn, label, sym in (
        (axes[0, 0], "p3_hat", np.sin, "sin", r"$\hat p_3$"),
        (axes[1, 0], "p4_hat", np.cos, "cos", r"$\hat p_4$"),
    ):
        if beta is not None:
            ax.plot(
                t, fn(beta), color="0.6", lw=0.6, label=f"{label} of the measured path's heading"
            )
        if st["t"]:
            ax.plot(
                _arr(st["t"]), _arr(st[key]), lw=1.0, label=f"estimate {sym} (ControllerStatus)"
            )
        else:
            _empty(ax, "ControllerStatus frames")
        ax.set_ylabel(f"{label} of the heading (dimensionless)")
        ax.set_ylim(-1.3, 1.3)
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8)
    axes[1, 0].set_xlabel("t (s)")
    caption(
        fig,
        r"Observer, eq. (14)-(15) of the paper: $\hat p_3$ and $\hat p_4$ estimate "
        r"$\sin\beta$ and $\cos\beta$ of the heading $\beta$ (sent in ControllerStatus "
        r"P3Hat/P4Hat, resolution 0.001). Grey: $\beta$ taken from the direction of the "
        "measured path, a noisy but independent look at the heading.",
    )
    figs["observer.png"] = fig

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
    ax.set_ylabel("cumulative frames (count)")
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
    figs["rejections.png"] = fig
    return figs


def _errors(data: ReportData, name: str) -> Any:
    """``errors.png``: e_x, e_y (mm, symlog) and |e| with the controller's own error (m,
    log; exact zeros, e.g. below ControllerStatus.Error's 1 mm resolution, not drawn)."""
    from hilbridge.report import tracking_errors

    te, e = tracking_errors(data)
    st = data.status
    fig, axes = _fig(2, 1, 9.0, 6.4, f"{name}: tracking error, measured position - reference")
    ax = axes[0, 0]
    if len(te):
        ax.plot(te, e[:, 0] * 1e3, lw=0.7, label="x error")
        ax.plot(te, e[:, 1] * 1e3, lw=0.7, label="y error")
        ax.set_yscale("symlog", linthresh=10.0)  # transient in metres, steady state in mm
        ax.legend(loc="upper right", fontsize=8)
    else:
        _empty(ax, "position frames")
    ax.set_ylabel("error (mm)")
    ax.grid(True, alpha=0.3)
    ax = axes[1, 0]
    if len(te):
        norm, zeros = positive_only(np.linalg.norm(e, axis=1))
        ax.semilogy(te, norm, lw=0.7, label="|error| of the measured position" + _dropped(zeros))
    if st["t"]:
        err, zeros = positive_only(st["error"])
        ax.semilogy(
            _arr(st["t"]),
            err,
            lw=0.7,
            label="controller's own error (ControllerStatus.Error, prefiltered)" + _dropped(zeros),
        )
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|error| (m)")
    ax.grid(True, which="both", alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper right", fontsize=8)
    caption(
        fig,
        r"Error $e = (x, y) - r(t)$: measured position (Position frames) against the "
        r"reference $r(t)$ at the controller's time $t$. Top: symmetric log scale, linear "
        "within +-10 mm. Bottom: log scale; values that are exactly 0 cannot be drawn there "
        "and are left out (counted in the legend): ControllerStatus.Error is sent in the "
        "DBC's steps (1 mm in hilbridge.dbc), so an error below half a step arrives as 0.",
    )
    return fig


def _dropped(zeros: int) -> str:
    return f"; {zeros} zero values not drawn" if zeros else ""
