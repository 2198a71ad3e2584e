"""The PNG of a ``hilbridge demo`` run: path, tracking error, wheel commands vs states, state.

matplotlib is imported inside :func:`plot_run` (object-oriented ``Figure`` API, no pyplot,
no GUI backend), so importing this module costs nothing.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from hilbridge.nodes.runner import RunResult

__all__ = ["plot_run"]

_WHEELS = ("FL", "FR", "RL", "RR")


def plot_run(result: RunResult, path: str | Path) -> Path:
    """Write a 2x2 figure of an in-process run to ``path`` (PNG) and return the path.

    Panels: path in the plane (reference, measured, true); true tracking error norm (m,
    log scale) with the controller state; commanded vs actual FL wheel speed (drive
    dynamics, watchdog periods shaded); the observer's heading estimate error.
    """
    from matplotlib.figure import Figure

    from hilbridge.core.trajectory import make_trajectory

    robot = result.robot
    ctl = result.controller
    s = result.summary
    samples = robot.samples
    ticks = ctl.ticks
    t = np.array([r.t for r in samples])
    x = np.array([r.x for r in samples])
    y = np.array([r.y for r in samples])
    beta = np.array([r.beta for r in samples])
    xm = np.array([r.x_meas for r in samples])
    ym = np.array([r.y_meas for r in samples])
    traj = make_trajectory(ctl.params.trajectory)
    ref = traj.positions(t)

    fig = Figure(figsize=(11.0, 8.0), dpi=100, layout="constrained")
    axes = fig.subplots(2, 2)
    rms = s.get("rms_ss")
    rms_text = f"{1e3 * rms:.2f} mm" if isinstance(rms, float) and math.isfinite(rms) else "n/a"
    fig.suptitle(
        f"hilbridge demo: {s['controller']}, noise {s['noise']}, {s['mode']}, "
        f"{'ideal' if s['ideal_drives'] else 'modelled'} drives - rms_ss {rms_text}"
    )

    ax = axes[0, 0]
    if len(t):
        ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1.0, label="reference")
        ax.plot(xm, ym, color="0.75", lw=0.6, label="measured (CAN)")
        ax.plot(x, y, color="tab:blue", lw=1.3, label="robot (true)")
        ax.plot(x[0], y[0], "o", color="tab:red", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("path")
    ax.legend(fontsize=8, loc="upper right")

    ax = axes[0, 1]
    if len(t):
        err = np.hypot(x - ref[:, 0], y - ref[:, 1])
        ax.semilogy(t, np.maximum(err, 1e-6), color="tab:blue", lw=1.0, label="true error")
        ax.axvline(10.0, color="0.6", ls=":", lw=1.0)
        ax.set_ylim(1e-5, None)
    if ticks:
        ax2 = ax.twinx()
        ax2.step(
            [k.t for k in ticks],
            [k.state for k in ticks],
            where="post",
            color="tab:red",
            lw=0.8,
            alpha=0.6,
        )
        ax2.set_yticks([0, 1, 2, 3], ["INIT", "TRACK", "DEGR", "STOP"], fontsize=7)
        ax2.set_ylim(-0.3, 3.3)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("|position error| (m)")
    ax.set_title("tracking error vs ground truth (controller state in red)")

    ax = axes[1, 0]
    if ticks and len(t):
        tc = np.array([k.t for k in ticks])
        ax.plot(tc, [k.out.wheels[0].speed for k in ticks], color="0.6", lw=1.0, label="FL command")
        ax.plot(t, [r.speeds[0] for r in samples], color="tab:blue", lw=1.0, label="FL actual")
        wd = np.array([any(r.watchdog) for r in samples])
        if wd.any():
            ax.fill_between(
                t,
                0,
                1,
                where=wd,
                transform=ax.get_xaxis_transform(),
                color="tab:red",
                alpha=0.15,
                label="watchdog",
            )
    ax.set_xlabel("t (s)")
    ax.set_ylabel("wheel speed (m/s)")
    ax.set_title("drive unit FL: command vs state")
    ax.legend(fontsize=8)

    ax = axes[1, 1]
    if ticks and len(t):
        # controller tick k answers the robot's sample k (same sensor time base)
        by_t = {round(k.t * ctl.params.rate_hz): k for k in ticks}
        idx = [i for i, r in enumerate(samples) if round(r.t * ctl.params.rate_hz) in by_t]
        kk = [by_t[round(samples[i].t * ctl.params.rate_hz)] for i in idx]
        ti = t[idx]
        ax.plot(
            ti, np.sin(beta[idx]) - [k.out.p3_hat for k in kk], lw=1.0, label="sin(beta) - p3_hat"
        )
        ax.plot(
            ti, np.cos(beta[idx]) - [k.out.p4_hat for k in kk], lw=1.0, label="cos(beta) - p4_hat"
        )
    ax.set_xlabel("t (s)")
    ax.set_ylabel("estimation error")
    ax.set_title("observer (14)-(15) estimation error")
    ax.legend(fontsize=8)

    out = Path(path)
    fig.savefig(out)
    return out
