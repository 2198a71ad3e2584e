"""``hilbridge rerun LOG``: re-run the controller offline on a log and compare its commands.

Deterministic: no bus, no clock. The log's position frames are fed, in log order, to the
controller (the node's own code, same time base and safety handling); the wheel command
frames it produces are compared byte for byte with the recorded ones. With the recorded
controller and configuration (read from the sidecar ``LOG.json``) a lockstep run matches
bit for bit. ``--controller`` / ``--config`` / ``--set`` give an open-loop comparison
instead: the RMS difference of the wheel speeds and angles. A capture without a sidecar
(``candump -L``, python-can's logger) is re-run with the defaults, or with the run's
configuration from ``--config`` / ``--set``.

Timing (``--timing``): a lockstep run is re-run on sensor time; a real-time run with the
controller's timer decisions reconstructed from the capture (the command frames sent
without a new position frame are the timer's ticks, their timestamps its clock; where the
re-run's commands differ, the other decision at the frame or tick just before is tried).
``auto`` (default): the sidecar's mode, else decided from the capture (said in the
output): real time when the bus idles between the controller's answers and the next
position frame (a real-time capture at another rate re-runs at that rate), lockstep
otherwise. Every remaining mismatch is listed with its reason.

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
    p.add_argument(
        "--timing",
        choices=("auto", "lockstep", "realtime"),
        default="auto",
        help="how the log was timed (default auto: the sidecar's mode, else decided from "
        "the capture)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_config_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Re-run ``args.log``; see the module docstring for the exit status."""
    import dataclasses

    from hilbridge.codec import Codec
    from hilbridge.config import Config, apply_overrides, config_from_args, load_config
    from hilbridge.logs import load_sidecar
    from hilbridge.rerun import (
        RerunError,
        RerunSetup,
        TimingDecision,
        decide_timing,
        rerun,
        sensor_rate,
        setup_from_sidecar,
        sidecar_timing,
    )

    contents = read_log_arg(args, "re-run")
    if not contents.complete and contents.problem:
        warn("rerun", f"{args.log}: {contents.problem}")
    if not contents.messages:
        raise CommandError(f"{args.log}: the log holds no frames")
    sidecar = load_sidecar(args.sidecar) if args.sidecar else contents.sidecar
    check_sidecar_arg("rerun", args, contents, sidecar)
    try:
        recorded = setup_from_sidecar(sidecar)
        recorded_timing = sidecar_timing(sidecar)
    except RerunError as exc:
        raise RerunError(f"{args.log}: {exc}") from exc

    given = bool(args.config or args.config_set)
    config = config_from_args(args) if given else None
    if config is not None and sidecar is None:
        # a capture without a sidecar: the options say what the recorded run was
        recorded = RerunSetup(config.controller, config.safety, False, "--config")

    # timing: the option, else the sidecar's, else decided from the capture
    if args.timing != "auto":
        timing = TimingDecision(args.timing, "option", None, "--timing " + args.timing)
    elif recorded_timing is not None:
        timing = TimingDecision(recorded_timing, "sidecar", None, "the log's sidecar")
    else:
        # (the capture's IDs are those of its DBC, --dbc)
        timing = decide_timing(contents.messages, 1.0 / recorded.params.rate_hz, Codec(args.dbc))
    lockstep = timing.mode == "lockstep"
    rate_given = any(
        s.replace(" ", "").startswith("controller.rate_hz=") for s in args.config_set or ()
    )
    at_rate = sidecar is None and not rate_given  # a capture: its own sensor rate

    def captured_rate(setup: RerunSetup) -> RerunSetup:
        """A real-time re-run of a capture at the rate its sensor ran at (if another)."""
        seen = sensor_rate(contents.messages, Codec(args.dbc))
        if not at_rate or seen is None or abs(seen / setup.params.rate_hz - 1.0) <= 0.05:
            return setup
        base = load_config(args.config) if args.config else Config()
        rated = apply_overrides(base, **{"controller.rate_hz": seen})
        return RerunSetup(rated.controller, rated.safety, False, "capture")

    if timing.rate_hz is not None and at_rate:
        base = load_config(args.config) if args.config else Config()
        rated = apply_overrides(base, **{"controller.rate_hz": timing.rate_hz})
        recorded = RerunSetup(rated.controller, rated.safety, lockstep, "capture")
    elif not lockstep:
        recorded = captured_rate(recorded)  # (--timing realtime on a capture)
    recorded = dataclasses.replace(recorded, lockstep=lockstep)

    setup = recorded
    if config is not None and sidecar is not None:
        setup = RerunSetup(config.controller, config.safety, lockstep, "--config")
    if args.controller is not None:
        params = dataclasses.replace(setup.params, controller=args.controller)
        setup = dataclasses.replace(setup, params=params)
    exact = setup.params == recorded.params and setup.safety == recorded.safety

    try:
        result = rerun(contents.messages, setup, dbc_path=args.dbc, sidecar=sidecar)
        if timing.source == "auto" and exact and result.bit_exact < 0.999:
            # the evidence was not clear enough: the other timing, if it matches better
            other = dataclasses.replace(setup, lockstep=not lockstep)
            if lockstep:  # the other way is real time: at the capture's rate
                other = captured_rate(other)
            second = rerun(contents.messages, other, dbc_path=args.dbc, sidecar=sidecar)
            if second.bit_exact > result.bit_exact:
                rate = other.params.rate_hz
                timing = TimingDecision(
                    "lockstep" if not lockstep else "realtime",
                    "auto",
                    rate if rate != setup.params.rate_hz else None,
                    f"{timing.evidence}; but re-run as {timing.mode} only "
                    f"{100 * result.bit_exact:.2f} % of the commands matched, and "
                    f"{100 * second.bit_exact:.2f} % the other way",
                )
                result, setup = second, other
    except HilbridgeError as exc:  # a DBC that cannot be used, or not the log's
        raise CommandError(f"{args.log}: {exc}") from exc
    result.timing = timing

    out: dict[str, Any] = {
        "log": str(args.log),
        "mode": "exact" if exact else "open_loop",
        "controller": setup.params.controller,
        "recorded_controller": recorded.params.controller,
        "parameters": setup.source,
        "lockstep": setup.lockstep,
        "complete": contents.complete,
        "bit_exact_pct": 100.0 * result.bit_exact,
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
    timing = result.timing
    lines = [
        f"hilbridge rerun {out['log']}: {out['mode']} comparison, controller "
        f"{out['controller']} (recorded {out['recorded_controller']}), parameters from "
        f"{out['parameters']}, {'lockstep' if out['lockstep'] else 'real-time'} time base",
    ]
    if timing is not None:
        lines.append(f"  timing {timing.mode} ({timing.source}: {timing.evidence})")
    lines += [
        f"  {result.ticks} ticks ({result.positions} position frames, "
        f"{result.position_rejected} rejected, {result.timer_ticks} timer ticks) at "
        f"{result.ticks_per_s:.0f} ticks/s",
        f"  {result.commands} command frames compared: {result.mismatches} mismatches; "
        f"{result.matched} of {result.recorded} recorded commands bit-exact "
        f"({100 * result.bit_exact:.3f} %)",
    ]
    if result.reconstructed:
        lines.append(
            f"  {len(result.reconstructed)} timer decisions reconstructed from the capture, "
            f"e.g. {result.reconstructed[0]['reason']}"
        )
    if result.unread_at_exit:
        lines.append(
            f"  {result.unread_at_exit} frames the controller had not read when it stopped "
            "(its exit brake commands came without their ticks): not re-run"
        )
    for why, n in sorted(result.reasons.items(), key=lambda kv: -kv[1]):
        lines.append(f"  {n} mismatches: {why}")
    if out["mode"] == "open_loop" or result.mismatches:
        rms = ", ".join(
            f"{w} {v['speed'] * 1e3:.1f} mm/s {v['angle'] * 1e3:.1f} mrad"
            for w, v in result.rms.items()
        )
        lines.append(f"  RMS difference (re-run - recorded): {rms}")
    if result.first_mismatch is not None:
        lines.append("  " + result.first_mismatch.describe().replace("\n", "\n  "))
    return "\n".join(lines)
