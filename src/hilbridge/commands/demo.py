"""``hilbridge demo``: the controller and the virtual robot together on one bus.

Examples::

    hilbridge demo                                  # 30 s simulated, default bus, plot + log
    hilbridge demo --lockstep --noise fast --json   # deterministic, as fast as possible
    hilbridge demo --realtime --duration 10         # wall-clock timing (e.g. on vcan0)

Timing mode: ``--lockstep`` / ``--realtime``; without either, ``timing.mode`` from
``--config`` / ``--set`` if given there, else lockstep on python-can's in-process
``virtual`` bus (nothing outside the process can watch it, and 30 s take a few seconds)
and real time on any other bus (SocketCAN vcan0 / can0, where ``candump`` is watching).

This module also holds the option helpers shared by ``hilbridge controller`` and
``hilbridge robot``; it imports nothing heavy at module level.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hilbridge.config import Config

CONTROLLERS = ("smc", "dfl", "pid")
NOISES = ("none", "slow", "fast")


# --------------------------------------------------------------------------- shared options


def add_common_arguments(p: argparse.ArgumentParser, *, node: str) -> None:
    """Options shared by ``demo``, ``controller`` and ``robot``."""
    from hilbridge.config import add_config_arguments
    from hilbridge.transport import add_bus_arguments

    g = p.add_argument_group("run")
    g.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="run length (s): simulated time in lockstep, wall time in real time"
        + (" (default 30)" if node == "demo" else " (default: until SIGINT/SIGTERM)"),
    )
    mode = g.add_mutually_exclusive_group()
    mode.add_argument(
        "--lockstep",
        dest="mode",
        action="store_const",
        const="lockstep",
        help="deterministic: one sensor period at a time, as fast as the machine allows",
    )
    mode.add_argument(
        "--realtime",
        dest="mode",
        action="store_const",
        const="realtime",
        help="wall-clock timing: the sensor publishes on absolute deadlines",
    )
    g.add_argument("--json", action="store_true", help="print one JSON object at exit")
    g.add_argument(
        "--drives",
        choices=("dbc", "cia402", "odrive"),
        default=None,
        help="drive protocol: our DBC frames (default), CiA 402 or ODrive CANSimple "
        "(drives.protocol of --config; docs/drives.md)",
    )
    g.add_argument(
        "--log",
        metavar="FILE",
        default=None,
        help="record all traffic (format by suffix: .blf .asc .log .trc .csv) + FILE.json",
    )
    if node in ("demo", "controller"):
        g.add_argument(
            "--controller",
            choices=CONTROLLERS,
            default=None,
            help="control law (default smc, or controller.controller of --config)",
        )
        g.add_argument(
            "--budget-ms",
            type=float,
            default=None,
            metavar="MS",
            help="tick latency budget for overrun counting (default: half a sensor period)",
        )
    if node in ("demo", "robot"):
        g.add_argument("--noise", choices=NOISES, default=None, help="sensor noise case")
        g.add_argument("--sigma", type=float, default=None, metavar="M", help="Gaussian noise (m)")
        g.add_argument("--seed", type=int, default=None, help="seed of the Gaussian noise")
        g.add_argument(
            "--ideal-drives",
            action="store_true",
            default=None,
            help="wheel state = command (no drive dynamics): compare with `hilbridge sim`",
        )
    add_config_arguments(p)
    add_bus_arguments(p)


def load_run_config(args: argparse.Namespace) -> Config:
    """``--config`` + ``--set`` + this command's flags -> a validated Config."""
    from hilbridge.config import config_from_args

    dotted: dict[str, object] = {}
    for flag, key in (
        ("controller", "controller.controller"),
        ("noise", "noise.kind"),
        ("sigma", "noise.sigma"),
        ("seed", "noise.seed"),
        ("ideal_drives", "drive.ideal"),
        ("drives", "drives.protocol"),
    ):
        value = getattr(args, flag, None)
        if value is not None:
            dotted[key] = value
    config = config_from_args(args, **dotted)
    if config.drives.protocol != "dbc":
        # the ID plan is checked at load: an overlap (IdPlanError, a ValueError) names
        # both users of the ID
        from hilbridge.codec import Codec
        from hilbridge.drives.plan import check_plan

        check_plan(config.drives, Codec())
    return config


