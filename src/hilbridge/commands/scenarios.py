"""``hilbridge scenarios``: run the fault scenario suite and print a table (or JSON).

Examples::

    hilbridge scenarios                       # every scenario, a table
    hilbridge scenarios --json                # one JSON object per scenario
    hilbridge scenarios --only sensor_loss --only bus_off
    hilbridge scenarios --list
    hilbridge scenarios --config robot.toml --set noise.kind=fast

The exit code is 0 when every scenario passed, 1 when one failed, 2 on bad options.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from hilbridge.commands.common import add_quiet_argument, number, progress_wanted
from hilbridge.errors import CommandError


def add_subparser(subparsers: Any) -> None:
    """Register ``scenarios`` on the dispatcher's subparsers."""
    from hilbridge.config import add_config_arguments

    p = subparsers.add_parser(
        "scenarios",
        help="run the fault scenario suite (in-process, simulated time)",
        description="Controller and virtual robot in one process on a virtual bus, faults "
        "injected on the controller's bus (hilbridge.faults), simulated clock. Prints per "
        "scenario: faults injected and detected, time to safe stop, recovery time, RMS "
        "after recovery against 2x the fault-free RMS, pass/fail. See docs/safety.md.",
    )
    p.add_argument("--json", action="store_true", help="print a JSON list, one object each")
    p.add_argument(
        "--only",
        action="append",
        metavar="NAME",
        help="run only this scenario (repeatable; see --list)",
    )
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--seed", type=int, default=1, help="seed of the fault streams")
    p.add_argument(
        "--start",
        type=number(),  # finite; the range is the suite's check, named in its error
        default=12.0,
        metavar="S",
        help="fault start (simulated s)",
    )
    p.add_argument(
        "--polls",
        type=int,
        default=4,
        metavar="N",
        help="controller polls per sensor period (timer resolution)",
    )
    add_quiet_argument(p)
    add_config_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the suite; 0 if all passed."""
    from hilbridge.config import config_from_args
    from hilbridge.scenarios import SCENARIOS, SuiteConfig, format_table, run_suite

    if args.list:
        for scn in SCENARIOS:
            print(f"{scn.name:<17} {scn.title}")
        return 0
    config = config_from_args(args)
    cfg = SuiteConfig(
        controller=config.controller,
        safety=config.safety,
        drive=config.drive,
        robot=config.robot,
        noise=config.noise,
        start=args.start,
        polls=args.polls,
        seed=args.seed,
    )
    known = {s.name for s in SCENARIOS}
    unknown = [n for n in args.only or () if n not in known]
    if unknown:
        raise CommandError(
            f"unknown scenario {', '.join(unknown)} (known: {', '.join(sorted(known))})"
        )

    def progress(result: Any) -> None:
        if progress_wanted(args):
            mark = "ok" if result.passed else "FAIL"
            print(f"  {result.scenario}: {mark}", file=sys.stderr, flush=True)

    baseline_rms, results = run_suite(args.only, cfg, progress=progress)
    if args.json:
        print(json.dumps([r.as_dict() for r in results], indent=2))
    else:
        print(format_table(results, baseline_rms))
    return 0 if all(r.passed for r in results) else 1
