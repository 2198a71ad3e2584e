"""Figures of the offline simulation: analogues of the paper's Figures 2-11.

matplotlib is imported inside the functions (object-oriented ``Figure`` API, no pyplot and
no GUI backend), so importing this module costs nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from hilbridge.plots.style import caption, draw_reference, trajectory_name

if TYPE_CHECKING:
    from hilbridge.core.simulate import SimResult

__all__ = ["paper_figure_set", "paper_figures", "plot_run", "run_figure"]

_COLORS = {"smc": "tab:blue", "dfl": "tab:orange", "pid": "tab:green"}
_NOISE_TITLE = {
    "none": "without measurement errors",
    "slow": "slow varying errors 0.3 tanh(x), 0.2 tanh(y)",
    "fast": "fast varying errors 0.3 sin(10t), 0.25 cos(10t)",
}


def _figure(w: float = 7.0, h: float = 5.0) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=110, layout="constrained")


def _path(ax: Any, res: SimResult, title: str) -> None:
    ax.plot(res.x_meas, res.y_meas, color="0.7", lw=0.6, label="measured")
    ax.plot(res.x, res.y, color="tab:blue", lw=2.0, label="robot (true)")
    draw_reference(ax, res.x_d, res.y_d)
    x0, y0 = float(res.x[0]), float(res.y[0])
    ax.plot(x0, y0, "o", color="tab:red", zorder=6, label=f"start ({x0:g}, {y0:g})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)


#: Caption of every figure with the observer's estimation error.
_OBSERVER_CAPTION = (
    r"Observer, eq. (14)-(15) of the paper: $\hat p_3$ and $\hat p_4$ estimate "
    r"$\sin\beta$ and $\cos\beta$ of the heading $\beta$; the error is "
    r"$\sin\beta - \hat p_3$ and $\cos\beta - \hat p_4$ against the true heading."
)


def _estimation(ax: Any, res: SimResult, title: str) -> None:
    ax.plot(res.t, res.est_p3, label=r"$\sin\beta - \hat p_3$")
    ax.plot(res.t, res.est_p4, label=r"$\cos\beta - \hat p_4$")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("estimation error (dimensionless)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)


def _convergence(axes: Any, res: SimResult, title: str) -> None:
    for ax, true, ref, meas, name in (
        (axes[0], res.x, res.x_d, res.x_meas, "x"),
        (axes[1], res.y, res.y_d, res.y_meas, "y"),
    ):
        ax.plot(res.t, meas, color="0.7", lw=0.6, label=f"{name} measured")
        ax.plot(res.t, true, color="tab:blue", lw=2.0, label=f"{name} (true)")
        draw_reference(ax, res.t, ref, f"{name} reference")
        ax.set_ylabel(f"{name} (m)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[0].set_title(title)
    axes[1].set_xlabel("t (s)")


def plot_run(res: SimResult, path: str | Path) -> Path:
    """Write :func:`run_figure` of one run to ``path`` (format by suffix); return the path."""
    out = Path(path)
    run_figure(res).savefig(out)
    return out


def run_figure(res: SimResult) -> Any:
    """2x2 summary of one run (path, x/y, estimation error, true error), not saved."""
    fig = _figure(11.0, 8.4)
    ax = fig.subplots(2, 2)
    cp = res.params.controller
    fig.suptitle(
        f"hilbridge sim: {trajectory_name(cp.trajectory)}, {cp.controller} controller, "
        f"noise {res.params.noise.kind}, {cp.rate_hz:g} Hz"
    )
    _path(ax[0, 0], res, "path")
    ax[0, 1].plot(res.t, res.x, lw=2.0, label="x (true)")
    ax[0, 1].plot(res.t, res.y, lw=2.0, label="y (true)")
    draw_reference(ax[0, 1], res.t, res.x_d, "x, y reference")
    draw_reference(ax[0, 1], res.t, res.y_d, "_y reference")  # "_": not in the legend
    ax[0, 1].set_xlabel("t (s)")
    ax[0, 1].set_ylabel("position (m)")
    ax[0, 1].set_title("position against time")
    ax[0, 1].grid(True, alpha=0.3)
    ax[0, 1].legend(fontsize=8)
    _estimation(ax[1, 0], res, "observer: error of its heading estimate")
    caption(fig, _OBSERVER_CAPTION)
    ax[1, 1].plot(res.t, res.e_x, label="e_x (true)")
    ax[1, 1].plot(res.t, res.e_y, label="e_y (true)")
    ax[1, 1].set_ylim(-0.5, 0.5)
    ax[1, 1].set_xlabel("t (s)")
    ax[1, 1].set_ylabel("tracking error (m)")
    ax[1, 1].set_title("tracking error against ground truth (axis cut at +-0.5 m)")
    ax[1, 1].grid(True, alpha=0.3)
    ax[1, 1].legend(fontsize=8)
    return fig


def _comparison(results: dict[tuple[str, str], SimResult], axis: str, number: int) -> Any:
    fig = _figure(9.0, 8.0)
    axes = fig.subplots(3, 1, sharex=True)
    for ax, noise in zip(axes, ("none", "slow", "fast"), strict=True):
        for ctrl in ("pid", "dfl", "smc"):
            res = results.get((ctrl, noise))
            if res is None:
                continue
            e = res.e_x if axis == "x" else res.e_y
            ax.plot(res.t, e, color=_COLORS[ctrl], lw=1.0, label=ctrl.upper())
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylim(-0.6, 0.6)
        ax.set_ylabel(f"e_{axis} true (m)")
        ax.set_title(_NOISE_TITLE[noise], fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper right", ncol=3)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"Fig. {number} analogue: position error in {axis} (true), three controllers")
    return fig


def paper_figures(results: dict[tuple[str, str], SimResult], out: str | Path) -> list[Path]:
    """Write :func:`paper_figure_set` as PNG files into directory ``out``.

    Returns
    -------
    list of Path
        The PNG files written.
    """
    out = Path(out)
    files: list[Path] = []
    for name, fig in paper_figure_set(results).items():
        path = out / name
        fig.savefig(path)
        files.append(path)
    return files


def paper_figure_set(results: dict[tuple[str, str], SimResult]) -> dict[str, Any]:
    """Analogues of Figures 2-11 from runs keyed by ``(controller, noise)``, by file name.

    Figures 2-9 use the SMC runs (path, estimation error, x/y convergence per noise case),
    10 and 11 compare the x and y errors of the three controllers in each noise case.
    """
    figs: dict[str, Any] = {}
    smc = {n: results[("smc", n)] for n in ("none", "slow", "fast") if ("smc", n) in results}
    if "none" in smc:
        fig = _figure()
        _path(fig.subplots(), smc["none"], "Fig. 2 analogue: circular path, no measurement error")
        figs["fig02_path_none.png"] = fig
        fig = _figure(7.0, 5.4)
        _estimation(
            fig.subplots(), smc["none"], "Fig. 3 analogue: heading estimate error, no noise"
        )
        caption(fig, _OBSERVER_CAPTION)
        figs["fig03_estimation_none.png"] = fig
    for noise, (f_est, f_conv, f_path) in (("slow", (4, 5, 6)), ("fast", (7, 8, 9))):
        if noise not in smc:
            continue
        res = smc[noise]
        fig = _figure(7.0, 5.4)
        _estimation(
            fig.subplots(), res, f"Fig. {f_est} analogue: heading estimate error, {noise} noise"
        )
        caption(fig, _OBSERVER_CAPTION)
        figs[f"fig{f_est:02d}_estimation_{noise}.png"] = fig
        fig = _figure(8.0, 6.0)
        _convergence(
            fig.subplots(2, 1, sharex=True), res, f"Fig. {f_conv} analogue: x, y, {noise} noise"
        )
        figs[f"fig{f_conv:02d}_convergence_{noise}.png"] = fig
        fig = _figure()
        _path(fig.subplots(), res, f"Fig. {f_path} analogue: path, {noise} noise")
        figs[f"fig{f_path:02d}_path_{noise}.png"] = fig
    figs["fig10_error_x_comparison.png"] = _comparison(results, "x", 10)
    figs["fig11_error_y_comparison.png"] = _comparison(results, "y", 11)
    return figs
