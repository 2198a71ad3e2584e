"""``hilbridge demo``: the controller and the virtual robot together on one bus.

Examples::

    hilbridge demo                                  # 30 s simulated, default bus, plot + log
    hilbridge demo --lockstep --noise fast --json   # deterministic, as fast as possible
    hilbridge demo --realtime --duration 10         # wall-clock timing (e.g. on vcan0)

Timing mode: ``--lockstep`` / ``--realtime``, else ``timing.mode`` of the configuration
(default ``auto``: lockstep on the in-process virtual bus, real time on any other bus).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
from pathlib import Path
from typing import Any

from hilbridge.commands.common import (
    add_common_arguments,
    add_quiet_argument,
    bus_kwargs,
    check_options,
    install_stop_handlers,
    load_run_config,
    open_run_log,
    print_json,
    progress_wanted,
    steady_state_text,
    timing_mode,
    warn,
)
from hilbridge.errors import CommandError
from hilbridge.jsonable import jsonable


def add_subparser(subparsers: Any) -> None:
    """Register ``demo`` on the dispatcher's subparsers."""
    p = subparsers.add_parser(
        "demo",
        help="controller + virtual robot on one bus: summary, CAN log and plot",
        description="Run the controller and the virtual robot together on the default bus "
        "(SocketCAN vcan0 if present, else python-can's in-process virtual bus). Prints a "
        "summary (true tracking error against ground truth over t >= 10 s, frames, "
        "rejections, watchdog events, latency, bus load) and writes a CAN log and a PNG "
        "plot to --out. Lockstep by default on the virtual bus, real time elsewhere.",
    )
    add_common_arguments(p, node="demo")
    p.add_argument(
        "--out",
        metavar="DIR",
        default="hilbridge-out",
        help="directory for run.blf (+ .json sidecar) and run.png (default ./hilbridge-out)",
    )
    p.add_argument("--no-plot", action="store_true", help="skip the PNG (and matplotlib)")
    add_quiet_argument(p)
    p.add_argument(
        "--outage",
        metavar="START:DURATION",
        default=None,
        help="the localisation sensor falls silent for DURATION s from START s, e.g. 12:0.5 "
        "(default: none)",
    )
    p.set_defaults(func=run)


