"""A CAN log decoded into time series: what ``hilbridge report`` writes and plots.

:func:`decode_log` takes each frame of a log once, in log order, through one codec (so E2E
counter errors show as rejections) into a :class:`ReportData`; :func:`write_csvs`,
:func:`tracking_errors` and :func:`summary_md` turn it into the report's files
(:mod:`hilbridge.plots.report` draws its figures).

Time ``t`` is the controller's time base (design.md): the sensor time ``k / rate`` of the
latest position frame, ``k`` advancing by ``1 + lost`` per accepted frame, so lockstep and
real-time runs plot alike.
"""

from __future__ import annotations

from typing import Any

__all__ = ["ReportData", "decode_log", "summary_md", "tracking_errors", "write_csvs"]

_WHEELS = ("FL", "FR", "RL", "RR")


class ReportData:
    """A log decoded into time series (plain lists; the plots turn them into arrays).

    Attributes
    ----------
    period : float
        Sensor period (s) of the time base.
    trajectory : TrajectorySpec or None
        The run's reference, from the sidecar's configuration; None without one (a log
        from another tool): the reference is then unknown and no tracking error is given.
    source : str
        Where ``period`` and ``trajectory`` came from (``"sidecar"`` or ``"defaults"``).
    frames : list of tuple
        ``frames.csv`` rows.
    signals : list of tuple
        ``signals.csv`` rows.
    position : dict of lists
        ``t, x, y, quality, lost`` per accepted position frame.
    commands, drives : dict of dict of lists
        Per wheel name: ``t, speed, angle, ...`` of the wheel commands / drive statuses.
    status : dict of lists
        ``t, state, error, p3_hat, p4_hat, latency_ms, overruns`` of ControllerStatus.
    rejections : list of (t, reason, id)
    counts : Counter
        Frames per message name (``"unknown"`` for IDs outside the DBC).
    lost : int
        Frames lost according to the E2E counters.
    dbc_path : str
    """

    def __init__(self) -> None:
        from collections import Counter

        self.period = 0.01
        self.trajectory: Any = None
        self.source = "defaults"
        self.frames: list[tuple[Any, ...]] = []
        self.signals: list[tuple[Any, ...]] = []
        self.position: dict[str, list[float]] = {k: [] for k in ("t", "x", "y", "quality", "lost")}
        self.commands: dict[str, dict[str, list[float]]] = {
            w: {k: [] for k in ("t", "speed", "angle", "enable", "brake")} for w in _WHEELS
        }
        self.drives: dict[str, dict[str, list[float]]] = {
            w: {k: [] for k in ("t", "speed", "angle", "enabled", "watchdog", "limit", "fault")}
            for w in _WHEELS
        }
        self.status: dict[str, list[float]] = {
            k: [] for k in ("t", "state", "error", "p3_hat", "p4_hat", "latency_ms", "overruns")
        }
        self.rejections: list[tuple[float, str, int]] = []
        self.counts: Counter[str] = Counter()
        self.lost = 0
        self.dbc_path = ""
        self.t_end = 0.0
        self.timestamps: tuple[float, float] = (0.0, 0.0)


