"""``hilbridge report LOG [-o DIR]``: decode a CAN log and write CSV, PNG plots, summary.md.

Writes into DIR (default ``LOG-report`` next to the log, e.g. ``run.blf-report``):

* ``frames.csv``: one row per frame: time, id, message, direction, accepted or the
  rejection reason, raw payload;
* ``signals.csv``: one row per signal value of every frame whose ID is in the DBC, named as
  the DBC names them (``name`` = ``Position.X``, ``WheelCmd_FL.Speed``, the form
  ``cantools plot`` takes; also ``message`` and ``signal`` apart), CRC and counter
  included, with the DBC unit and the frame's status (as in frames.csv), so it joins with
  cantools, the DBC and frames.csv (by ``index``);
* ``path.png``, ``errors.png``, ``wheels.png``, ``observer.png``, ``rejections.png``;
* ``summary.md``: what the run was and its main figures.

Time ``t`` is the controller's time base (design.md): the sensor time ``k / rate`` of the
latest position frame, ``k`` advancing by ``1 + lost`` per accepted frame, so lockstep and
real-time runs plot alike. Everything is written to a temporary directory first and moved
into DIR at the end: a log that cannot be read leaves DIR untouched.
"""

from __future__ import annotations

import argparse
from typing import Any

from hilbridge.commands.common import check_sidecar_arg, number, plain_text, read_log_arg
from hilbridge.errors import CommandError, HilbridgeError

__all__ = ["add_subparser", "run"]


def add_subparser(subparsers: Any) -> None:
    """Register ``report``."""
    p = subparsers.add_parser(
        "report",
        help="decode a CAN log: CSV of every signal, PNG plots, summary.md",
        description=plain_text(__doc__),
    )
    p.add_argument("log", metavar="LOG", help="log file (.blf, .asc, .log, ...)")
    p.add_argument(
        "-o",
        "--out",
        metavar="DIR",
        default=None,
        help="output directory (default: LOG-report next to the log, e.g. run.blf-report)",
    )
    p.add_argument(
        "--dbc", metavar="FILE", default=None, help="DBC of the log (default: hilbridge's)"
    )
    p.add_argument(
        "--t-ss",
        type=number(0, unit="s"),
        default=10.0,
        metavar="S",
        help="start of the steady-state window of the error figures (s, default 10)",
    )
    p.add_argument(
        "--sidecar",
        metavar="JSON",
        default=None,
        help="take the run's configuration from this sidecar instead of LOG.json",
    )
    p.add_argument(
        "--partial",
        action="store_true",
        help="report on the readable part of a truncated/corrupt log instead of refusing it",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="use a sidecar that does not match the log (another run's, another schema) "
        "instead of refusing it",
    )
    p.add_argument("--no-plots", action="store_true", help="CSV and summary only")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write the report of ``args.log``; 0 on success, 2 if the log cannot be reported."""
    import dataclasses
    import os
    import shutil
    import tempfile
    from pathlib import Path

    from hilbridge.logs import load_sidecar
    from hilbridge.report import decode_log, summary_md, write_csvs

    log_path = Path(args.log)
    out = Path(args.out) if args.out else log_path.with_name(log_path.name + "-report")
    if out.exists() and not out.is_dir():
        raise CommandError(f"{out}: cannot write the report: is a file, not a directory")
    contents = read_log_arg(args, "report on")
    if not contents.messages:
        raise CommandError(f"{log_path}: the log holds no frames: nothing to report")
    if args.sidecar:
        contents = dataclasses.replace(contents, sidecar=load_sidecar(args.sidecar))
    check_sidecar_arg("report", args, contents, contents.sidecar)
    try:
        data = decode_log(contents, args.dbc)
    except HilbridgeError as exc:  # a DBC that cannot be used, or not the log's
        raise CommandError(f"{log_path}: {exc}") from exc

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    except OSError as exc:
        raise CommandError(f"{out}: cannot create the report directory: {exc}") from exc
    try:
        files = ["frames.csv", "signals.csv"]
        write_csvs(data, tmp)
        if not args.no_plots:
            from hilbridge.plots.report import plot_report

            files += [p.name for p in plot_report(data, tmp)]
        (tmp / "summary.md").write_text(summary_md(data, contents, files, args.t_ss))
        files.append("summary.md")
        out.mkdir(exist_ok=True)
        for name in files:
            os.replace(tmp / name, out / name)  # each file appears whole
    except OSError as exc:
        raise CommandError(f"{out}: cannot write the report: {exc}") from exc
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"report of {log_path}: {', '.join(files)} in {out}")
    return 0
