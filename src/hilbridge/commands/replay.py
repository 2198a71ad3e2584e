"""``hilbridge replay LOG``: play a CAN log onto a bus, in real time by default.

Built on python-can's :class:`can.MessageSync` (the player behind ``python -m can.player``);
the log is read and checked first with :func:`hilbridge.logs.read_log`, so a truncated or
corrupt log is refused before anything is sent (``--partial`` plays what is readable).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from hilbridge.commands.common import (
    add_quiet_argument,
    plain_text,
    progress_wanted,
    read_log_arg,
    warn,
    warn_in_process,
)
from hilbridge.errors import CommandError


def parse_ids(text: str) -> frozenset[int]:
    """Parse ``"0x100,0x201-0x204,512"`` into a set of arbitration ids.

    Raises
    ------
    argparse.ArgumentTypeError
        On anything that is not an integer (hex with ``0x``, else decimal) or a range.
    """
    ids: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part:
                lo_s, hi_s = part.split("-", 1)
                lo, hi = int(lo_s, 0), int(hi_s, 0)
                if hi < lo:
                    raise ValueError(f"empty range {part}")
                ids.update(range(lo, hi + 1))
            else:
                ids.add(int(part, 0))
        except ValueError as exc:
            raise argparse.ArgumentTypeError(
                f"--only: {part!r} is not a CAN id or range (e.g. 0x100,0x200-0x203)"
            ) from exc
    if not ids or any(not 0 <= i <= 0x1FFFFFFF for i in ids):
        raise argparse.ArgumentTypeError(f"--only: no valid CAN ids in {text!r}")
    return frozenset(ids)


def _positive(flag: str, *, inf: bool = False) -> Any:
    """An argparse ``type`` accepting a number > 0 for ``flag`` (finite unless ``inf``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{flag}: not a number: {text!r}") from None
        if not (0.0 < value < float("inf") or (inf and value == float("inf"))):  # and not nan
            raise argparse.ArgumentTypeError(f"{flag}: must be > 0, got {text}")
        return value

    return parse


def add_subparser(subparsers: Any) -> None:
    """Register ``replay``."""
    from hilbridge import transport

    p = subparsers.add_parser(
        "replay",
        help="play a CAN log onto a bus (real time by default)",
        description=plain_text(__doc__),
    )
    p.add_argument("log", metavar="LOG", help="log file (.blf, .asc, .log, ...)")
    timing = p.add_mutually_exclusive_group()
    timing.add_argument(
        "--speed",
        type=_positive("--speed"),
        default=1.0,
        metavar="X",
        help="play X times real time",
    )
    timing.add_argument(
        "--fast", action="store_true", help="send as fast as possible, ignoring timestamps"
    )
    p.add_argument(
        "--only", type=parse_ids, metavar="IDS", help="only these ids, e.g. 0x100,0x200-0x203"
    )
    p.add_argument(
        "--skip",
        # MessageSync ignores 0 and nan and plays a negative as --fast; inf = never shorten
        type=_positive("--skip", inf=True),
        default=60.0,
        metavar="S",
        help="shorten pauses longer than S seconds to S (default 60; inf: never)",
    )
    p.add_argument(
        "--error-frames", action="store_true", help="also send error frames (skipped by default)"
    )
    p.add_argument(
        "--partial",
        action="store_true",
        help="play the readable part of a truncated/corrupt log instead of refusing it",
    )
    add_quiet_argument(p)
    transport.add_bus_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Replay ``args.log``; 0 when every selected frame was sent, 1 on send errors."""
    import can

    from hilbridge import transport

    contents = read_log_arg(args, "play")
    if contents.problem and not contents.complete:
        warn("replay", contents.problem)

    selected = [
        m
        for m in contents.messages
        if (args.only is None or m.arbitration_id in args.only)
        and (args.error_frames or not m.is_error_frame)
    ]
    if not selected:
        raise CommandError(f"{args.log}: no frames to play")
    t0 = selected[0].timestamp
    span = selected[-1].timestamp - t0  # of the log, before --speed scales it
    for m in selected:
        m.channel = None  # send on the chosen bus, not on the channel recorded in the log
        if args.speed != 1.0:
            m.timestamp = t0 + (m.timestamp - t0) / args.speed

    sync = can.MessageSync(selected, timestamps=not args.fast, gap=0.0, skip=args.skip)
    sent = errors = 0
    first_error: str | None = None
    kwargs = transport.bus_kwargs_from_args(args)
    warn_in_process("replay", kwargs, "the replayed frames")
    bus = transport.open_bus(**kwargs)
    quiet = not progress_wanted(args) or (args.fast and len(selected) < 1000)
    with bus, _progress(len(selected), quiet) as bar:
        for msg in sync:
            try:
                bus.send(msg, timeout=1.0)
                sent += 1
            except can.CanError as exc:
                errors += 1
                first_error = first_error or str(exc)
            bar.update(1)
    print(
        f"replayed {sent} of {len(selected)} frames ({span:.3f} s of log) from {args.log}"
        f" onto {transport.describe(kwargs)}"
        + (f"; {errors} send errors, first: {first_error}" if errors else ""),
        file=sys.stderr,
    )
    return 0 if errors == 0 else 1


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


def _progress(total: int, quiet: bool) -> Any:
    if quiet:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", file=sys.stderr, mininterval=0.25)