def decode_log(contents: Any, dbc_path: str | None) -> ReportData:
    """Decode a log (:class:`hilbridge.logs.LogContents`) with the DBC into series.

    Each frame is taken once (see :func:`hilbridge.rerun.single_view`) and decoded in log
    order by one codec, so E2E counter errors show as rejections.

    Raises
    ------
    hilbridge.rerun.DbcMismatchError
        The sidecar records another DBC.
    hilbridge.rerun.RerunError
        No frame of the log is in the DBC.
    """
    from hilbridge.codec import (
        Codec,
        ControllerStatusFrame,
        DriveStatusFrame,
        PositionFrame,
        Rejection,
        WheelCommandFrame,
    )
    from hilbridge.rerun import RerunError, check_dbc, setup_from_sidecar, single_view

    codec = Codec(dbc_path)
    check_dbc(contents.sidecar, codec)
    setup = setup_from_sidecar(contents.sidecar)
    data = ReportData()
    data.period = 1.0 / setup.params.rate_hz
    data.trajectory = setup.params.trajectory if setup.source == "sidecar" else None
    data.source = setup.source
    data.dbc_path = str(codec.dbc_path)
    msgs = contents.messages
    data.timestamps = (msgs[0].timestamp, msgs[-1].timestamp)
    period = data.period
    k: int | None = None
    known = 0
    for index, msg in single_view(msgs, codec):
        item = codec.decode(msg)
        name = codec.message_name(msg.arbitration_id) or "unknown"
        if isinstance(item, PositionFrame):
            k = 0 if k is None else k + 1 + item.lost
        t = k * period if k is not None else float("nan")
        direction = "Rx" if msg.is_rx else "Tx"
        payload = bytes(msg.data).hex(" ").upper()
        fid = f"0x{msg.arbitration_id:03X}"
        data.counts[name] += 1
        status = item.reason if isinstance(item, Rejection) else "ok"
        raw = codec.signal_values(msg)
        if raw is not None:
            message, sigs = raw
            for sig, value, unit in sigs:
                data.signals.append(
                    (index, msg.timestamp, t, f"{message}.{sig}", message, sig, value, unit, status)
                )
        if isinstance(item, Rejection):
            data.rejections.append((t, item.reason, msg.arbitration_id))
            data.frames.append(
                (index, msg.timestamp, t, fid, name, direction, item.reason, item.detail, payload)
            )
            if item.reason != "unknown_id":
                known += 1
            continue
        known += 1
        data.frames.append((index, msg.timestamp, t, fid, name, direction, "ok", "", payload))
        data.lost += int(getattr(item, "lost", 0) or 0)
        if isinstance(item, PositionFrame):
            p = data.position
            for key, v in (("t", t), ("x", item.x), ("y", item.y)):
                p[key].append(v)
            p["quality"].append(item.quality)
            p["lost"].append(item.lost)
        elif isinstance(item, WheelCommandFrame):
            c = data.commands[item.unit.name]
            for key, v in (("t", t), ("speed", item.speed), ("angle", item.angle)):
                c[key].append(v)
            c["enable"].append(float(item.enable))
            c["brake"].append(float(item.brake))
        elif isinstance(item, DriveStatusFrame):
            d = data.drives[item.unit.name]
            for key, v in (("t", t), ("speed", item.speed), ("angle", item.angle)):
                d[key].append(v)
            for key in ("enabled", "watchdog", "limit", "fault"):
                d[key].append(float(getattr(item, key)))
        elif isinstance(item, ControllerStatusFrame):
            s = data.status
            s["t"].append(t)
            s["state"].append(int(item.state))
            for key in ("error", "p3_hat", "p4_hat", "latency_ms", "overruns"):
                s[key].append(float(getattr(item, key)))
    if known == 0:
        ids = sorted({m.arbitration_id for m in msgs})
        shown = ", ".join(f"0x{i:X}" for i in ids[:12]) + (" ..." if len(ids) > 12 else "")
        raise RerunError(
            f"none of its {len(msgs)} frames is in the DBC {codec.dbc_path} "
            f"(IDs seen: {shown}); recorded with another DBC?"
        )
    data.t_end = (k or 0) * period
    return data


