"""``hilbridge faults``: a fault-injecting proxy between two CAN channels (both directions).

Examples::

    # controller on vcan1, robot on vcan0; drop 10 % of position frames on their way
    hilbridge faults --a-interface socketcan --a-channel vcan0 \\
                     --b-interface socketcan --b-channel vcan1 --drop 0x110:0.1

    # bursts of 5 between 2 s and 8 s, 20 ms +- 5 ms delay, bus-off from 10 s to 11 s
    hilbridge faults ... --burst 0x110:0.02:5@2-8 --delay '*:20:5' --bus-off @10-11

    # a scripted run (TOML or JSON), stats as JSON at the end
    hilbridge faults ... --script faults.toml --duration 60 --json

Fault flags take ``ID[:FIELDS][@START-STOP]`` (ID hex ``0x..`` or decimal, ``*`` = every
ID, times in s from the proxy start; see ``hilbridge.faults.FLAG_FIELDS``). They apply to
both paths unless ``--path`` says otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
from typing import Any

from hilbridge.errors import CommandError

_FLAGS = (
    ("drop", "ID:P", "drop frames with probability P"),
    ("burst", "ID:P:LEN", "with probability P per frame, drop LEN frames in a row"),
    ("delay", "ID:MS[:JITTER_MS]", "delay frames by MS + U(0, JITTER_MS) ms"),
    ("duplicate", "ID:P", "deliver frames twice with probability P"),
    ("reorder", "ID:P", "swap a frame with the next one with probability P"),
    ("bitflip", "ID:P[:BITS]", "flip BITS random bits (default 1) with probability P"),
    ("freeze", "ID", "repeat the first payload seen (E2E: repeated counter)"),
    ("freeze_fresh", "ID", "frozen position with fresh counter and CRC (plausibility)"),
    ("jump", "ID:DX:DY", "offset positions by (DX, DY) m, re-encoded with valid E2E"),
    ("babble", "ID[:RATE]", "inject ID at RATE frames/s (default: a full bus)"),
    ("error_passive", "RATE", "error-passive: error frames at RATE/s (0: a full bus)"),
    ("tx_full", "P", "forwarding send fails with ENOBUFS with probability P"),
    ("bus_off", "", "bus-off: nothing forwarded, one error frame"),
    ("interface_down", "", "interface down: receive fails"),
)

_BUS_KEYS = ("channel", "interface", "bitrate", "fd", "data_bitrate", "timing")


def add_subparser(subparsers: Any) -> None:
    """Register ``faults`` on the dispatcher's subparsers."""
    import can.cli

    p = subparsers.add_parser(
        "faults",
        help="fault-injecting proxy between two CAN channels",
        description="Forward every frame between bus a and bus b, both directions, with "
        "seeded faults applied per message ID (flags or a TOML/JSON script).",
        epilog="Fault flag syntax: ID[:FIELDS][@START-STOP]; e.g. --drop 0x110:0.1, "
        "--burst 0x110:0.02:5@2-8, --delay '*:20:5', --bus-off @10-11, --tx-full 0.5.",
    )
    can.cli.add_bus_arguments(p, prefix="a", group_title="bus a")
    can.cli.add_bus_arguments(p, prefix="b", group_title="bus b")
    g = p.add_argument_group("faults")
    for kind, metavar, text in _FLAGS:
        g.add_argument(
            f"--{kind.replace('_', '-')}",
            dest=f"fault_{kind}",
            action="append",
            default=[],
            metavar=metavar or "@START-STOP",
            help=text,
        )
    g.add_argument(
        "--path",
        choices=("both", "a2b", "b2a"),
        default="both",
        help="which direction the fault flags act on (default both)",
    )
    g.add_argument("--script", metavar="FILE", help="fault script for both paths (TOML/JSON)")
    g.add_argument("--script-a2b", metavar="FILE", help="fault script for frames a -> b")
    g.add_argument("--script-b2a", metavar="FILE", help="fault script for frames b -> a")
    g.add_argument("--seed", type=int, default=None, help="seed (overrides the scripts')")
    p.add_argument("--duration", type=_duration, default=None, metavar="S", help="stop after S s")
    p.add_argument("--json", action="store_true", help="print the counters as JSON at the end")
    p.set_defaults(func=run)


