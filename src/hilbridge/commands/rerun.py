"""``hilbridge rerun LOG``: re-run the controller offline on a log and compare its commands.

Deterministic: no bus, no clock. The log's position frames are fed, in log order, to the
controller (the node's own code, same time base and safety handling); the wheel command
frames it produces are compared byte for byte with the recorded ones. With the recorded
controller and configuration (read from the sidecar ``LOG.json``) a lockstep run matches
bit for bit. ``--controller`` / ``--config`` / ``--set`` give an open-loop comparison
instead: the RMS difference of the wheel speeds and angles.

Exit status: 0 when every command matches (or in an open-loop comparison), 1 on
mismatches, 2 when the log cannot be re-run.
"""

from __future__ import annotations

import argparse
from typing import Any

from hilbridge.commands.common import (
    CONTROLLERS,
    check_sidecar_arg,
    plain_text,
    print_json,
    read_log_arg,
    warn,
)
from hilbridge.errors import CommandError, HilbridgeError


def add_subparser(subparsers: Any) -> None:
    """Register ``rerun``."""
    from hilbridge.config import add_config_arguments

    p = subparsers.add_parser(
        "rerun",
        help="re-run the controller offline on a log and compare its commands",
        description=plain_text(__doc__),
    )
    p.add_argument("log", metavar="LOG", help="log file (.blf, .asc, .log, ...)")
    p.add_argument(
        "--controller",
        choices=CONTROLLERS,
        default=None,
        help="re-run another control law (open-loop comparison)",
    )
    p.add_argument(
        "--dbc", metavar="FILE", default=None, help="DBC of the log (default: hilbridge's)"
    )
    p.add_argument(
        "--sidecar",
        metavar="JSON",
        default=None,
        help="take configuration and timing mode from this sidecar instead of LOG.json "
        "(e.g. the original run's, for a candump capture of its replay)",
    )
    p.add_argument(
        "--partial",
        action="store_true",
        help="re-run the readable part of a truncated/corrupt log instead of refusing it",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="use a sidecar that does not match the log (another run's, another schema, a "
        "capture with other traffic) instead of refusing it",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_config_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Re-run ``args.log``; see the module docstring for the exit status."""
    import dataclasses

    from hilbridge.config import config_from_args
    from hilbridge.logs import load_sidecar
    from hilbridge.rerun import RerunError, RerunSetup, rerun, setup_from_sidecar

    contents = read_log_arg(args, "re-run")
    if not contents.complete and contents.problem:
        warn("rerun", f"{args.log}: {contents.problem}")
    if not contents.messages:
        raise CommandError(f"{args.log}: the log holds no frames")
    sidecar = load_sidecar(args.sidecar) if args.sidecar else contents.sidecar
    check_sidecar_arg("rerun", args, contents, sidecar)
    try:
        recorded = setup_from_sidecar(sidecar)
    except RerunError as exc:
        raise RerunError(f"{args.log}: {exc}") from exc

    setup = recorded
    if args.config or args.config_set:
        config = config_from_args(args)
        setup = RerunSetup(config.controller, config.safety, recorded.lockstep, "--config")
    if args.controller is not None:
        params = dataclasses.replace(setup.params, controller=args.controller)
        setup = RerunSetup(params, setup.safety, setup.lockstep, setup.source)
    exact = setup.params == recorded.params and setup.safety == recorded.safety

    try:
        result = rerun(contents.messages, setup, dbc_path=args.dbc, sidecar=sidecar)
    except HilbridgeError as exc:  # a DBC that cannot be used, or not the log's
        raise CommandError(f"{args.log}: {exc}") from exc

    out: dict[str, Any] = {
        "log": str(args.log),
        "mode": "exact" if exact else "open_loop",
        "controller": setup.params.controller,
        "recorded_controller": recorded.params.controller,
        "parameters": setup.source,
        "lockstep": setup.lockstep,
        "complete": contents.complete,
        **result.as_dict(),
    }
    if args.json:
        print_json(out)
    else:
        print(_text(out, result))
    if not exact:
        return 0
    return 0 if result.mismatches == 0 else 1


def _text(out: dict[str, Any], result: Any) -> str:
    lines = [
        f"hilbridge rerun {out['log']}: {out['mode']} comparison, controller "
        f"{out['controller']} (recorded {out['recorded_controller']}), parameters from "
        f"{out['parameters']}, {'lockstep' if out['lockstep'] else 'real-time'} time base",
        f"  {result.ticks} ticks ({result.positions} position frames, "
        f"{result.position_rejected} rejected, {result.timer_ticks} timer ticks) at "
        f"{result.ticks_per_s:.0f} ticks/s",
        f"  {result.commands} command frames compared: {result.mismatches} mismatches",
    ]
    if out["mode"] == "open_loop" or result.mismatches:
        rms = ", ".join(
            f"{w} {v['speed'] * 1e3:.1f} mm/s {v['angle'] * 1e3:.1f} mrad"
            for w, v in result.rms.items()
        )
        lines.append(f"  RMS difference (re-run - recorded): {rms}")
    if result.first_mismatch is not None:
        lines.append("  " + result.first_mismatch.describe().replace("\n", "\n  "))
    return "\n".join(lines)
