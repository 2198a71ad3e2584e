"""``hilbridge sweep``: Monte Carlo sweeps over the configuration, on Dask.

Examples::

    hilbridge sweep docs/sweeps/lag.toml                      # local cluster, 1 worker/core
    hilbridge sweep spec.toml --scheduler tcp://HOST:8786     # an existing Dask cluster
    hilbridge sweep spec.toml --report out/lag                # + figures and summary.md
    hilbridge sweep spec.toml --dry-run                       # validate, count, run nothing

The spec format is in :mod:`hilbridge.sweep.spec`. Every row is validated before any run;
re-running a spec runs only the rows not yet in its output. Dask and pyarrow (the
``sweep`` extra) are imported only here, inside :func:`run`.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from hilbridge.commands.common import number


def add_subparser(subparsers: Any) -> None:
    """Register ``sweep`` on the dispatcher's subparsers."""
    from hilbridge.config import add_config_arguments

    p = subparsers.add_parser(
        "sweep",
        help="Monte Carlo / grid sweeps over config keys (offline sim or lockstep HIL) on Dask",
        description="Expand SPEC (grid x random draws x seeds over the dotted keys of --set) "
        "into runs, run them on a Dask cluster (local by default: one worker process per "
        "core) and write one row per run (every parameter and metric) to Parquet or CSV. "
        "Rows already in the output are skipped.",
    )
    p.add_argument("spec", metavar="SPEC.toml", help="sweep spec (see hilbridge.sweep.spec)")
    p.add_argument(
        "--out",
        metavar="FILE",
        default=None,
        help="results file, .parquet or .csv (default: the spec's sweep.output)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDR",
        default=None,
        help="address of a running Dask scheduler, e.g. tcp://HOST:8786 "
        "(default: start a local cluster)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="local cluster: worker processes (default: one per core)",
    )
    p.add_argument(
        "--connect-timeout",
        type=number(0, above=True, unit="s"),
        default=10.0,
        metavar="S",
        help="seconds to wait for --scheduler (default 10)",
    )
    p.add_argument(
        "--report",
        metavar="DIR",
        default=None,
        help="write figures + summary.md into DIR (default: no report)",
    )
    p.add_argument(
        "--dry-run", action="store_true", help="validate and count the rows; run nothing"
    )
    p.add_argument(
        "--retry-errors", action="store_true", help="run again the rows whose run raised"
    )
    prog = p.add_mutually_exclusive_group()
    prog.add_argument(
        "--progress",
        dest="progress",
        action="store_const",
        const=True,
        default=None,
        help="show progress (default: only when stderr is a terminal)",
    )
    prog.add_argument(
        "--no-progress",
        dest="progress",
        action="store_const",
        const=False,
        help="no progress, also on a terminal",
    )
    group = add_config_arguments(p)
    group.description = (
        "--config replaces the spec's base configuration (its config = ...), --set "
        "overrides keys of it; the spec's sets, grid and draws apply on top"
    )
    p.set_defaults(func=run)


def _fail(message: str, code: int = 2) -> int:
    print(f"hilbridge sweep: error: {message}", file=sys.stderr)
    return code


def _info(message: str) -> None:
    print(f"hilbridge sweep: {message}", file=sys.stderr, flush=True)