def _duration(text: str) -> float:
    """``--duration``: a finite number of seconds > 0 (nan or <= 0 would stop at once)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--duration: not a number: {text!r}") from None
    if not 0.0 < value < float("inf"):
        raise argparse.ArgumentTypeError(f"--duration: must be > 0 s, got {text}")
    return value


def _bus_kwargs(args: argparse.Namespace, prefix: str) -> dict[str, Any]:
    kwargs: dict[str, Any] = {}
    for key in _BUS_KEYS:
        name = f"{prefix}_{key}"
        if name in args and getattr(args, name) is not None:
            kwargs[key] = getattr(args, name)
    extra = getattr(args, f"{prefix}_bus_kwargs", None)
    if extra:
        kwargs.update(extra)
    return kwargs


def _scripts(args: argparse.Namespace) -> tuple[Any, Any]:
    from hilbridge.faults import FaultScript, load_script, parse_fault_flag

    both = load_script(args.script) if args.script else FaultScript()
    ab = load_script(args.script_a2b) if args.script_a2b else FaultScript()
    ba = load_script(args.script_b2a) if args.script_b2a else FaultScript()
    flags = tuple(
        parse_fault_flag(kind, text)
        for kind, _, _ in _FLAGS
        for text in getattr(args, f"fault_{kind}")
    )
    rules_ab = both.rules + ab.rules + (flags if args.path in ("both", "a2b") else ())
    rules_ba = both.rules + ba.rules + (flags if args.path in ("both", "b2a") else ())
    seed_ab = args.seed if args.seed is not None else (ab.seed or both.seed)
    seed_ba = args.seed if args.seed is not None else (ba.seed or both.seed)
    # different streams per path even with one seed
    return FaultScript(rules_ab, seed_ab), FaultScript(rules_ba, seed_ba + 1_000_003)


def run(args: argparse.Namespace) -> int:
    """Run the proxy until --duration or Ctrl-C; 0 on a clean stop."""
    import can

    from hilbridge.faults import run_proxy
    from hilbridge.transport import describe, open_bus, resolve_bus_kwargs

    script_ab, script_ba = _scripts(args)
    kw_a, kw_b = _bus_kwargs(args, "a"), _bus_kwargs(args, "b")
    if "channel" not in kw_a or "channel" not in kw_b:
        raise CommandError("give both --a-channel and --b-channel")
    res_a, res_b = resolve_bus_kwargs(kw_a), resolve_bus_kwargs(kw_b)
    if describe(res_a) == describe(res_b):
        raise CommandError(
            f"bus a and bus b are the same ({describe(res_a)}): "
            "the proxy would forward its own frames"
        )
    buses: list[can.BusABC] = []
    stop = threading.Event()
    try:
        buses.append(open_bus(**kw_a))
        buses.append(open_bus(**kw_b))
        print(
            f"hilbridge faults: {describe(res_a)} <-> {describe(res_b)}; "
            f"{len(script_ab.rules)} rule(s) a->b, {len(script_ba.rules)} b->a",
            file=sys.stderr,
        )
        proxy = run_proxy(buses[0], buses[1], script_ab, script_ba, stop, args.duration)
    finally:
        for bus in buses:
            bus.shutdown()
    summary = {
        "forwarded": dict(proxy.stats.forwarded),
        "errors": dict(proxy.stats.errors),
        "injected": proxy.injected(),
    }
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        for key, value in summary.items():
            print(f"{key}: {value}")
    return 130 if proxy.interrupted else 0
