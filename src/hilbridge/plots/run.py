"""The PNG of a ``hilbridge demo`` run: path, tracking error, controller state, wheel FL,
observer.

matplotlib is imported inside :func:`plot_run` (object-oriented ``Figure`` API, no pyplot,
no GUI backend), so importing this module costs nothing.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hilbridge.plots.style import caption, draw_reference, positive_only, trajectory_name

if TYPE_CHECKING:
    from hilbridge.nodes.runner import RunResult

__all__ = ["plot_run", "run_figure"]

_WHEELS = ("FL", "FR", "RL", "RR")


def plot_run(result: RunResult, path: str | Path, *, t_ss: float = 10.0) -> Path:
    """Write :func:`run_figure` of an in-process run to ``path`` (PNG); return the path."""
    out = Path(path)
    run_figure(result, t_ss=t_ss).savefig(out)
    return out


def run_figure(result: RunResult, *, t_ss: float = 10.0) -> Any:
    """The figure of an in-process run (a matplotlib ``Figure``, not saved).

    Panels: path in the plane (robot, measured, and the reference dashed on top); the
    true tracking error norm (m, log scale; exact zeros are not drawn) with the
    steady-state window from ``t_ss`` (s); the controller state on its own axis below it;
    commanded vs actual FL wheel speed (m/s, watchdog periods shaded); the error of the
    observer's heading estimate (dimensionless), eq. (14)-(15), in the caption.
    """
    from matplotlib.figure import Figure

    from hilbridge.core.safety import ControllerState
    from hilbridge.core.trajectory import make_trajectory
    from hilbridge.nodes.runner import reference_times

    robot = result.robot
    ctl = result.controller
    s = result.summary
    # the nodes' numeric histories, as columns
    rh, ch = robot.history, ctl.history
    empty = np.zeros(0)

    def rcol(name: str) -> np.ndarray:
        return rh.column(name) if rh is not None else empty

    def ccol(name: str) -> np.ndarray:
        return ch.column(name) if ch is not None else empty

    t = rcol("t")
    x, y, beta = rcol("x"), rcol("y"), rcol("beta")
    xm, ym = rcol("x_meas"), rcol("y_meas")
    tc = ccol("t")
    ticks = len(tc) > 0
    spec = ctl.params.trajectory
    traj = make_trajectory(spec)
    tau = reference_times(robot, ctl)  # the controller's reference time at each sample
    ref = traj.positions(tau)

    fig = Figure(figsize=(11.0, 8.5), dpi=100, layout="constrained")
    gs = fig.add_gridspec(3, 2, height_ratios=[3.0, 1.2, 4.0])
    rms = s.get("rms_ss")
    rms_text = f"{1e3 * rms:.2f} mm" if isinstance(rms, float) and math.isfinite(rms) else "n/a"
    fig.suptitle(
        f"hilbridge demo: {trajectory_name(spec)}, {s['controller']} controller, "
        f"noise {s['noise']}, {s['mode']}, {'ideal' if s['ideal_drives'] else 'modelled'} "
        f"drives; steady-state rms error {rms_text}"
    )

    ax = fig.add_subplot(gs[0:2, 0])
    if len(t):
        ax.plot(xm, ym, color="0.7", lw=0.6, label="measured (Position frames)")
        ax.plot(x, y, color="tab:blue", lw=2.0, label="robot (true)")
        draw_reference(ax, ref[:, 0], ref[:, 1])
        ax.plot(x[0], y[0], "o", color="tab:red", zorder=6, label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("path")
    ax.legend(fontsize=8, loc="best")

    ax = fig.add_subplot(gs[0, 1])
    ax_state = fig.add_subplot(gs[1, 1], sharex=ax)
    if len(t):
        err, zeros = positive_only(np.hypot(x - ref[:, 0], y - ref[:, 1]))
        label = "|true position - reference|" + (
            f" ({zeros} exact zeros not drawn)" if zeros else ""
        )
        ax.semilogy(t, err, color="tab:blue", lw=1.0, label=label)
        ax.axvline(t_ss, color="0.5", ls=":", lw=1.0, label=f"steady state from {t_ss:g} s")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_ylabel("tracking error (m)")
    ax.set_title("tracking error against ground truth")
    ax.tick_params(labelbottom=False)
    names = [c.name for c in sorted(ControllerState)]
    if ticks:
        ax_state.step(tc, ccol("state"), where="post", color="tab:red", lw=1.0)
    ax_state.set_yticks(range(len(names)), names, fontsize=7)
    ax_state.set_ylim(-0.4, len(names) - 0.6)
    ax_state.set_ylabel("controller\nstate")
    ax_state.set_xlabel("t (s)")
    ax_state.grid(True, axis="y", alpha=0.3)

    ax = fig.add_subplot(gs[2, 0])
    if ticks and len(t):
        ax.plot(tc, ccol("speed_fl"), color="0.5", lw=1.0, label="command")
        ax.plot(t, rcol("speed_fl"), color="tab:blue", lw=1.0, label="drive (true)")
        wd = (
            rcol("watchdog_fl") + rcol("watchdog_fr") + rcol("watchdog_rl") + rcol("watchdog_rr")
        ) > 0
        if wd.any():
            ax.fill_between(
                t,
                0,
                1,
                where=wd,
                transform=ax.get_xaxis_transform(),
                color="tab:red",
                alpha=0.15,
                label="drive watchdog",
            )
        ax.legend(fontsize=8)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("wheel speed (m/s)")
    ax.set_title("front-left wheel: speed command and drive")

    ax = fig.add_subplot(gs[2, 1])
    if ticks and len(t):
        # controller tick k answers the robot's sample k (same sensor time base)
        rate = ctl.params.rate_hz
        by_k = {round(tk * rate): j for j, tk in enumerate(tc.tolist())}
        idx = [i for i, tk in enumerate(t.tolist()) if round(tk * rate) in by_k]
        jj = [by_k[round(t[i] * rate)] for i in idx]
        ti = t[idx]
        p3, p4 = ccol("p3_hat"), ccol("p4_hat")
        ax.plot(ti, np.sin(beta[idx]) - p3[jj], lw=1.0, label=r"$\sin\beta - \hat p_3$")
        ax.plot(ti, np.cos(beta[idx]) - p4[jj], lw=1.0, label=r"$\cos\beta - \hat p_4$")
        ax.legend(fontsize=8)
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("estimation error (dimensionless)")
    ax.set_title("observer: error of its heading estimate")
    caption(
        fig,
        r"Observer, eq. (14)-(15) of the paper: $\hat p_3$ and $\hat p_4$ estimate "
        r"$\sin\beta$ and $\cos\beta$ of the heading $\beta$. Tracking error: "
        r"$\|(x, y) - r(t)\|$, true position against the reference $r(t)$.",
    )
    return fig
