"""One sweep row: the task a Dask worker runs (no Dask here, only hilbridge's own code).

:func:`run_row` is a pure function of its :class:`Task`: the offline simulator
(:func:`hilbridge.core.simulate.simulate`) or the lockstep HIL loop over python-can's
virtual bus (:func:`hilbridge.nodes.runner.run_in_process`), then the metrics. The result
is one flat row: identity, every configuration parameter (dotted names) and every metric.
No wall-clock figure goes into a row, so the rows are the same however they are scheduled.
"""

from __future__ import annotations

import json
import math
import traceback
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from hilbridge import __version__
from hilbridge.config import Config, to_mapping

if TYPE_CHECKING:
    from hilbridge.core.params import SimParams

__all__ = ["Task", "METRICS", "run_row", "param_columns", "error_metrics", "sim_params"]

#: Metric columns of every row (NaN where a mode has no such figure).
METRICS = (
    "rms_ss",  # true position error norm, RMS over t >= t_ss (m)
    "max_ss",  # its maximum (m)
    "rms_meas_ss",  # measured position vs reference, RMS over t >= t_ss (m)
    "est_rms_ss",  # heading estimate error norm |(sin, cos) - (p3_hat, p4_hat)|, RMS
    "final_error",  # true error norm at the last sample (m)
    "t_converge",  # s: from then on the true error stays < converge_tol; NaN if never
    "saturated_ticks",  # controller ticks with a limit hit (wheel speed, steering, ...)
    "saturated_fraction",  # saturated_ticks / ticks
    "ticks",  # controller ticks
    "safe_stops",  # HIL: controller SAFE_STOP entries (0 in sim)
    "watchdog_trips",  # HIL: drive command watchdog trips (0 in sim)
    "lockstep_timeouts",  # HIL: robot waits for commands that timed out (0 in sim)
)

#: Wall-clock wait (s) of each HIL node for the other before it gives up on lockstep.
HIL_LOCKSTEP_TIMEOUT = 30.0

#: Config sections a sweep does not record (the sweep sets the bus and the timing itself).
_SKIP_SECTIONS = ("bus", "timing")


@dataclass(frozen=True)
class Task:
    """What one worker runs: a row's identity, its configuration and the run settings."""

    row_id: str
    seed: int
    mode: str
    duration: float
    t_ss: float
    converge_tol: float
    config: Config