def _text_summary(s: dict[str, Any]) -> str:
    def mm(v: float | None) -> str:
        return "n/a" if v is None or not math.isfinite(v) else f"{v * 1e3:.2f} mm"

    rej = s["rejections"]
    steady = steady_state_text(
        s["sim_s"],
        s["t_ss"],
        f"rms {mm(s['rms_ss'])}, max {mm(s['max_ss'])}; measured rms {mm(s['rms_meas_ss'])}",
    )
    lines = [
        f"hilbridge demo: {s['trajectory']}, {s['controller']} controller, noise {s['noise']}, "
        f"{s['mode']}, bus {s['bus']}, {'ideal' if s['ideal_drives'] else 'modelled'} drives",
        f"  simulated {s['sim_s']:.2f} s in {s['wall_s']:.2f} s wall (x{s['wall_per_sim']:.3f})"
        + ("; INTERRUPTED (SIGINT/SIGTERM) before the end" if s.get("interrupted") else ""),
        f"  tracking error (true, t >= {s['t_ss']:g} s): {steady}",
        f"  frames: {s['frames_tx']} sent, {s['frames_rx']} received, {s['rejected']} rejected"
        + (f" {rej}" if s["rejected"] else "")
        + f", {s['lost_frames']} lost",
        f"  watchdog trips: {s['watchdog_trips']}; controller safe stops: {s['safe_stops']}; "
        f"final state {s['controller_state']}",
        f"  tick latency p50 {s['latency_p50_ms']:.3f} ms, p99 {s['latency_p99_ms']:.3f} ms, "
        f"overruns {s['overruns']} (budget {s['budget_ms']:.1f} ms)",
        f"  bus load (observed, worst-case stuffing at {s['bus_bitrate'] // 1000} kbit/s): "
        f"{100 * s['bus_load']:.1f} %",
    ]
    if s.get("log"):
        lines.append(f"  CAN log: {s['log']}")
    if s.get("plot"):
        lines.append(f"  plot: {s['plot']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    """Run the demo; returns the exit status."""
    from hilbridge.codec import default_dbc_path
    from hilbridge.logs import LogError
    from hilbridge.nodes.runner import RunConfig, run_in_process

    config = load_run_config(args)
    check_options(args)
    bus = bus_kwargs(args, config)
    mode = timing_mode(args, config, bus)
    duration = 30.0 if args.duration is None else args.duration
    budget = None if args.budget_ms is None else args.budget_ms / 1e3
    # the observed bus load is a fraction of the bus's own bit rate (flag, else [bus])
    bitrate = int(bus.get("bitrate") or config.bus.bitrate)
    outage = None
    if args.outage is not None:
        try:
            start, length = (float(v) for v in args.outage.split(":"))
        except ValueError:
            raise CommandError(
                f"--outage: want START:DURATION in s (e.g. 12:0.5), got {args.outage!r}"
            ) from None
        if not (math.isfinite(start) and start >= 0 and math.isfinite(length) and length > 0):
            raise CommandError(f"--outage: want START >= 0 and DURATION > 0 s, got {args.outage!r}")
        outage = (start, length)
    cfg = RunConfig.from_config(
        config,
        duration=duration,
        lockstep=mode == "lockstep",
        bus=bus,
        budget=budget,
        outage=outage,
        drives=config.drives,
    )
    out = Path(args.out)
    log_path = args.log if args.log else str(out / "run.blf")
    if not args.no_plot or not args.log:
        if out.exists() and not out.is_dir():
            raise CommandError(f"--out {out}: is a file, not a directory")
        try:  # before the run, whose results a failing plot directory must not cost
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CommandError(f"--out {out}: {exc}") from exc
    stop = threading.Event()
    interrupted = install_stop_handlers(stop)

    try:
        run_log = open_run_log(
            log_path,
            {
                "command": "demo",
                "mode": mode,
                "duration": duration,
                "bus": bus,
                "config": config,
            },
            default_dbc_path(),
        )
    except (LogError, OSError) as exc:
        raise CommandError(f"--log {log_path}: {exc}") from exc

    bar = None
    on_period = None
    if progress_wanted(args):
        from tqdm import tqdm

        n = math.floor(duration * config.controller.rate_hz + 1e-9) + 1
        bar = tqdm(total=n, unit="period", file=sys.stderr, leave=False, desc="demo")

        def on_period(robot: Any) -> None:
            if robot.k % 50 == 0:
                bar.update(robot.k - bar.n)

    try:
        result = run_in_process(
            cfg, listeners=[run_log], on_period=on_period, stop=stop, bitrate=bitrate
        )
    except BaseException:
        run_log.close()
        raise
    finally:
        if bar is not None:
            bar.close()
    summary = result.summary
    summary["trajectory"] = config.controller.trajectory.kind
    summary["t_ss"] = cfg.t_ss
    summary["interrupted"] = interrupted.is_set()
    status = 0
    try:
        run_log.close()
        summary["log"] = log_path
    except LogError as exc:
        warn("demo", str(exc))
        summary["log"] = None
        status = 1
    summary["plot"] = None
    if not args.no_plot:
        from hilbridge.plots.run import plot_run

        png = out / "run.png"
        try:
            plot_run(result, png)
            summary["plot"] = str(png)
        except OSError as exc:
            warn("demo", f"--out {out}: cannot write the plot: {exc}")
            status = 1
    # a normal end is not a fault: the run's duration was over, or the user stopped it
    summary["stopped_by"] = interrupted.name if interrupted.is_set() else "duration"
    if args.json:
        print_json(summary)
    else:
        print(_text_summary(jsonable(summary)))
    return status
