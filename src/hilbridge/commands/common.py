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
import inspect
import json
import math
import re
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


# --------------------------------------------------------------------------- help texts


_ROLE = re.compile(r":[a-z]+:`(~?)([^`]+)`")


def plain_text(doc: str | None) -> str:
    """A docstring as plain text for ``--help``: reST roles and literals unwrapped.

    ``:class:`~hilbridge.logs.LogError``` becomes ``LogError`` (``~``: the last name),
    ````x```` becomes ``x``, a line ending in ``::`` ends in ``:``; line breaks are kept
    (the command parsers' formatter shows descriptions as written).
    """
    text = inspect.cleandoc(doc or "")
    text = _ROLE.sub(lambda m: m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2), text)
    text = text.replace("``", "")
    return re.sub(r"::$", ":", text, flags=re.MULTILINE)


# --------------------------------------------------------------------------- option values

#: Reference paths (``controller.trajectory.kind``), as ``--trajectory`` takes them.
TRAJECTORIES = ("paper_circle", "circle", "figure_eight", "straight_turn")


def number(
    lo: float | None = None,
    *,
    above: bool = False,
    hi: float | None = None,
    integer: bool = False,
    inf: bool = False,
    unit: str = "",
) -> Any:
    """An argparse ``type``: a number ``>= lo`` (``> lo`` with ``above``), ``<= hi``.

    NaN is refused always, infinity unless ``inf``; the message says the range, and
    argparse names the option (``argument --duration: must be > 0 s, got -1``), exit 2.
    """
    suffix = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        try:
            value: float = int(text) if integer else float(text)
        except ValueError:
            kind = "an integer" if integer else "a number"
            raise argparse.ArgumentTypeError(f"not {kind}: {text!r}") from None
        if math.isnan(value) or (math.isinf(value) and not inf):
            raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
        if lo is not None and (value <= lo if above else value < lo):
            raise argparse.ArgumentTypeError(
                f"must be {'>' if above else '>='} {lo:g}{suffix}, got {text}"
            )
        if hi is not None and value > hi:
            raise argparse.ArgumentTypeError(f"must be <= {hi:g}{suffix}, got {text}")
        return value

    parse.__name__ = "number"
    return parse


def add_quiet_argument(p: argparse.ArgumentParser) -> None:
    """``-q/--quiet``: no progress and no "wrote ..." lines (see :func:`progress_wanted`)."""
    p.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="no progress or 'wrote ...' lines on stderr (they appear only on a terminal)",
    )


def progress_wanted(args: argparse.Namespace) -> bool:
    """Progress and "wrote N figures" lines go to stderr only on a terminal, never with
    ``--quiet`` or ``--json``: a script or a pipe gets the results alone."""
    quiet = getattr(args, "quiet", False) or getattr(args, "json", False)
    return not quiet and sys.stderr.isatty()


def note(args: argparse.Namespace, message: str) -> None:
    """An informational line on stderr ("wrote 10 figures ...") where progress is wanted."""
    if progress_wanted(args):
        print(message, file=sys.stderr)


def read_log_arg(args: argparse.Namespace, verb: str) -> Any:
    """``read_log(args.log, partial=args.partial)`` for ``replay``, ``rerun`` and ``report``.

    A log that cannot be read is a :class:`CommandError`; it suggests ``--partial`` ("to
    ``verb`` the frames before the break") only where that keeps frames, not for an empty
    file, random bytes, a format whose reader is not installed or a bad sidecar.
    """
    from hilbridge.logs import LogError, read_log

    try:
        return read_log(args.log, partial=args.partial)
    except LogError as exc:
        hint = f" (--partial: {verb} the frames before the break)" if exc.partial_helps else ""
        raise CommandError(str(exc) + hint) from exc


