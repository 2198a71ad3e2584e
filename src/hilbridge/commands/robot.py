"""``hilbridge robot``: the virtual robot (four drive units + localisation sensor) as a process.

Examples::

    hilbridge robot -i socketcan -c vcan0 --duration 30 --json
    hilbridge robot -i socketcan -c vcan0 --lockstep --duration 20 --noise fast --json

Publishes position frames at the sensor rate (real time: absolute deadlines; lockstep:
after the four commands answering the previous frame, or a timeout), emulates the drive
units (speed lag, acceleration limit, steering servo, command watchdog) and their status
frames. Exits after ``--duration`` of simulated time or on SIGINT / SIGTERM, and prints a
JSON summary with ``--json`` (true tracking error assumes the controller was listening
before the robot's first frame; in lockstep the robot waits for its heartbeat).
"""

from __future__ import annotations

import argparse
import threading
from typing import Any

from hilbridge.commands import common
from hilbridge.errors import CommandError


def add_subparser(subparsers: Any) -> None:
    """Register ``robot`` on the dispatcher's subparsers."""
    p = subparsers.add_parser(
        "robot",
        help="run the virtual robot (drive units + localisation sensor) on a CAN bus",
        description="Virtual robot node: emulates the four drive units and the "
        "localisation sensor of the paper's robot on a CAN bus.",
    )
    common.add_common_arguments(p, node="robot")
    p.add_argument(
        "--wait-controller",
        type=common.number(0, inf=True, unit="s"),
        default=None,
        metavar="S",
        help="wait up to S s for the controller's heartbeat before the first frame "
        "(default 10 in lockstep, 0 in real time)",
    )
    p.add_argument(
        "--lockstep-timeout",
        type=common.number(0, above=True, unit="s"),
        default=1.0,
        metavar="S",
        help="lockstep: longest wait for the commands answering a frame (default 1 s)",
    )
    p.add_argument(
        "--drive-fault",
        action="append",
        type=parse_drive_fault,
        default=[],
        metavar="KIND:UNIT:AXIS@T",
        help="inject a fault into an emulated drive at simulated time T s, e.g. "
        "emcy:FR:traction@5; KIND: emcy, fault_bit, power_cycle, silent, slow_sdo, no_sdo "
        "(CiA 402), axis_error (ODrive); our drive units (dbc): fault_bit, silent (a whole "
        "unit: AXIS is ignored); repeatable",
    )
    p.set_defaults(func=run)


def parse_drive_fault(text: str) -> tuple[str, str, str, float]:
    """``"emcy:FR:traction@5"`` -> ``("emcy", "FR", "traction", 5.0)``."""
    import math

    from hilbridge.drives.config import UNITS

    spec, _, at = text.partition("@")
    parts = spec.split(":")
    kinds = ("emcy", "fault_bit", "power_cycle", "silent", "slow_sdo", "no_sdo", "axis_error")
    if len(parts) != 3 or parts[0] not in kinds or parts[1] not in UNITS:
        raise argparse.ArgumentTypeError(
            f"expected KIND:UNIT:AXIS@T with KIND one of {', '.join(kinds)} and UNIT one of "
            f"{', '.join(UNITS)}, got {text!r}"
        )
    if parts[2] not in ("traction", "steering"):
        raise argparse.ArgumentTypeError(f"AXIS must be traction or steering, got {parts[2]!r}")
    try:
        t = float(at)
    except ValueError:
        raise argparse.ArgumentTypeError(f"@T must be a time in s, got {at!r}") from None
    if not (math.isfinite(t) and t >= 0):
        raise argparse.ArgumentTypeError(f"@T must be a finite time >= 0 s, got {at!r}")
    return parts[0], parts[1], parts[2], t


def run(args: argparse.Namespace) -> int:
    """Run the virtual robot; returns the exit status."""
    config = common.load_run_config(args)

    from hilbridge.core.trajectory import make_trajectory
    from hilbridge.nodes.robot import RobotNode
    from hilbridge.timing import QuietGc
    from hilbridge.transport import describe

    common.check_options(args)
    if config.drives.protocol == "dbc":
        from hilbridge.drives.dbc import TWIN_FAULTS

        for kind, *_ in args.drive_fault:
            if kind not in TWIN_FAULTS:
                raise CommandError(
                    f"--drive-fault: our drive units (--drives dbc) emulate "
                    f"{', '.join(TWIN_FAULTS)}, not {kind!r} (the others: --drives cia402 "
                    "or odrive)"
                )
    kwargs = common.bus_kwargs(args, config)
    mode = common.timing_mode(args, config, kwargs)
    lockstep = mode == "lockstep"
    common.warn_in_process("robot", kwargs, "the virtual robot")
    wait = args.wait_controller if args.wait_controller is not None else (10.0 if lockstep else 0.0)
    stop = threading.Event()
    interrupted = common.install_stop_handlers(stop)
    quiet = QuietGc()
    with common.node_io(args, config, "robot", kwargs, mode) as io:
        node = RobotNode(
            io.bus,
            config.robot,
            config.drive,
            config.noise,
            config.controller.geometry,
            codec=io.codec,
            listeners=[io.run_log] if io.run_log is not None else [],
            lockstep=lockstep,
            lockstep_timeout=args.lockstep_timeout,
            reference=make_trajectory(config.controller.trajectory),
            wait_for_controller=wait,
            drives=config.drives,
            model_error=config.model_error,
            rate_hz=config.controller.rate_hz,
            quiet_gc=quiet,
        )
        faults = sorted(args.drive_fault, key=lambda f: f[3])
        injected: list[dict[str, Any]] = []

        def on_period(robot: RobotNode) -> None:
            while faults and robot.t >= faults[0][3] - 1e-9 and robot.twin is not None:
                kind, unit, axis, _ = faults.pop(0)
                robot.twin.inject(kind, unit, axis, robot.t)
                injected.append({"kind": kind, "unit": unit, "axis": axis, "t": robot.t})

        quiet.start()  # start-up frozen; collections only at quiet points from here
        try:
            summary = node.run(stop, duration=args.duration, on_period=on_period)
        finally:
            quiet.stop()
        if args.drive_fault:
            summary["drive_faults_injected"] = injected
    status = io.status
    summary.update(
        {
            "mode": mode,
            "bus": describe(kwargs),
            "trajectory": config.controller.trajectory.kind,
            "noise": config.noise.kind,
            "seed": config.noise.seed,
            "ideal_drives": config.drive.ideal,
            "controller_seen": node.controller_seen,
            **quiet.pauses.as_dict(),
            "interrupted": interrupted.is_set(),
            **({"stopped_by": interrupted.name} if interrupted.is_set() else {}),
            "log": args.log,
        }
    )
    common.print_summary(
        args,
        summary,
        f"robot ({summary['trajectory']}): {summary['periods']} periods "
        f"({summary['sim_s']:.2f} s simulated), "
        f"{summary['commands_rx']} commands, {summary['watchdog_trips']} watchdog trips, "
        f"{summary['rejected']} rejected",
    )
    return status
