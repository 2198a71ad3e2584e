"""``hilbridge idplan``: the bus's ID plan (DBC + drives), its overlaps and its bus load."""

from __future__ import annotations

import argparse
from typing import Any

from hilbridge.errors import CheckFailedError


def add_subparser(subparsers: Any) -> None:
    """Register ``idplan``."""
    from hilbridge.config import add_config_arguments
    from hilbridge.transport import add_bus_arguments

    parser = subparsers.add_parser(
        "idplan",
        help="check the ID plan (DBC, CANopen nodes, ODrive blocks) and print its bus load",
        description=(
            "Lists every CAN ID of the plan with its user: the DBC's frames, each CANopen "
            "node's predefined connection set (EMCY, PDOs, SDO, heartbeat) or each ODrive "
            "axis's 32-ID block. Refuses (exit 1) any ID with two users, naming both. Prints "
            "the worst-case bus load of the whole plan at the bus's bit rate (-b, else bus.bitrate "
            "of --config) and at 500 kbit/s and 1 Mbit/s."
        ),
    )
    parser.add_argument(
        "--drives",
        choices=("dbc", "cia402", "odrive"),
        default=None,
        help="drive protocol (default: drives.protocol of --config)",
    )
    parser.add_argument("--ids", action="store_true", help="list every ID and its user")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_config_arguments(parser)
    add_bus_arguments(parser)  # -b: the bus's bit rate (default: bus.bitrate of --config)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print the plan; exit 0, 1 on an overlap, 2 on a bad configuration."""
    import json

    from hilbridge.busload import bus_load
    from hilbridge.codec import Codec
    from hilbridge.config import config_from_args
    from hilbridge.drives.plan import check_plan, plan_messages
    from hilbridge.idplan import IdPlanError

    dotted = {} if args.drives is None else {"drives.protocol": args.drives}
    config = config_from_args(args, **dotted)
    codec = Codec()
    drives = config.drives
    try:
        owner = check_plan(drives, codec)
    except IdPlanError as exc:  # the check this command is for failed
        raise CheckFailedError(str(exc)) from exc
    rate = config.controller.rate_hz
    msgs = plan_messages(drives, codec, rate)
    bitrate = int(getattr(args, "bitrate", None) or config.bus.bitrate)
    loads = {
        bps: bus_load(msgs, bitrate=bps, rate_hz=rate) for bps in {500_000, 1_000_000, bitrate}
    }
    out: dict[str, Any] = {
        "bitrate": bitrate,
        "load": loads[bitrate].load,
        "protocol": drives.protocol,
        "ids_used": len(owner),
        "rate_hz": rate,
        "load_500k": loads[500_000].load,
        "load_1M": loads[1_000_000].load,
        "bits_per_s": loads[500_000].bits_per_s,
        "periodic_frames": len([m for m in loads[500_000].messages if m.period]),
    }
    if args.json:
        if args.ids:
            out["ids"] = {f"0x{i:03X}": u for i, u in sorted(owner.items())}
        print(json.dumps(out, indent=2))
        return 0
    if args.ids:
        for i, user in sorted(owner.items()):
            print(f"0x{i:03X}  {user}")
    print(
        f"ID plan ({drives.protocol}): {len(owner)} IDs, no overlap; "
        f"{out['periodic_frames']} periodic frames at {rate:g} Hz, "
        f"{out['bits_per_s']:.0f} bit/s worst case"
    )
    print(
        f"bus load: {100 * out['load']:.1f} % at this bus's {bitrate} bit/s; "
        f"{100 * out['load_500k']:.1f} % at 500 kbit/s, "
        f"{100 * out['load_1M']:.1f} % at 1 Mbit/s (worst-case bit stuffing, Davis et al. 2007)"
    )
    return 0