def write_csvs(data: ReportData, out: Any) -> None:
    """Write ``frames.csv`` and ``signals.csv`` into directory ``out``."""
    import csv
    from pathlib import Path

    out = Path(out)
    with (out / "frames.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["index", "timestamp", "t", "id", "message", "dir", "status", "detail", "data"])
        w.writerows(data.frames)
    with (out / "signals.csv").open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(
            ["index", "timestamp", "t", "name", "message", "signal", "value", "unit", "status"]
        )
        w.writerows(data.signals)


def tracking_errors(data: ReportData) -> tuple[Any, Any]:
    """``(t, e)``: measured position minus reference, ``e`` of shape (n, 2) (m).

    Raises
    ------
    ValueError
        The reference is unknown (``data.trajectory`` is None: no sidecar).
    """
    import numpy as np

    from hilbridge.core.trajectory import make_trajectory

    if data.trajectory is None:
        raise ValueError("the reference path is unknown (no sidecar)")
    traj = make_trajectory(data.trajectory)
    t = np.asarray(data.position["t"], dtype=float)
    xy = np.column_stack([data.position["x"], data.position["y"]]) if len(t) else np.zeros((0, 2))
    ref = traj.positions(t)
    return t, xy - ref


def summary_md(data: ReportData, contents: Any, files: list[str], t_ss: float) -> str:
    """The Markdown summary of a report."""
    import math
    from collections import Counter

    from hilbridge.core.metrics import max_ss, rms_ss
    from hilbridge.core.safety import ControllerState
    from hilbridge.logs import UPGRADE_NOTES

    side = contents.sidecar or {}
    run = side.get("run") or {}
    if data.trajectory is not None:
        t, e = tracking_errors(data)

    def mm(v: float) -> str:
        return f"{v * 1e3:.2f} mm" if math.isfinite(v) else "n/a"

    lines = [f"# hilbridge report: {contents.path.name}", ""]
    lines.append(f"- log: `{contents.path}` ({len(contents.messages)} frames)")
    if not contents.complete:
        lines.append(f"- **incomplete log**: {contents.problem}")
    if side:
        versions = side.get("versions")
        versions = versions if isinstance(versions, dict) else {}
        lines.append(
            f"- recorded by `hilbridge {run.get('command', '?')}` on {side.get('created', '?')}"
            f" (hilbridge {versions.get('hilbridge')}, python-can {versions.get('python-can')})"
        )
        cfg = (run.get("config") or {}).get("controller") or {}
        lines.append(
            f"- controller {cfg.get('controller', '?')}, mode {_mode(run)}, "
            f"rate {1.0 / data.period:g} Hz, noise "
            f"{((run.get('config') or {}).get('noise') or {}).get('kind', '?')}"
        )
        for upgrade in side.get(UPGRADE_NOTES) or ():
            lines.append(f"- recorded by an older hilbridge: {upgrade}")
        dbc = side.get("dbc") or {}
        if dbc.get("sha256"):
            lines.append(f"- DBC `{data.dbc_path}`, sha256 {dbc['sha256'][:16]}... (matches)")
    else:
        lines.append(
            f"- no sidecar (a log from another tool): the time base assumes the default rate "
            f"({1.0 / data.period:g} Hz); the reference path is unknown"
        )
    span = data.timestamps[1] - data.timestamps[0]
    lines.append(
        f"- sensor time 0 .. {data.t_end:.2f} s ({len(data.position['t'])} positions); "
        f"recorded timestamps span {span:.2f} s"
    )
    lines += ["", "## Tracking (measured position against the reference)", ""]
    if data.trajectory is None:
        lines.append(
            "- not computed: without the run's sidecar the reference path is unknown "
            "(give the recording's sidecar with --sidecar)"
        )
    else:
        lines.append(
            f"- reference: {data.trajectory.kind} ({data.source}); steady state "
            f"(t >= {t_ss:g} s): rms {mm(rms_ss(t, e, t_ss))}, max {mm(max_ss(t, e, t_ss))}"
        )
        lines.append(f"- whole run: rms {mm(rms_ss(t, e, -math.inf))}")
    if data.status["t"]:
        err = data.status["error"]
        lines.append(f"- controller's own error (ControllerStatus): last {mm(err[-1])}")
    lines += ["", "## Frames", "", "| message | frames |", "|---|---|"]
    for name, n in sorted(data.counts.items()):
        lines.append(f"| {name} | {n} |")
    reasons = Counter(r for _, r, _ in data.rejections)
    lines += [
        "",
        f"- rejected: {sum(reasons.values())}"
        + (
            " (" + ", ".join(f"{r} {n}" for r, n in sorted(reasons.items())) + ")"
            if reasons
            else ""
        ),
    ]
    lines.append(f"- lost (E2E counter gaps): {data.lost}")
    trips = {w: int(sum(d["watchdog"])) for w, d in data.drives.items() if d["watchdog"]}
    if trips:
        lines.append(
            "- drive status frames with the watchdog flag: "
            + ", ".join(f"{w} {n}" for w, n in trips.items())
        )
    states = data.status["state"]
    if states:
        changes = [(data.status["t"][0], states[0])]
        for tk, s in zip(data.status["t"][1:], states[1:], strict=True):
            if s != changes[-1][1]:
                changes.append((tk, s))
        lines += ["", "## Controller state (ControllerStatus)", ""]
        for tk, s in changes[:30]:
            when = f"t = {tk:.2f} s" if math.isfinite(tk) else "before the first position"
            lines.append(f"- {when}: {ControllerState(int(s)).name}")
        if len(changes) > 30:
            lines.append(f"- ... {len(changes) - 30} more changes")
    lines += ["", "## Files", ""] + [f"- [{f}]({f})" for f in files if f != "summary.md"]
    return "\n".join(lines) + "\n"


def _mode(run: dict[str, Any]) -> str:
    if run.get("mode"):
        return str(run["mode"])
    if "lockstep" in run:
        return "lockstep" if run["lockstep"] else "realtime"
    return "?"
