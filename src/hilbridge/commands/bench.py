"""``hilbridge bench``: controller tick vs. library floor, start-up time and memory."""

from __future__ import annotations

import argparse
import json
from typing import Any

from hilbridge.errors import CheckFailedError, CommandError


def add_subparser(subparsers: Any) -> None:
    """Register ``hilbridge bench``."""
    from hilbridge.config import add_config_arguments

    parser = subparsers.add_parser(
        "bench",
        help="benchmark the controller tick against the floor of its library work",
        description=(
            "Measures, interleaved on the in-process virtual bus, the full controller tick "
            "(decode, prefilter, observer, control law, kinematics, encode, send) and the "
            "floor (the same cantools/filterpy/python-can calls alone), then the "
            "controller's start-up time to its first command and its resident memory in "
            "fresh processes. Prints median and p99; --check exits 1 when a target "
            "(ratio_p50 <= 1.5, tick_p99 <= 400 us, RSS <= 150 MB, start-up <= 3 s) is missed."
        ),
    )
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    parser.add_argument("--samples", type=int, default=20_000, help="measured samples of each kind")
    parser.add_argument(
        "--warmup", type=int, default=2_000, help="discarded samples of each kind first"
    )
    parser.add_argument(
        "--startup-runs",
        type=int,
        default=3,
        metavar="N",
        help="fresh processes for start-up and memory (0 skips them)",
    )
    parser.add_argument(
        "--breakdown", action="store_true", help="also time each phase of tick and floor"
    )
    parser.add_argument(
        "--profile", action="store_true", help="also cProfile the tick (top functions)"
    )
    parser.add_argument(
        "--importtime", action="store_true", help="also list the slowest imports (-X importtime)"
    )
    parser.add_argument("--check", action="store_true", help="exit 1 if a target is missed")
    parser.add_argument(
        "--without",
        metavar="PKG",
        action="append",
        default=[],
        help="start-up/memory as if PKG were not installed (e.g. asammdf: python-can[mf4] "
        "of the dev extra, imported by `import can`); repeatable",
    )
    add_config_arguments(parser)
    parser.add_argument(
        "--apply-timing",
        action="store_true",
        help="apply the configuration's [timing] (SCHED_FIFO, CPU affinity, mlock) to the "
        "benchmark process first, as the controller does (on the target board)",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the benchmark; returns 0, or 1 with --check when a target is missed."""
    import tempfile
    from pathlib import Path

    from hilbridge.bench import format_report, measure_breakdown
    from hilbridge.commands.controller import apply_timing
    from hilbridge.config import config_from_args, default_toml

    if args.samples < 1 or args.warmup < 0 or args.startup_runs < 0:
        raise CommandError("--samples must be >= 1, --warmup and --startup-runs >= 0")
    for name in args.without:
        if not _installed(name):
            raise CommandError(f"--without {name}: no such package is installed here")
    config = config_from_args(args)
    applied = apply_timing(config.timing) if args.apply_timing else []
    with tempfile.TemporaryDirectory(prefix="hilbridge-bench-") as tmp:
        config_path = args.config
        if args.config_set:  # the start-up children read a file: the effective configuration
            config_path = str(Path(tmp) / "bench.toml")
            Path(config_path).write_text(default_toml(config), encoding="utf-8")
        result = _run(args, config, config_path)
    result["timing_applied"] = applied
    if args.breakdown:
        result.update(measure_breakdown(config, samples=min(args.samples, 5_000)))
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(format_report(result))
        for kind in ("tick", "floor"):
            phases = result.get(f"{kind}_phases_us")
            if phases:
                text = ", ".join(f"{k} {v:.1f}" for k, v in phases.items())
                print(f"  {kind} phases (mean µs, instrumented): {text}")
    return 1 if args.check and not result["ok"] else 0


def _installed(name: str) -> bool:
    """True when top-level package ``name`` can be imported here."""
    import importlib.util

    try:
        return importlib.util.find_spec(name) is not None
    except (ImportError, ValueError):  # e.g. "a..b", "pkg.sub" of a missing pkg
        return False


def _run(args: argparse.Namespace, config: Any, config_path: str | None) -> dict[str, Any]:
    import subprocess

    from hilbridge.bench import run_bench

    try:
        return run_bench(
            config,
            config_path=config_path,
            samples=args.samples,
            warmup=args.warmup,
            startup_runs=args.startup_runs,
            profile=args.profile,
            importtime=args.importtime,
            without=args.without,
        )
    except (RuntimeError, subprocess.TimeoutExpired) as exc:  # the start-up child failed
        raise CheckFailedError(str(exc).strip().splitlines()[-1]) from exc
