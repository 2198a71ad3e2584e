"""``hilbridge busload``: worst-case CAN bus load of the DBC's message set."""

from __future__ import annotations

import argparse
import math
from typing import Any

from hilbridge.errors import CommandError


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return value


def add_subparser(subparsers: Any) -> None:
    """Register ``busload``."""
    parser = subparsers.add_parser(
        "busload",
        help="worst-case CAN bus load of the DBC's messages",
        description=(
            "Per-message and total worst-case bus load (classic CAN, worst-case bit stuffing, "
            "Davis et al. 2007) from the DBC's cycle times, with the controller/sensor "
            "messages scaled to --rate."
        ),
    )
    parser.add_argument(
        "--bitrate", type=_positive_int, default=500_000, metavar="BPS", help="default 500000"
    )
    parser.add_argument(
        "--rate",
        type=_positive_float,
        default=100.0,
        metavar="HZ",
        help="controller/sensor rate (default 100 Hz)",
    )
    parser.add_argument("--dbc", default=None, help="DBC file (default: the packaged one)")
    parser.add_argument(
        "--json", action="store_true", help="print a JSON object: load, messages, ..."
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print the bus-load table (or JSON); exit 0, or 2 if the DBC cannot be loaded or has
    a message the classic-CAN budget cannot take."""
    import json

    from hilbridge.busload import bus_load, format_table
    from hilbridge.codec import Codec

    codec = Codec(args.dbc)
    try:
        result = bus_load(codec.message_info(), bitrate=args.bitrate, rate_hz=args.rate)
    except ValueError as exc:  # e.g. a CAN FD message (DLC > 8) in a user's DBC
        raise CommandError(f"{codec.dbc_path}: {exc}") from exc
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        print(format_table(result))
    return 0
