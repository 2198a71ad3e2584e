"""``hilbridge controller``: the controller node as its own process (embedded target).

Examples::

    hilbridge controller -i socketcan -c can0 --config /etc/hilbridge/robot.toml
    hilbridge controller -i socketcan -c vcan0 --lockstep --duration 20 --json

Reads position frames, runs the observer and controller, sends the four wheel commands,
its status and heartbeat. Exits cleanly on SIGINT / SIGTERM and after ``--duration``
(sensor time in lockstep, wall time in real time), sending zero-speed brake commands, and
prints a JSON summary with ``--json``. Imports nothing it does not need (no matplotlib).

It owns the controller's process, so the operating-system real-time setup is here:
:func:`apply_timing` (SCHED_FIFO, CPU affinity, mlockall from ``[timing]``).
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
import warnings
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hilbridge.config import TimingParams

from hilbridge.commands import common


def add_subparser(subparsers: Any) -> None:
    """Register ``controller`` on the dispatcher's subparsers."""
    p = subparsers.add_parser(
        "controller",
        help="run the controller node on a CAN bus",
        description="Controller node: position frames in, wheel commands out (one tick per "
        "position frame), safety watchdog on the position stream, status and heartbeat "
        "frames, systemd notify/watchdog when started by systemd.",
    )
    common.add_common_arguments(p, node="controller")
    p.add_argument(
        "--lockstep-timeout",
        type=common.number(0, above=True, unit="s"),
        default=0.5,
        metavar="S",
        help="lockstep: wall time without a position frame after which the sensor counts as "
        "silent and the robot is stopped (default 0.5 s; raise it on a slow, emulated machine)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the controller node; returns the exit status."""
    t_start = time.perf_counter()
    config = common.load_run_config(args)

    from hilbridge.nodes.controller import ControllerNode
    from hilbridge.timing import QuietGc
    from hilbridge.transport import describe

    common.check_options(args)
    kwargs = common.bus_kwargs(args, config)
    mode = common.timing_mode(args, config, kwargs)
    common.warn_in_process("controller", kwargs, "the controller")
    applied = apply_timing(config.timing)
    stop = threading.Event()
    interrupted = common.install_stop_handlers(stop)
    quiet = QuietGc()
    with common.node_io(args, config, "controller", kwargs, mode, reopen=True) as io:
        node = ControllerNode(
            io.bus,
            config.controller,
            config.safety,
            codec=io.codec,
            listeners=[io.run_log] if io.run_log is not None else [],
            lockstep=mode == "lockstep",
            budget=None if args.budget_ms is None else args.budget_ms / 1e3,
            lockstep_timeout=args.lockstep_timeout,
            drives=config.drives,
            quiet_gc=quiet,
        )
        startup = time.perf_counter() - t_start
        restore = _recovery_on_sigusr1(node)  # every protocol: dbc's faults latch too
        quiet.start()  # start-up frozen; collections only after ticks from here
        try:
            summary = node.run(stop, duration=args.duration)
        finally:
            quiet.stop()
            if restore is not None:
                restore()
    status = io.status
    summary.update(
        {
            "mode": mode,
            "bus": describe(kwargs),
            "trajectory": config.controller.trajectory.kind,
            "startup_s": startup,
            "timing_applied": applied,
            **quiet.pauses.as_dict(),
            "interrupted": interrupted.is_set(),
            **({"stopped_by": interrupted.name} if interrupted.is_set() else {}),
            "log": args.log,
        }
    )
    common.print_summary(
        args,
        summary,
        f"controller ({summary['trajectory']}, {config.controller.controller}): "
        f"{summary['ticks']} ticks, state {summary['state']}, "
        f"{summary['frames_rx']} frames in / {summary['frames_tx']} out, "
        f"{summary['rejected']} rejected, latency p99 {summary['latency_p99_ms']:.3f} ms, "
        f"{summary['overruns']} overruns",
    )
    return status


def _recovery_on_sigusr1(node: Any) -> Any:
    """SIGUSR1 asks a running controller for an explicit drive recovery (``kill -USR1 PID``,
    ``systemctl kill -s USR1 ...``); returns what restores the previous handler."""
    import signal

    if not hasattr(signal, "SIGUSR1") or threading.current_thread() is not threading.main_thread():
        return None
    previous = signal.signal(signal.SIGUSR1, lambda signum, frame: node.request_drive_recovery())
    return lambda: signal.signal(signal.SIGUSR1, previous)


# --------------------------------------------------------------------------- real time


def _mlockall() -> None:
    import ctypes
    import ctypes.util

    MCL_CURRENT, MCL_FUTURE = 1, 2  # <sys/mman.h> on Linux (all architectures hilbridge targets)
    libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        errno = ctypes.get_errno()
        raise OSError(errno, os.strerror(errno))


def apply_timing(timing: TimingParams, *, pid: int = 0) -> list[str]:
    """Apply SCHED_FIFO, CPU affinity and mlockall from ``timing`` to this process.

    Each step fails soft: a failure is a :class:`RuntimeWarning` naming the setting and the
    systemd directive that grants it, and the process carries on with the default.

    Returns
    -------
    list of str
        What was applied, e.g. ``["sched_fifo=50", "cpu_affinity=[3]", "mlock"]``.
    """
    applied: list[str] = []

    def fail(what: str, exc: BaseException, hint: str) -> None:
        warnings.warn(f"timing.{what}: not applied ({exc}); {hint}", RuntimeWarning, stacklevel=3)

    if timing.cpu_affinity:
        try:
            os.sched_setaffinity(pid, set(timing.cpu_affinity))
            applied.append(f"cpu_affinity={list(timing.cpu_affinity)}")
        except (OSError, AttributeError, OverflowError) as exc:  # Overflow: CPU beyond a C long
            fail("cpu_affinity", exc, "check the CPU numbers exist (nproc) or use CPUAffinity=")
    if timing.sched_fifo:
        try:
            os.sched_setscheduler(pid, os.SCHED_FIFO, os.sched_param(timing.sched_fifo))
            applied.append(f"sched_fifo={timing.sched_fifo}")
        except (OSError, AttributeError) as exc:
            fail(
                "sched_fifo",
                exc,
                "needs CAP_SYS_NICE: use CPUSchedulingPolicy=fifo / LimitRTPRIO= in the unit",
            )
    if timing.mlock:
        try:
            if not sys.platform.startswith("linux"):
                raise OSError("mlockall is Linux-only here")
            _mlockall()
            applied.append("mlock")
        except OSError as exc:
            fail("mlock", exc, "needs LimitMEMLOCK=infinity in the unit (or CAP_IPC_LOCK)")
    return applied