def _flat(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out.update(_flat(v, key))
        elif isinstance(v, list):
            out[key] = json.dumps(v)  # per-wheel arrays: one string column, CSV and Parquet
        else:
            out[key] = v
    return out


def param_columns(config: Config) -> dict[str, Any]:
    """Every parameter of ``config`` as dotted columns (arrays as JSON text)."""
    table = {k: v for k, v in to_mapping(config).items() if k not in _SKIP_SECTIONS}
    return _flat(table)


def error_metrics(
    t: ArrayLike,
    e_true: ArrayLike,
    e_meas: ArrayLike,
    e_est: ArrayLike | None,
    saturated: ArrayLike,
    t_ss: float,
    converge_tol: float,
) -> dict[str, float]:
    """The error metrics of one run.

    Parameters
    ----------
    t : array, shape (n,)
        Controller sample times (s).
    e_true, e_meas : array, shape (n, 2)
        True / measured position minus reference (m).
    e_est : array, shape (n, 2), optional
        Heading estimate error ``(sin beta - p3_hat, cos beta - p4_hat)``.
    saturated : array of bool, shape (m,)
        Per controller tick: a limit was hit.
    t_ss : float
        Start of the steady-state window (s).
    converge_tol : float
        Convergence band of the true error norm (m).
    """
    t_a = np.asarray(t, dtype=float)
    n_true = np.linalg.norm(np.asarray(e_true, dtype=float).reshape(-1, 2), axis=1)
    n_meas = np.linalg.norm(np.asarray(e_meas, dtype=float).reshape(-1, 2), axis=1)
    ss = t_a >= t_ss - 1e-9

    def rms(x: np.ndarray) -> float:
        w = x[ss]
        return float(np.sqrt(np.mean(w * w))) if w.size else math.nan

    out = {
        "rms_ss": rms(n_true),
        "max_ss": float(np.max(n_true[ss])) if ss.any() else math.nan,
        "rms_meas_ss": rms(n_meas),
        "est_rms_ss": math.nan,
        "final_error": float(n_true[-1]) if n_true.size else math.nan,
        "t_converge": math.nan,
    }
    if e_est is not None:
        out["est_rms_ss"] = rms(np.linalg.norm(np.asarray(e_est, dtype=float), axis=1))
    finite = np.isfinite(n_true)
    bad = np.flatnonzero(~finite | (n_true >= converge_tol))
    if n_true.size and finite.all():
        if bad.size == 0:
            out["t_converge"] = float(t_a[0])
        elif bad[-1] + 1 < n_true.size:
            out["t_converge"] = float(t_a[bad[-1] + 1])
    sat = np.asarray(saturated, dtype=bool)
    out["saturated_ticks"] = int(sat.sum())
    out["saturated_fraction"] = float(sat.mean()) if sat.size else math.nan
    out["ticks"] = int(sat.size)
    return out


def sim_params(config: Config, duration: float, t_ss: float) -> SimParams:
    """The offline simulation of ``config``: the robot node's plant, without the bus.

    Initial pose and integration substeps come from ``robot``, the drive units from
    ``drive``, the sensor from ``noise``: the same models the virtual robot runs.
    """
    from hilbridge.core.params import SimParams

    r = config.robot
    return SimParams(
        duration=duration,
        x0=r.x0,
        y0=r.y0,
        beta0=r.beta0,
        substeps=r.substeps,
        t_ss=t_ss,
        controller=config.controller,
        noise=config.noise,
        drive=config.drive,
        model_error=config.model_error,
    )


def _run_sim(task: Task) -> dict[str, Any]:
    from hilbridge.core.simulate import simulate

    res = simulate(sim_params(task.config, task.duration, task.t_ss))
    m = error_metrics(
        res.t,
        np.column_stack([res.e_x, res.e_y]),
        np.column_stack([res.x_meas - res.x_d, res.y_meas - res.y_d]),
        np.column_stack([res.est_p3, res.est_p4]),
        res.saturated,
        task.t_ss,
        task.converge_tol,
    )
    m.update(safe_stops=0, watchdog_trips=0, lockstep_timeouts=0)
    return m


def _run_hil(task: Task) -> dict[str, Any]:
    from hilbridge.core.safety import ControllerState
    from hilbridge.core.trajectory import make_trajectory
    from hilbridge.nodes.runner import RunConfig, run_in_process

    cfg = task.config
    run = run_in_process(
        RunConfig.from_config(
            cfg,
            duration=task.duration,
            lockstep=True,
            # one channel per row: rows in one worker process never share a virtual bus
            bus={"interface": "virtual", "channel": f"hilbridge-sweep-{task.row_id}"},
            t_ss=task.t_ss,
            budget=1.0,  # lockstep: latency is not a result here; no overrun log spam
            # a starved machine (a busy cluster node) must not push a run out of lockstep
            lockstep_timeout=HIL_LOCKSTEP_TIMEOUT,
        )
    )
    samples = run.robot.samples
    rate = cfg.controller.rate_hz
    traj = make_trajectory(cfg.controller.trajectory)
    # sample k is compared with the controller's reference at its own time k / rate
    t = np.arange(len(samples)) * (1.0 / rate)
    ref = np.array([tuple(traj.ref(float(tk))[:2]) for tk in t]).reshape(-1, 2)
    truth = np.array([(s.x, s.y) for s in samples]).reshape(-1, 2)
    meas = np.array([(s.x_meas, s.y_meas) for s in samples]).reshape(-1, 2)
    ticks = run.controller.ticks
    est = np.full((len(samples), 2), np.nan)
    for tick in ticks:
        k = round(tick.t * rate)
        if 0 <= k < len(samples):
            b = samples[k].beta
            est[k] = (math.sin(b) - tick.out.p3_hat, math.cos(b) - tick.out.p4_hat)
    est_ok = est[np.isfinite(est).all(axis=1)]
    m = error_metrics(
        t,
        truth - ref,
        meas - ref,
        None,
        [tick.out.saturated for tick in ticks],
        task.t_ss,
        task.converge_tol,
    )
    if est_ok.size:
        m["est_rms_ss"] = error_metrics(
            t[np.isfinite(est).all(axis=1)],
            est_ok,
            est_ok,
            None,
            [],
            task.t_ss,
            task.converge_tol,
        )["rms_ss"]
    s = run.summary
    # on a virtual bus with no fault injected, a stale sensor in lockstep can only be the
    # controller's wall-clock wait running out (a starved machine), not the plant
    m["stale_stops"] = sum(
        1
        for tr in run.controller.safety.transitions
        if tr.to_state is ControllerState.SAFE_STOP and tr.reason.startswith("sensor stale")
    )
    m.update(
        safe_stops=int(s["safe_stops"]),
        watchdog_trips=int(s["watchdog_trips"]),
        lockstep_timeouts=int(s["lockstep_timeouts"]),
    )
    return m


def run_row(task: Task) -> dict[str, Any]:
    """Run one row and return it as a flat dict.

    Columns: ``row_id``, ``seed``, ``mode``, ``duration``, ``t_ss``, ``converge_tol``,
    ``hilbridge_version``, every parameter (:func:`param_columns`), every metric of
    :data:`METRICS`, and ``error`` ("" when the run completed; else the exception, with
    the metrics NaN: a run that raises is a finding too, and the sweep goes on; or, in
    HIL mode, the lockstep timeouts that make the row irreproducible, metrics kept).
    """
    row: dict[str, Any] = {
        "row_id": task.row_id,
        "seed": task.seed,
        "mode": task.mode,
        "duration": task.duration,
        "t_ss": task.t_ss,
        "converge_tol": task.converge_tol,
        "hilbridge_version": __version__,
    }
    row.update(param_columns(task.config))
    try:
        m = _run_sim(task) if task.mode == "sim" else _run_hil(task)
        error = ""
        waits = int(m.get("lockstep_timeouts", 0)) + int(m.get("stale_stops", 0))
        if waits > 0:
            # a node stopped waiting for the other (a starved machine): the run is no
            # longer lockstep, so not reproducible; `--retry-errors` runs it again
            error = (
                f"LockstepTimeout: {waits} lockstep waits timed out "
                "(machine too slow; this row is not deterministic)"
            )
    except Exception as exc:  # noqa: BLE001 - recorded in the row, the sweep goes on
        m = {}
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        where = f" at {last[0].filename.rsplit('/', 1)[-1]}:{last[0].lineno}" if last else ""
        error = f"{type(exc).__name__}: {exc}{where}"
    for name in METRICS:
        v = m.get(name, math.nan)
        row[name] = float(v) if name not in _INT_METRICS else (int(v) if v == v else -1)
    row["error"] = error
    return row


_INT_METRICS = {"saturated_ticks", "ticks", "safe_stops", "watchdog_trips", "lockstep_timeouts"}
