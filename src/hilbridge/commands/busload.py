"""``hilbridge busload``: worst-case CAN bus load of the DBC's message set."""

from __future__ import annotations

import argparse
from typing import Any

from hilbridge.commands.common import number
from hilbridge.errors import EXIT_CHECK_FAILED, CommandError

#: Bit rate of the budget when neither -b nor python-can's configuration gives one.
DEFAULT_BITRATE = 500_000


def add_subparser(subparsers: Any) -> None:
    """Register ``busload``."""
    from hilbridge.transport import add_bus_arguments

    parser = subparsers.add_parser(
        "busload",
        help="worst-case CAN bus load of the DBC's messages",
        description=(
            "Per-message and total worst-case bus load (classic CAN, worst-case bit stuffing, "
            "Davis et al. 2007) from the DBC's cycle times, with the controller/sensor "
            "messages scaled to --rate, at the bit rate of -b/--bitrate, else python-can's "
            "configured one (CAN_BITRATE, ~/.canrc), else 500000 bit/s. Exit status 1 when "
            "the load exceeds 100 %% (the bus cannot carry the messages)."
        ),
    )
    parser.add_argument(
        "--rate",
        type=number(0, above=True, hi=100_000, unit="Hz"),
        default=100.0,
        metavar="HZ",
        help="controller/sensor rate, as controller.rate_hz (Hz)",
    )
    parser.add_argument("--dbc", default=None, help="DBC file (default: the packaged one)")
    parser.add_argument(
        "--json", action="store_true", help="print a JSON object: load, messages, ..."
    )
    add_bus_arguments(parser)  # -b/--bitrate; -i/-c only to find python-can's configured one
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print the bus-load table (or JSON); exit 0, 1 when the load exceeds 100 %, or 2 if the
    DBC cannot be loaded or has a message the classic-CAN budget cannot take."""
    import json

    from hilbridge.busload import bus_load, format_table
    from hilbridge.codec import Codec
    from hilbridge.transport import configured_bitrate

    codec = Codec(args.dbc)
    bitrate = getattr(args, "bitrate", None) or configured_bitrate() or DEFAULT_BITRATE
    try:
        result = bus_load(codec.message_info(), bitrate=bitrate, rate_hz=args.rate)
    except ValueError as exc:  # e.g. a CAN FD message (DLC > 8) in a user's DBC
        raise CommandError(f"{codec.dbc_path}: {exc}") from exc
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
    else:
        print(format_table(result))
    return EXIT_CHECK_FAILED if result.load > 1.0 else 0
