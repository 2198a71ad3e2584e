"""Benchmark: real time against lockstep, idle and under CPU load (issue 15).

For noise ``none`` and ``fast`` (same seed), a 30 s run of the controller and the virtual
robot in one process (``hilbridge demo``'s code, its CAN log included) in four cases:
lockstep; real time on an otherwise idle machine; real time with one and with two CPU-bound
background processes that this script starts (``python -c "while True: pass"``) and kills.
Each run is its own child process (a fresh heap: RSS is the run's own). Prints one row per
run and, per noise, the ratio rms_ss(real time) / rms_ss(lockstep) of runs made in this
invocation.

    python benchmarks/bench_realtime.py [--duration 30] [--noise none fast]
        [--cases lockstep idle load1 load2] [--seed 0] [--no-log] [--json]
    python benchmarks/bench_realtime.py --long [--long-duration 600]

Columns: rms_ss / max_ss (true tracking error, t >= 10 s), sensor_missed (sensor deadlines the
robot could not keep), lost_frames, watchdog_trips, safe_stops, the controller's tick latency
p50 / p99 / max, the longest pause (the latest the robot's loop woke after a deadline, any
cause: collection, preemption, work; and, apart, the longest garbage collection), RSS
(VmRSS) once a minute has run and at the end (n/a for a run shorter than a minute).

``--long``: one real-time run of 10 minutes at 100 Hz; RSS every minute, its growth after the
first minute, the longest pause.

Pauses of the machine: while each run goes, one thread of this (otherwise idle) parent
process per CPU, pinned to it, wakes at 1 kHz to absolute deadlines and records every
wake-up later than ``STALL_MIN``: a stall of the machine itself (the hypervisor stopping a
virtual CPU, other tenants) makes it late as it makes the robot's loop late, while a pause of
the run's process (a collection, its own work, the GIL) does not. Each of the robot's late
wake-ups (> ``STALL_MIN``) is matched against them: one that overlaps a probe wake-up at
least half as late is the machine's. With ``--pin CPU`` the run is pinned to that CPU and
only that CPU's probe counts (without, a stall of any CPU does: an upper bound of the
machine's share). Run it as the deployed controller runs, e.g. ``chrt -f 50 python ...
--long --pin 1``, so that other processes' load is not taken for the run's own pauses
(under SCHED_FIFO the probes run one priority above the run: its own work cannot delay them).
Columns ``machine`` (the probe's latest wake-up) and ``own`` (the robot's latest wake-up not
explained by the machine); ``pause`` stays the latest of all.

Targets (issue 15): idle, rms_ss <= 1.3 x lockstep with 0 safe_stops and 0 watchdog_trips;
with one background process 0 safe_stops; --long: RSS growth after the first minute <= 5 MB,
longest pause < one sensor period (10 ms), judged on the run's own pauses, with the machine's
printed beside it. The load average is printed with every run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

CASES = {
    "lockstep": (True, 0),
    "idle": (False, 0),
    "load1": (False, 1),
    "load2": (False, 2),
}
#: the robot's time (s) at which "RSS at 1 min" is read
RSS_AT = 60.0
#: a wake-up later than this (s) is a pause (the robot's loop and the stall probe alike)
STALL_MIN = 0.002
#: the stall probe's period (s): a stall of length L delays a probe wake-up by L - PROBE_PERIOD
#: at least, so the period is well below the shortest stall that matters (a sensor period)
PROBE_PERIOD = 0.001


class StallProbe:
    """Threads, one pinned to each CPU, that sleep to 1 kHz absolute deadlines and record
    their late wake-ups.

    ``events``: ``(t, late, cpu)`` (s; ``t`` on ``time.monotonic``, the system-wide clock the
    child uses too, taken at the wake-up) of every wake-up later than ``STALL_MIN``.
    """

    def __init__(self, cpus: set[int] | None = None) -> None:
        self.cpus = sorted(cpus if cpus is not None else os.sched_getaffinity(0))
        self.events: list[tuple[float, float, int]] = []
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._run, args=(c,), name=f"stall-probe-{c}", daemon=True)
            for c in self.cpus
        ]

    def __enter__(self) -> StallProbe:
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for t in self._threads:
            t.join()

    def stalls(self, cpu: int | None = None) -> list[tuple[float, float]]:
        """``(t, late)`` of the stalls on ``cpu`` (None: on any CPU)."""
        return [(t, late) for t, late, c in self.events if cpu is None or c == cpu]

    def _run(self, cpu: int) -> None:
        os.sched_setaffinity(0, {cpu})  # this thread only (Linux: 0 = the calling thread)
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            # one priority above the run (which inherits ours): the run's own work on this
            # CPU cannot delay the probe, only the machine can
            prio = os.sched_getparam(0).sched_priority + 1
            top = os.sched_get_priority_max(os.SCHED_FIFO)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(prio, top)))
        next_t = time.monotonic() + PROBE_PERIOD
        while not self._stop.is_set():
            wait = next_t - time.monotonic()
            if wait > 0.0:
                time.sleep(wait)
            now = time.monotonic()
            late = now - next_t
            if late > STALL_MIN:
                self.events.append((now, late, cpu))  # (list.append: atomic under the GIL)
            # after a stall the next deadline is the next one still ahead (no burst)
            next_t += PROBE_PERIOD * max(1, math.ceil((now - next_t) / PROBE_PERIOD))


def attribute_pauses(
    pauses: list[tuple[float, float]], stalls: list[tuple[float, float]]
) -> tuple[float, int]:
    """The latest of ``pauses`` not explained by a machine stall, and how many were.

    Each is ``(t, late)`` (s): the wake-up at ``t`` came ``late`` s after its deadline, i.e.
    the process could not run over ``[t - late, t]``. A pause is the machine's when a probe
    stall at least half as long overlaps it (1 ms slack: the two wake-ups' own jitter).

    Returns
    -------
    own_max : float
        The longest pause (s) with no such stall (0 if none).
    machine : int
        Number of pauses the machine explains.
    """
    slack = 0.001
    own_max = 0.0
    machine = 0
    for t, late in pauses:
        explained = any(
            lp >= 0.5 * late and tp - lp <= t + slack and tp + slack >= t - late
            for tp, lp in stalls
        )
        if explained:
            machine += 1
        else:
            own_max = max(own_max, late)
    return own_max, machine


def rss_kib() -> int:
    """This process's resident set (kB, VmRSS of /proc/self/status)."""
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return -1  # pragma: no cover - not Linux


def loadavg() -> str:
    try:
        with open("/proc/loadavg", encoding="ascii") as f:
            return " ".join(f.read().split()[:3])
    except OSError:  # pragma: no cover - not Linux
        return "n/a"


def run_one(
    case: str,
    noise: str,
    duration: float,
    seed: int,
    log: bool,
    rss_every: float | None,
    outage: tuple[float, float] | None = None,
    pin: int | None = None,
) -> dict[str, Any]:
    """One run in this process (the child's job): the demo's configuration and code."""
    if pin is not None:
        os.sched_setaffinity(0, {pin})  # before any thread starts: they all inherit it
    from hilbridge.codec import default_dbc_path
    from hilbridge.commands.common import open_run_log
    from hilbridge.config import apply_overrides, load_config
    from hilbridge.nodes.runner import RunConfig, run_in_process

    lockstep, _ = CASES[case]
    config = apply_overrides(load_config(None), **{"noise.kind": noise, "noise.seed": seed})
    cfg = RunConfig.from_config(
        config,
        duration=duration,
        lockstep=lockstep,
        bus={"interface": "virtual", "channel": f"bench-rt-{os.getpid()}"},
        outage=outage,
    )
    rate = config.controller.rate_hz
    k_1min = round(RSS_AT * rate)
    k_last = math.floor(duration * rate + 1e-9)  # the last sample's index
    k_every = round(rss_every * rate) if rss_every else 0
    rss: dict[str, Any] = {"start": rss_kib(), "at_1min": None, "at_last": None, "series": []}

    marks = {"every": 0}
    pauses: list[tuple[float, float]] = []  # (monotonic t, late s) of late robot wake-ups

    def on_period(robot: Any) -> None:
        # (called after publishing frame k; a frame the sensor missed has no call: ">=")
        late = robot.publish_lateness.last
        if late > STALL_MIN and not lockstep:
            pauses.append((time.monotonic(), late))
        k = robot.k
        if rss["at_1min"] is None and k >= k_1min:
            rss["at_1min"] = rss_kib()
        if rss["at_last"] is None and k >= k_last:
            rss["at_last"] = rss_kib()
        if k_every and k >= marks["every"]:
            rss["series"].append((k / rate, rss_kib()))
            marks["every"] = (k // k_every + 1) * k_every

    listeners = []
    tmp = None
    if log:
        tmp = tempfile.TemporaryDirectory(prefix="bench-rt-")
        listeners.append(
            open_run_log(
                str(Path(tmp.name) / "run.blf"),
                {"command": "bench_realtime", "mode": "lockstep" if lockstep else "realtime"},
                default_dbc_path(),
            )
        )
    load_before = loadavg()
    try:
        res = run_in_process(cfg, listeners=listeners, on_period=on_period)
    finally:
        for lst in listeners:
            lst.close()
        if tmp is not None:
            tmp.cleanup()
    s = res.summary
    rsum = res.robot.summary()
    errors: list[tuple[float, float]] = []
    if outage is not None:
        errors = outage_errors(res, config.controller, outage[0])
    return {
        "case": case,
        "noise": noise,
        "seed": seed,
        "mode": s["mode"],
        "duration_s": duration,
        "rms_ss_mm": 1e3 * s["rms_ss"],
        "max_ss_mm": 1e3 * s["max_ss"],
        "sensor_missed": s.get("sensor_missed", 0),
        "lost_frames": s["lost_frames"],
        "watchdog_trips": s["watchdog_trips"],
        "safe_stops": s["safe_stops"],
        "controller_state": s["controller_state"],
        "tick_p50_ms": s["latency_p50_ms"],
        "tick_p99_ms": s["latency_p99_ms"],
        "tick_max_ms": s["latency_max_ms"],
        # the robot's loop: how late it woke after a deadline at worst (real time only)
        "pause_max_ms": rsum.get("deadline_max_ms") if not lockstep else None,
        "gc_pause_max_ms": s["gc_pause_max_ms"],
        "gc_collections": s["gc_collections"],
        "pauses": pauses,
        "rss_1min_mb": rss["at_1min"] / 1024 if rss["at_1min"] is not None else None,
        "rss_end_mb": (rss["at_last"] or rss_kib()) / 1024,
        "rss_series_mb": [(t, kib / 1024) for t, kib in rss["series"]],
        "wall_s": s["wall_s"],
        "loadavg_before": load_before,
        "loadavg_after": loadavg(),
        "outage": list(outage) if outage is not None else None,
        "errors_from_outage": errors,
        # why the controller stopped (the safety monitor's transitions to SAFE_STOP)
        "safe_stop_reasons": [
            tr.reason for tr in res.controller.safety.transitions if tr.to_state.name == "SAFE_STOP"
        ],
    }


def outage_errors(res: Any, params: Any, start: float) -> list[tuple[float, float]]:
    """``(t, |true position - reference|)`` (s, m) of every robot sample from ``start`` on.

    The reference at the controller's reference time of each sample (held while stopped),
    as ``hilbridge demo``'s rms_ss is computed.
    """
    import numpy as np

    from hilbridge.core.trajectory import make_trajectory
    from hilbridge.nodes.runner import reference_times

    robot = res.robot
    hist = robot.history
    t = np.round(hist.column("t") / robot.period) * robot.nominal_period
    ref = make_trajectory(params.trajectory).positions(reference_times(robot, res.controller))
    err = np.hypot(hist.column("x") - ref[:, 0], hist.column("y") - ref[:, 1])
    keep = t >= start - 1e-9
    return [(float(a), float(b)) for a, b in zip(t[keep], err[keep], strict=True)]


def error_recovery(errors: list[tuple[float, float]], t_back: float, limit: float) -> float:
    """Time (s) from ``t_back`` to the last sample whose error exceeds ``limit`` (inf: the
    run ended above it)."""
    after = [(t, e) for t, e in errors if t >= t_back - 1e-9]
    if not after or after[-1][1] > limit:
        return math.inf
    last = t_back
    for t, e in after:
        if e > limit:
            last = t
    return last - t_back


def child(
    args: argparse.Namespace,
    case: str,
    noise: str,
    duration: float,
    outage: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """Run one case in a fresh interpreter, with its background load around it."""
    _, n_load = CASES[case]
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n_load)]
    try:
        if burners:
            time.sleep(1.0)  # the burners are running before the run starts
        cmd = [
            sys.executable,
            __file__,
            "--one",
            case,
            "--noise",
            noise,
            "--duration",
            str(duration),
            "--seed",
            str(args.seed),
        ]
        if args.no_log:
            cmd.append("--no-log")
        if args.rss_every:
            cmd += ["--rss-every", str(args.rss_every)]
        if outage is not None:
            cmd += ["--outage", f"{outage[0]}:{outage[1]}"]
        if args.pin is not None:
            cmd += ["--pin", str(args.pin)]
        with StallProbe() as probe:
            out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    finally:
        for p in burners:
            p.kill()
        for p in burners:
            p.wait()
    if out.returncode != 0:
        raise SystemExit(f"bench_realtime: {case}/{noise} failed:\n{out.stderr[-3000:]}")
    row: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    row["background_processes"] = n_load
    pauses = [(float(t), float(late)) for t, late in row.pop("pauses")]
    stalls = probe.stalls(args.pin)
    own, explained = attribute_pauses(pauses, stalls)
    row["machine_stall_max_ms"] = 1e3 * max((late for _, late in stalls), default=0.0)
    row["machine_stalls"] = len(stalls)
    row["pinned_cpu"] = args.pin
    row["robot_pauses"] = len(pauses)
    row["pauses_by_machine"] = explained
    row["own_pause_max_ms"] = None if CASES[case][0] else 1e3 * own
    return row


def _f(v: Any, fmt: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(v, fmt)


COLUMNS = (
    ("noise", "noise", "s", 5),
    ("case", "case", "s", 8),
    ("rms_ss_mm", "rms_ss", ".3f", 7),
    ("max_ss_mm", "max_ss", ".3f", 7),
    ("sensor_missed", "missed", "d", 6),
    ("lost_frames", "lost", "d", 5),
    ("watchdog_trips", "wdog", "d", 5),
    ("safe_stops", "stops", "d", 5),
    ("tick_p50_ms", "p50", ".3f", 6),
    ("tick_p99_ms", "p99", ".3f", 6),
    ("tick_max_ms", "tickmax", ".2f", 7),
    ("pause_max_ms", "pause", ".2f", 6),
    ("gc_pause_max_ms", "gcmax", ".2f", 5),
    ("machine_stall_max_ms", "machine", ".2f", 7),
    ("own_pause_max_ms", "own", ".2f", 6),
    ("rss_1min_mb", "rss1m", ".1f", 6),
    ("rss_end_mb", "rssend", ".1f", 6),
    ("loadavg_before", "loadavg (before)", "s", 16),
)


#: columns child() adds to run_one()'s row (they need the parent's stall probe)
PARENT_COLUMNS = ("machine_stall_max_ms", "own_pause_max_ms")


def table(rows: list[dict[str, Any]]) -> str:
    head = " ".join(f"{title:>{w}}" for _, title, _, w in COLUMNS)
    lines = [head]
    for r in rows:
        lines.append(" ".join(f"{_f(r[key], fmt):>{w}}" for key, _, fmt, w in COLUMNS))
    return "\n".join(lines)


def ratios(rows: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per noise: rms_ss(case) / rms_ss(lockstep) of the real-time cases."""
    out: dict[str, dict[str, float]] = {}
    for noise in sorted({r["noise"] for r in rows}):
        ref = [r for r in rows if r["noise"] == noise and r["case"] == "lockstep"]
        if not ref:
            continue
        base = ref[0]["rms_ss_mm"]
        out[noise] = {
            r["case"]: r["rms_ss_mm"] / base
            for r in rows
            if r["noise"] == noise and r["case"] != "lockstep"
        }
    return out


def verdicts(rows: list[dict[str, Any]], rat: dict[str, dict[str, float]]) -> list[str]:
    lines = []
    for r in rows:
        if r["case"] == "idle":
            ok = rat.get(r["noise"], {}).get("idle", math.inf) <= 1.3
            ok = ok and r["safe_stops"] == 0 and r["watchdog_trips"] == 0
            lines.append(
                f"  {r['noise']:>4} idle : ratio <= 1.3, 0 safe_stops, 0 watchdog_trips: "
                f"{'MET' if ok else 'MISSED'} (loadavg {r['loadavg_before']})"
            )
        elif r["case"] == "load1":
            ok = r["safe_stops"] == 0
            lines.append(
                f"  {r['noise']:>4} load1: 0 safe_stops: {'MET' if ok else 'MISSED'} "
                f"(loadavg {r['loadavg_before']})"
            )
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=30.0, help="s per run (default 30)")
    p.add_argument("--noise", nargs="+", default=["none", "fast"], choices=("none", "slow", "fast"))
    p.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    p.add_argument("--seed", type=int, default=0, help="noise seed, the same for every case")
    p.add_argument("--no-log", action="store_true", help="runs without the demo's CAN log")
    p.add_argument("--long", action="store_true", help="one 10-minute real-time run")
    p.add_argument("--long-duration", type=float, default=600.0, help="s of --long (600)")
    p.add_argument(
        "--outage",
        metavar="START:DURATION",
        default=None,
        help="outage mode: the sensor silent for DURATION s from START s (e.g. 12:0.5), in "
        "lockstep and in real time; prints the error recovery against 2x the fault-free rms_ss",
    )
    p.add_argument("--rss-every", type=float, default=None, help=argparse.SUPPRESS)
    p.add_argument("--one", choices=list(CASES), default=None, help=argparse.SUPPRESS)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--pin",
        type=int,
        default=None,
        metavar="CPU",
        help="pin each run to this CPU (and judge its pauses by that CPU's stall probe)",
    )
    args = p.parse_args(argv)

    outage = None
    if args.outage is not None:
        start, length = (float(v) for v in args.outage.split(":"))
        outage = (start, length)
    if args.one is not None:  # a child: one run, one JSON line
        row = run_one(
            args.one,
            args.noise[0],
            args.duration,
            args.seed,
            not args.no_log,
            args.rss_every,
            outage,
            args.pin,
        )
        print(json.dumps(row))
        return 0

    if args.long:
        args.rss_every = 60.0
        row = child(args, "idle", args.noise[0], args.long_duration)
        series = row["rss_series_mb"]
        growth = row["rss_end_mb"] - row["rss_1min_mb"] if row["rss_1min_mb"] else math.nan
        period_ms = 10.0  # 100 Hz, the default rate
        pause = max(row["pause_max_ms"] or 0.0, row["gc_pause_max_ms"] or 0.0)
        own = max(row["own_pause_max_ms"] or 0.0, row["gc_pause_max_ms"] or 0.0)
        result = {
            **row,
            "rss_growth_after_1min_mb": growth,
            "longest_pause_ms": pause,
            "longest_own_pause_ms": own,
            "rss_target_met": growth <= 5.0,
            "pause_target_met": own < period_ms,
        }
        if args.json:
            print(json.dumps(result))
            return 0
        where = f"on CPU {args.pin}" if args.pin is not None else "(any CPU)"
        print(table([row]))
        print(
            "  RSS by minute (MB): " + ", ".join(f"{t / 60:.0f} min {mb:.1f}" for t, mb in series)
        )
        print(
            f"  {args.long_duration:g} s real time, noise {row['noise']}: RSS growth after the "
            f"first minute {growth:.2f} MB (target <= 5 MB: "
            f"{'MET' if result['rss_target_met'] else 'MISSED'}); longest pause {pause:.2f} ms "
            f"(robot loop {_f(row['pause_max_ms'], '.2f')} ms, GC {row['gc_pause_max_ms']:.2f} "
            f"ms); of the run's own (not a machine stall) {own:.2f} ms (target < "
            f"{period_ms:g} ms: {'MET' if result['pause_target_met'] else 'MISSED'}); the "
            f"machine: {row['machine_stalls']} stalls > {1e3 * STALL_MIN:g} ms of an idle "
            f"probe {where}, "
            f"longest {row['machine_stall_max_ms']:.2f} ms; {row['pauses_by_machine']} of the "
            f"robot's {row['robot_pauses']} late wake-ups > {1e3 * STALL_MIN:g} ms were the "
            f"machine's; loadavg before {row['loadavg_before']}, after {row['loadavg_after']}"
        )
        return 0

    if outage is not None:
        return outage_mode(args, outage)

    rows = []
    for noise in args.noise:
        for case in args.cases:
            row = child(args, case, noise, args.duration)
            rows.append(row)
            print(
                f"{noise}/{case}: rms_ss {row['rms_ss_mm']:.3f} mm, safe_stops "
                f"{row['safe_stops']}, loadavg {row['loadavg_before']}",
                file=sys.stderr,
            )
    rat = ratios(rows)
    if args.json:
        print(json.dumps({"rows": rows, "ratios": rat}))
        return 0
    print(
        f"real time vs lockstep, {args.duration:g} s per run (one process each; "
        f"rms/max in mm, times in ms, RSS in MB; rss1m n/a: runs shorter than "
        f"{RSS_AT:g} s; pause = latest wake-up after a sensor deadline)"
    )
    print(table(rows))
    for noise, by_case in rat.items():
        print(
            f"  rms_ss ratio to lockstep, noise {noise}: "
            + ", ".join(f"{case} {v:.3f}" for case, v in by_case.items())
        )
    for line in verdicts(rows, rat):
        print(line)
    return 0


def outage_mode(args: argparse.Namespace, outage: tuple[float, float]) -> int:
    """Per noise: fault-free lockstep (the limit), then the outage in real time.

    (Lockstep has no clock during a silence: the controller sees the outage only as lost
    frames once the sensor is back; the simulated-clock figure is ``hilbridge scenarios
    --only sensor_outage``'s ``error_recovery_s``.)
    """
    start, length = outage
    t_back = start + length
    out: list[dict[str, Any]] = []
    for noise in args.noise:
        base = child(args, "lockstep", noise, args.duration)
        limit_mm = 2.0 * base["rms_ss_mm"]
        for case in ("idle",):
            row = child(args, case, noise, args.duration, outage)
            errors = row.pop("errors_from_outage")
            after = [e for t, e in errors if t >= t_back - 1e-9]
            rec = error_recovery(errors, t_back, limit_mm / 1e3)
            row.update(
                {
                    "fault_free_rms_ss_mm": base["rms_ss_mm"],
                    "limit_mm": limit_mm,
                    "error_max_after_return_mm": 1e3 * max(after) if after else math.nan,
                    "error_recovery_s": rec,
                    "recovery_target_met": rec <= 2.0,
                }
            )
            out.append(row)
    if args.json:
        print(json.dumps({"rows": out}, default=str))
        return 0
    print(
        f"sensor outage {length:g} s at t = {start:g} s, {args.duration:g} s runs: error back "
        f"under 2x the fault-free lockstep rms_ss within 2 s of the sensor's return?"
    )
    for r in out:
        print(
            f"  {r['noise']:>4} {r['mode']:>8}: fault-free rms_ss {r['fault_free_rms_ss_mm']:.3f} "
            f"mm (limit {r['limit_mm']:.3f} mm); with the outage rms_ss {r['rms_ss_mm']:.3f} mm, "
            f"safe_stops {r['safe_stops']}, error max after the return "
            f"{r['error_max_after_return_mm']:.1f} mm, back under the limit "
            f"{_f(r['error_recovery_s'], '.2f')} s after the return "
            f"({'MET' if r['recovery_target_met'] else 'MISSED'}: <= 2 s); loadavg "
            f"{r['loadavg_before']}"
        )
        print(
            f"    safe stops, why: {'; '.join(r['safe_stop_reasons']) or 'none'}; the machine: "
            f"{r['machine_stalls']} stalls > {1e3 * STALL_MIN:g} ms of an idle probe, longest "
            f"{r['machine_stall_max_ms']:.1f} ms; the robot's own longest pause "
            f"{_f(r['own_pause_max_ms'], '.1f')} ms"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
