"""Sweep scaling on Dask: 64 runs of a 30 s offline sim on a local cluster, 1 and 2 workers.

Prints, for each worker count, the wall time of the 64 runs (cluster start-up excluded,
timed apart), the per-task compute time measured inside each task (median, p99), the
speed-up of 2 workers over 1 (goal >= 1.8 on the 2-core development machine) and Dask's
per-task overhead as a fraction of the task time: ``(wall_1 - sum(task times)) / n`` over
the mean task time, with one worker (which runs the tasks one after the other, so every
gap between them is overhead). The rows of both runs must be identical (printed).

The machine must be quiet for the speed-up to mean anything: the load average before and
after is printed beside the figures. Run::

    python benchmarks/bench_sweep.py [--runs 64] [--duration 30] [--workers 1 2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from pathlib import Path
from typing import Any


def timed_row(task: Any) -> tuple[dict[str, Any], float]:
    """:func:`hilbridge.sweep.run.run_row` and its compute time inside the worker (s)."""
    from hilbridge.sweep.run import run_row

    t0 = time.perf_counter()
    row = run_row(task)
    return row, time.perf_counter() - t0


def _warm() -> None:
    import hilbridge.core.simulate  # noqa: F401
    import hilbridge.sweep.run  # noqa: F401


def _loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().strip()
    except OSError:
        return "n/a"


def _p99(xs: list[float]) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, round(0.99 * (len(s) - 1)))]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=64)
    parser.add_argument("--duration", type=float, default=30.0, help="simulated s per run")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = parser.parse_args()

    from distributed import as_completed

    from hilbridge.sweep.execute import connect
    from hilbridge.sweep.run import Task
    from hilbridge.sweep.spec import parse_spec

    spec = parse_spec(
        {
            "sweep": {"duration": args.duration, "seeds": args.runs, "mode": "sim"},
            "set": {"noise.sigma": 0.01},
        },
        "bench_sweep",
    )
    tasks = [
        Task(r.row_id, r.seed, "sim", spec.duration, spec.t_ss, spec.converge_tol, r.config)
        for r in spec.rows()
    ]
    print(f"bench_sweep: {len(tasks)} runs of a {args.duration:g} s sim (default plant + drives)")
    print(f"cpus {os.cpu_count()}, loadavg before: {_loadavg()}")
    walls: dict[int, float] = {}
    task_s: dict[int, list[float]] = {}
    rows: dict[int, list[str]] = {}
    for n in args.workers:
        t0 = time.perf_counter()
        with connect(None, n, dashboard=False) as client:
            client.wait_for_workers(n)
            start = time.perf_counter() - t0
            # imports on every worker before the clock starts (not a per-task cost)
            client.run(_warm)
            t1 = time.perf_counter()
            futures = client.map(timed_row, tasks, key=[f"b{n}-{t.row_id}" for t in tasks])
            times, got = [], []
            for fut in as_completed(futures):
                row, dt = fut.result()
                times.append(dt)
                got.append(json.dumps(row, sort_keys=True))
            walls[n] = time.perf_counter() - t1
        task_s[n] = times
        rows[n] = sorted(got)
        print(
            f"workers {n}: wall {walls[n]:.2f} s for {len(tasks)} runs "
            f"(cluster start {start:.2f} s, not counted); task median "
            f"{statistics.median(times):.3f} s, p99 {_p99(times):.3f} s, "
            f"sum {sum(times):.2f} s; loadavg {_loadavg()}"
        )
    if 1 in walls:
        mean_task = statistics.fmean(task_s[1])
        overhead = (walls[1] - sum(task_s[1])) / len(tasks)
        print(
            f"dask per-task overhead (1 worker): {overhead * 1e3:.1f} ms = "
            f"{overhead / mean_task * 100:.2f} % of the mean task time ({mean_task:.3f} s)"
        )
        for n in walls:
            if n != 1:
                print(f"speed-up {n} workers / 1: {walls[1] / walls[n]:.2f}x (goal >= 1.8 for 2)")
    same = len({tuple(r) for r in rows.values()}) == 1
    print(f"rows identical across worker counts: {same}")
    print(f"loadavg after: {_loadavg()}")


if __name__ == "__main__":
    main()