def run(args: argparse.Namespace) -> int:
    """Run the sweep: 0 when every row is done, 1 if some failed or a file cannot be
    written, 2 on bad input (spec, options, unreachable scheduler) before any run."""
    from hilbridge.config import ConfigError
    from hilbridge.sweep.spec import load_spec

    if args.workers is not None and not 1 <= args.workers <= 1024:
        return _fail(f"--workers: expected 1..1024, got {args.workers}")
    if args.workers is not None and args.scheduler is not None:
        return _fail("--workers: the cluster of --scheduler has its own workers")
    if not args.connect_timeout > 0:
        return _fail(f"--connect-timeout: expected a number > 0, got {args.connect_timeout}")
    if args.out is not None and Path(args.out).suffix.lower() not in (".parquet", ".csv"):
        return _fail(f"--out: must end in .parquet or .csv, got {args.out!r}")
    try:
        spec = load_spec(args.spec)
    except ConfigError as exc:
        return _fail(str(exc))
    if args.config or args.config_set:
        import dataclasses

        from hilbridge.config import apply_overrides, load_config, parse_override

        try:
            base = load_config(args.config) if args.config else spec.base
            sets = dict(parse_override(s) for s in args.config_set)
            base = apply_overrides(base, **sets)
        except ConfigError as exc:
            return _fail(str(exc))
        spec = dataclasses.replace(spec, base=base, base_file=args.config or spec.base_file)
    try:
        _check_extra()
    except ImportError as exc:
        return _fail(str(exc))
    from hilbridge.sweep.execute import ClusterError, check_scheduler_address
    from hilbridge.sweep.run import Task
    from hilbridge.sweep.store import ResultStore, StoreError

    if args.scheduler is not None:
        try:
            check_scheduler_address(args.scheduler)
        except ClusterError as exc:
            return _fail(str(exc))
    out = Path(args.out) if args.out is not None else spec.output
    store = ResultStore(out)
    rows = spec.rows()
    try:
        store.check_writable()
        done = store.done_ids(retry_errors=args.retry_errors)
    except StoreError as exc:
        return _fail(str(exc))
    todo = [r for r in rows if r.row_id not in done]
    spec_ids = {r.row_id for r in rows}
    extra = len(done - spec_ids)
    _info(
        f"{args.spec}: {len(rows)} runs "
        f"({'/'.join(sorted({r.mode for r in rows}))}, {spec.duration:g} s each), "
        f"{len(rows) - len(todo)} already in {out}, {len(todo)} to run"
        + (f"; {extra} other rows in the file are kept" if extra else "")
    )
    if args.dry_run:
        for r in todo[:5]:
            shown = {k: v for k, v in r.overrides.items() if k not in spec.sets}
            print(json.dumps({"row_id": r.row_id, "seed": r.seed, **shown}, default=str))
        if len(todo) > 5:
            print(f"... {len(todo) - 5} more")
        return 0
    failed: list[tuple[str, str]] = []
    if todo:
        tasks = [
            Task(
                row_id=r.row_id,
                seed=r.seed,
                mode=r.mode,
                duration=spec.duration,
                t_ss=spec.t_ss,
                converge_tol=spec.converge_tol,
                config=r.config,
            )
            for r in todo
        ]
        code = _execute(args, tasks, store, failed)
        if code is not None:
            return code
    try:
        n = store.finalize(order=[r.row_id for r in rows])
    except StoreError as exc:
        return _fail(f"{exc} (finished rows are kept in {store.journal})", 1)
    _info(f"wrote {n} rows to {out}")
    if args.report:
        from hilbridge.sweep.report import write_report

        try:
            files = write_report(spec, store.rows(), Path(args.report))
        except OSError as exc:
            return _fail(f"--report {args.report}: {exc}", 1)
        _info(f"wrote {len(files)} files to {args.report}")
    if failed:
        for row_id, err in failed[:10]:
            print(f"hilbridge sweep: row {row_id} failed: {err}", file=sys.stderr)
        return _fail(f"{len(failed)} of {len(rows)} runs failed; re-run the spec to retry them", 1)
    return 0


def _execute(
    args: argparse.Namespace, tasks: list[Any], store: Any, failed: list[tuple[str, str]]
) -> int | None:
    from hilbridge.sweep.execute import (
        ClusterError,
        check_workers,
        connect,
        dashboard_link,
        run_tasks,
    )
    from hilbridge.sweep.store import StoreError

    t0 = time.perf_counter()
    if threading.current_thread() is threading.main_thread():
        # SIGTERM (systemd, kill) ends the sweep as Ctrl-C does: finished rows are kept
        signal.signal(signal.SIGTERM, _interrupt)
    try:
        with connect(args.scheduler, args.workers, timeout=args.connect_timeout) as client:
            try:
                n_workers = check_workers(client, wait=args.connect_timeout)
            except ClusterError as exc:
                return _fail(str(exc))
            where = args.scheduler or "a local cluster"
            link = dashboard_link(client)
            _info(
                f"running on {where} ({n_workers} workers)"
                + (f"; dashboard {link}" if link else "")
            )
            try:
                outcome = run_tasks(client, tasks, store, progress=args.progress)
            except StoreError as exc:
                return _fail(str(exc), 1)
            except KeyboardInterrupt:
                store.close()
                _info(f"interrupted: {store.added} finished rows kept in {store.journal}")
                return 130
    except ClusterError as exc:
        return _fail(str(exc))
    failed.extend(outcome.failed)
    _info(f"{outcome.completed} runs in {time.perf_counter() - t0:.1f} s")
    return None


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _check_extra() -> None:
    """The sweep needs the ``sweep`` extra (dask[distributed], pyarrow)."""
    missing = []
    for module in ("distributed", "pyarrow"):
        try:
            __import__(module)
        except ImportError:
            missing.append(module)
    if missing:
        raise ImportError(f"needs {' and '.join(missing)}: pip install 'hilbridge[sweep]'")