def check_sidecar_arg(
    command: str, args: argparse.Namespace, contents: Any, sidecar: dict[str, Any] | None
) -> None:
    """Refuse a ``sidecar`` that is not the one of the log ``contents`` unless ``--force``.

    A refused sidecar under ``--force``, and a sidecar whose log changed after the
    recording, give a warning instead (see :func:`hilbridge.logs.check_sidecar`); so does
    each retired key an older sidecar's configuration had dropped as it was read
    (:data:`hilbridge.logs.UPGRADE_NOTES`).

    Raises
    ------
    CommandError
        Naming the sidecar, the log and the reason.
    """
    from hilbridge.logs import UPGRADE_NOTES, check_sidecar, sidecar_path

    check = check_sidecar(contents, sidecar)
    side = getattr(args, "sidecar", None) or sidecar_path(contents.path)
    if check.refused is not None:
        if not args.force:
            raise CommandError(
                f"{side}: not the sidecar of {contents.path}: {check.refused} (--force: use it)"
            )
        warn(command, f"{side}: {check.refused}; used as --force says")
    if check.warning is not None:
        warn(command, f"{side}: {check.warning}")
    for upgrade in (sidecar or {}).get(UPGRADE_NOTES) or ():
        warn(command, f"{side}: recorded by an older hilbridge: {upgrade}")


def steady_state_text(t_end: float, t_ss: float, figures: str) -> str:
    """``figures`` of the steady-state window ``t >= t_ss``, or why there are none: a run
    that ended at ``t_end < t_ss`` has no sample in the window (the figures would be NaN)."""
    if t_end < t_ss:
        return (
            f"not measured: the run ended at t = {t_end:g} s, the steady-state window starts "
            f"at {t_ss:g} s (run longer than {t_ss:g} s, e.g. --duration {max(30, 3 * t_ss):g})"
        )
    return figures


# --------------------------------------------------------------------------- shared options


def add_common_arguments(p: argparse.ArgumentParser, *, node: str) -> None:
    """Options shared by ``demo``, ``controller`` and ``robot``."""
    from hilbridge.config import add_config_arguments
    from hilbridge.transport import add_bus_arguments

    g = p.add_argument_group("run")
    g.add_argument(
        "--duration",
        type=number(0, above=True, unit="s"),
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
    g.add_argument(
        "--trajectory",
        choices=TRAJECTORIES,
        default=None,
        help="reference path (default paper_circle, or controller.trajectory.kind of --config)",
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
            type=number(0, above=True, unit="ms"),
            default=None,
            metavar="MS",
            help="tick latency budget for overrun counting (default: half a sensor period)",
        )
    if node in ("demo", "robot"):
        g.add_argument(
            "--noise",
            choices=NOISES,
            default=None,
            help="sensor noise case (default none, or noise.kind of --config)",
        )
        g.add_argument(
            "--sigma",
            type=number(0, unit="m"),
            default=None,
            metavar="M",
            help="standard deviation of Gaussian sensor noise (m; default 0, or noise.sigma)",
        )
        g.add_argument(
            "--seed",
            type=int,
            default=None,
            help="seed of the Gaussian noise (default 0, or noise.seed)",
        )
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
        ("trajectory", "controller.trajectory.kind"),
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


class StopSignal(threading.Event):
    """Set by SIGINT / SIGTERM (:func:`install_stop_handlers`); ``name`` says which."""

    name: str | None = None  # "interrupted" (SIGINT) or "terminated" (SIGTERM)


def install_stop_handlers(stop: threading.Event) -> StopSignal:
    """SIGINT / SIGTERM set ``stop``: the loops finish their period and exit cleanly.

    Returns an event that is set only by such a signal (``stop`` may be set by the run);
    its ``name`` is ``"interrupted"`` (SIGINT) or ``"terminated"`` (SIGTERM), what the
    summaries' ``stopped_by`` then says.
    """
    interrupted = StopSignal()

    def handler(signum: int, frame: object) -> None:
        if interrupted.name is None:
            interrupted.name = "interrupted" if signum == signal.SIGINT else "terminated"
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
    on stderr, which says so when a signal (SIGINT/SIGTERM) ended the run."""
    if args.json:
        print_json(summary)
    else:
        if summary.get("interrupted"):
            text += "; interrupted (SIGINT/SIGTERM)"
        print(text, file=sys.stderr)


def warn_in_process(command: str, bus: dict[str, Any], what: str) -> None:
    """Warn that python-can's ``virtual`` bus reaches nothing outside this process."""
    if bus.get("interface") == "virtual":
        warn(
            command,
            f"the virtual bus is in-process only; nothing outside this process can reach "
            f"{what} (use `hilbridge demo`, or -i socketcan)",
        )


def warn(command: str, message: str) -> None:
    """A one-line warning on stderr: ``hilbridge COMMAND: warning: MESSAGE``."""
    print(f"hilbridge {command}: warning: {message}", file=sys.stderr)