def check_options(args: argparse.Namespace) -> str | None:
    """The one-line error for a bad numeric option of ``demo``/``controller``/``robot``, or None.

    ``--duration``, ``--budget-ms``, ``--lockstep-timeout`` and ``--bitrate`` must be > 0,
    ``--wait-controller`` >= 0; NaN is refused everywhere and infinity where a run would
    otherwise never end or a figure would be meaningless.
    """
    duration = getattr(args, "duration", None)
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        return f"--duration: must be a finite number > 0 s, got {duration}"
    budget_ms = getattr(args, "budget_ms", None)
    if budget_ms is not None and not (math.isfinite(budget_ms) and budget_ms > 0):
        return f"--budget-ms: must be a finite number > 0 ms, got {budget_ms}"
    timeout = getattr(args, "lockstep_timeout", None)
    if timeout is not None and not timeout > 0:  # also refuses NaN
        return f"--lockstep-timeout: must be > 0 s, got {timeout}"
    wait = getattr(args, "wait_controller", None)
    if wait is not None and not wait >= 0:
        return f"--wait-controller: must be >= 0 s, got {wait}"
    bitrate = getattr(args, "bitrate", None)
    if bitrate is not None and not bitrate > 0:
        return f"--bitrate: must be > 0 bit/s, got {bitrate}"
    return None


def bus_kwargs(args: argparse.Namespace, config: Config) -> dict[str, Any]:
    """Bus options: command-line flags, then ``[bus]`` of the config, then python-can's.

    A command-line ``--interface`` replaces the config's bus as a whole; ``--channel`` or
    ``--bitrate`` alone amend it.
    """
    from hilbridge.transport import resolve_bus_kwargs

    keys = ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing")
    explicit: dict[str, Any] = {k: getattr(args, k) for k in keys if k in args}
    explicit.update(getattr(args, "bus_kwargs", None) or {})
    base = {} if "interface" in explicit else config.bus.bus_kwargs()
    return resolve_bus_kwargs({**base, **explicit})


def timing_mode(args: argparse.Namespace, config: Config, bus: dict[str, Any]) -> str:
    """``lockstep`` or ``realtime`` (see the module docstring for the rule)."""
    from hilbridge.transport import is_in_process

    if getattr(args, "mode", None):
        return str(args.mode)
    if _mode_configured(args):
        return config.timing.mode
    return "lockstep" if is_in_process(bus) else "realtime"


def _mode_configured(args: argparse.Namespace) -> bool:
    if any(s.replace(" ", "").startswith("timing.mode=") for s in args.config_set or ()):
        return True
    if args.config:
        import tomllib

        try:
            table = tomllib.loads(Path(args.config).read_text(encoding="utf-8"))
        except (OSError, tomllib.TOMLDecodeError):
            return False  # already validated by load_config
        timing = table.get("timing")
        return isinstance(timing, dict) and "mode" in timing
    return False


def install_stop_handlers(stop: threading.Event) -> threading.Event:
    """SIGINT / SIGTERM set ``stop``: the loops finish their period and exit cleanly.

    Returns an event that is set only by such a signal (``stop`` may be set by the run).
    """
    interrupted = threading.Event()

    def handler(signum: int, frame: object) -> None:
        interrupted.set()
        stop.set()

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
    return interrupted


def open_run_log(path: str, metadata: dict[str, Any], dbc_path: object) -> Any:
    """A RunLog (hilbridge.logs) at ``path``; parent directories are created."""
    from hilbridge.logs import RunLog

    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return RunLog(path, {**metadata, "dbc_path": str(dbc_path)})


class CommandError(Exception):
    """A start-up failure a node command reports as one line (exit status 2)."""


@dataclass
class NodeIO:
    """What a node command opens before its node runs: codec, optional run log, bus."""

    codec: Any
    run_log: Any
    bus: Any
    status: int = 0  # 1 when the run log could not be closed cleanly


@contextmanager
def node_io(
    args: argparse.Namespace, config: Config, command: str, kwargs: dict[str, Any], mode: str
) -> Iterator[NodeIO]:
    """Open the codec, the ``--log`` run log and the bus for one node; close them after.

    Raises
    ------
    CommandError
        The DBC, the log file or the bus could not be opened (nothing is left open).
    """
    import can

    from hilbridge.codec import Codec, CodecError
    from hilbridge.logs import LogError
    from hilbridge.transport import open_bus

    try:
        codec = Codec()
    except CodecError as exc:
        raise CommandError(str(exc)) from exc
    run_log = None
    if args.log:
        try:
            run_log = open_run_log(
                args.log,
                {"command": command, "mode": mode, "bus": kwargs, "config": config},
                codec.dbc_path,
            )
        except (LogError, OSError) as exc:
            raise CommandError(f"--log {args.log}: {exc}") from exc
    try:
        bus = open_bus(**kwargs)
    except can.CanError as exc:  # its message names the bus
        if run_log is not None:
            run_log.close()
        raise CommandError(str(exc)) from exc
    io = NodeIO(codec, run_log, bus)
    try:
        yield io
    finally:
        bus.shutdown()
        if run_log is not None:
            try:
                run_log.close()
            except LogError as exc:
                print(f"hilbridge: warning: {exc}", file=sys.stderr)
                io.status = 1


