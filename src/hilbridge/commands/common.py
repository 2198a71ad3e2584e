"""Helpers the subcommands share: node options, run configuration, bus, run log, JSON.

``demo``, ``controller`` and ``robot`` take the same run options
(:func:`add_common_arguments`) and open codec, run log and bus the same way
(:func:`node_io`). Nothing heavy is imported at module level.

Timing mode: ``--lockstep`` / ``--realtime``, else ``timing.mode`` of the configuration,
whose default ``auto`` is lockstep on python-can's in-process ``virtual`` bus (nothing
outside the process can watch it, and 30 s take a few seconds) and real time on any other
bus (SocketCAN vcan0 / can0, where ``candump`` is watching).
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

from hilbridge.errors import CommandError
from hilbridge.jsonable import jsonable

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
        # the ID plan is checked at load: an overlap (IdPlanError) names both users of the ID
        from hilbridge.codec import Codec
        from hilbridge.drives.plan import check_plan

        check_plan(config.drives, Codec())
    return config


def check_options(args: argparse.Namespace) -> None:
    """Refuse a bad numeric option of ``demo``/``controller``/``robot``.

    ``--duration``, ``--budget-ms``, ``--lockstep-timeout`` and ``--bitrate`` must be > 0,
    ``--wait-controller`` >= 0; NaN is refused everywhere and infinity where a run would
    otherwise never end or a figure would be meaningless.

    Raises
    ------
    CommandError
        Naming the option, e.g. ``"--duration: must be a finite number > 0 s, got nan"``.
    """
    duration = getattr(args, "duration", None)
    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise CommandError(f"--duration: must be a finite number > 0 s, got {duration}")
    budget_ms = getattr(args, "budget_ms", None)
    if budget_ms is not None and not (math.isfinite(budget_ms) and budget_ms > 0):
        raise CommandError(f"--budget-ms: must be a finite number > 0 ms, got {budget_ms}")
    timeout = getattr(args, "lockstep_timeout", None)
    if timeout is not None and not timeout > 0:  # also refuses NaN
        raise CommandError(f"--lockstep-timeout: must be > 0 s, got {timeout}")
    wait = getattr(args, "wait_controller", None)
    if wait is not None and not wait >= 0:
        raise CommandError(f"--wait-controller: must be >= 0 s, got {wait}")
    bitrate = getattr(args, "bitrate", None)
    if bitrate is not None and not bitrate > 0:
        raise CommandError(f"--bitrate: must be > 0 bit/s, got {bitrate}")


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
    """``lockstep`` or ``realtime``: the flag, else ``timing.mode``; ``auto`` by the bus."""
    from hilbridge.transport import is_in_process

    mode = getattr(args, "mode", None) or config.timing.mode
    if mode == "auto":
        return "lockstep" if is_in_process(bus) else "realtime"
    return str(mode)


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


@dataclass
class NodeIO:
    """What a node command opens before its node runs: codec, optional run log, bus."""

    codec: Any
    run_log: Any
    bus: Any
    status: int = 0  # 1 when the run log could not be closed cleanly


@contextmanager
def node_io(
    args: argparse.Namespace,
    config: Config,
    command: str,
    kwargs: dict[str, Any],
    mode: str,
    *,
    reopen: bool = False,
) -> Iterator[NodeIO]:
    """Open the codec, the ``--log`` run log and the bus for one node; close them after.

    With ``reopen`` the bus is a :class:`hilbridge.transport.ReopeningBus`: closed and
    reopened with backoff when its interface goes down or off.

    Raises
    ------
    hilbridge.codec.CodecError, hilbridge.transport.BusError, CommandError
        The DBC, the bus or the log file could not be opened (nothing is left open).
    """
    from hilbridge.codec import Codec
    from hilbridge.logs import LogError
    from hilbridge.transport import open_bus, open_reopening_bus

    codec = Codec()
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
        bus = open_reopening_bus(**kwargs) if reopen else open_bus(**kwargs)
    except BaseException:
        if run_log is not None:
            run_log.close()
        raise
    io = NodeIO(codec, run_log, bus)
    try:
        yield io
    finally:
        bus.shutdown()
        if run_log is not None:
            try:
                run_log.close()
            except LogError as exc:
                warn(command, str(exc))
                io.status = 1


def print_json(obj: Any, *, indent: int | None = None) -> None:
    """``obj`` as strict JSON on stdout (see :func:`hilbridge.jsonable.jsonable`)."""
    print(json.dumps(jsonable(obj), indent=indent))


def print_summary(args: argparse.Namespace, summary: dict[str, Any], text: str) -> None:
    """A node command's summary: one JSON object on stdout with ``--json``, else ``text``
    on stderr."""
    if args.json:
        print_json(summary)
    else:
        print(text, file=sys.stderr)


def warn(command: str, message: str) -> None:
    """A one-line warning on stderr: ``hilbridge COMMAND: warning: MESSAGE``."""
    print(f"hilbridge {command}: warning: {message}", file=sys.stderr)