def jsonable(value: Any) -> Any:
    """Replace non-finite floats by None (strict JSON) recursively."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    return value


def print_json(obj: dict[str, Any]) -> None:
    """One JSON object on stdout."""
    print(json.dumps(jsonable(obj), sort_keys=False))


def fail(message: str) -> int:
    """Print a one-line error to stderr and return exit status 2."""
    print(f"hilbridge: error: {message}", file=sys.stderr)
    return 2


# --------------------------------------------------------------------------- demo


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
    p.set_defaults(func=run)


def _text_summary(s: dict[str, Any]) -> str:
    def mm(v: float | None) -> str:
        return "n/a" if v is None or not math.isfinite(v) else f"{v * 1e3:.2f} mm"

    rej = s["rejections"]
    lines = [
        f"hilbridge demo: {s['controller']} controller, noise {s['noise']}, {s['mode']}, "
        f"bus {s['bus']}, {'ideal' if s['ideal_drives'] else 'modelled'} drives",
        f"  simulated {s['sim_s']:.2f} s in {s['wall_s']:.2f} s wall (x{s['wall_per_sim']:.3f})",
        f"  tracking error (true, t >= 10 s): rms {mm(s['rms_ss'])}, max {mm(s['max_ss'])}; "
        f"measured rms {mm(s['rms_meas_ss'])}",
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
    from hilbridge.codec import CodecError, default_dbc_path
    from hilbridge.config import ConfigError

    try:
        config = load_run_config(args)
    except (ConfigError, ValueError) as exc:
        return fail(str(exc))
    if (error := check_options(args)) is not None:
        return fail(error)
    import can

    from hilbridge.logs import LogError
    from hilbridge.nodes.runner import RunConfig, run_in_process

    bus = bus_kwargs(args, config)
    mode = timing_mode(args, config, bus)
    duration = 30.0 if args.duration is None else args.duration
    budget = None if args.budget_ms is None else args.budget_ms / 1e3
    # the observed bus load is a fraction of the bus's own bit rate (flag, else [bus])
    bitrate = int(bus.get("bitrate") or config.bus.bitrate)
    cfg = RunConfig(
        controller=config.controller,
        safety=config.safety,
        drive=config.drive,
        robot=config.robot,
        noise=config.noise,
        model_error=config.model_error,
        duration=duration,
        lockstep=mode == "lockstep",
        bus=bus,
        budget=budget,
        drives=config.drives,
    )
    out = Path(args.out)
    log_path = args.log if args.log else str(out / "run.blf")
    if not args.no_plot:
        try:  # before the run, whose results a failing plot directory must not cost
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            return fail(f"--out {out}: {exc}")
    stop = threading.Event()
    interrupted = install_stop_handlers(stop)

    listeners: list[Any] = []
    run_log = None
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
        listeners.append(run_log)
    except (LogError, OSError) as exc:
        return fail(f"--log {log_path}: {exc}")

    bar = None
    on_period = None
    if sys.stderr.isatty() and not args.json:
        from tqdm import tqdm

        n = math.floor(duration * config.robot.sensor_rate_hz + 1e-9) + 1
        bar = tqdm(total=n, unit="period", file=sys.stderr, leave=False, desc="demo")

        def on_period(robot: Any) -> None:
            if robot.k % 50 == 0:
                bar.update(robot.k - bar.n)

    try:
        result = run_in_process(
            cfg, listeners=listeners, on_period=on_period, stop=stop, bitrate=bitrate
        )
    except (can.CanError, CodecError, ValueError, OSError) as exc:
        if run_log is not None:
            run_log.close()
        return fail(str(exc))
    finally:
        if bar is not None:
            bar.close()
    summary = result.summary
    status = 0
    try:
        run_log.close()
        summary["log"] = log_path
    except LogError as exc:
        print(f"hilbridge: warning: {exc}", file=sys.stderr)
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
            print(f"hilbridge: warning: --out {out}: cannot write the plot: {exc}", file=sys.stderr)
            status = 1
    if interrupted.is_set():
        summary["interrupted"] = True
    if args.json:
        print_json(summary)
    else:
        print(_text_summary(jsonable(summary)))
    return status
