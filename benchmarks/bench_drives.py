"""Drive protocols against our own frames: tracking (rms_ss) and the dead-controller stop.

    python benchmarks/bench_drives.py [--seconds 30] [--noise fast --sigma 0.01 --seed 7]
    python benchmarks/bench_drives.py --setpoint [--ticks 20000] [--warmup 2000]

``--setpoint``: the set-point cost of one controller tick (``Drives.command``: unit mapping,
encode, frames out through the controller's ``Endpoint.send_message`` on a virtual bus with
no peer, so no per-receiver copy), per protocol, the generic path (canopen's PDO variables;
cantools' encode) and the fast path (``fast_setpoints``), interleaved sample by sample in
one run; median and p99 in us, the ratio of the medians, and /proc/loadavg before and after.

Lockstep, in process, on python-can's virtual bus: the same run (noise, seed, controller)
with ``--drives dbc``, ``cia402`` and ``odrive``; prints rms_ss / max_ss per protocol and the
ratio to dbc, then, per protocol, the time from a kill of the controller (no more frames) to
every wheel at zero speed, against consumer time + ramp. Both nodes wait long for each other
(lockstep_timeout 60 s), so a stalled machine cannot change the figures: they are not timings.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import statistics
import threading
import time
from pathlib import Path

import can

from hilbridge.codec import Codec
from hilbridge.core.drive import DriveParams
from hilbridge.core.params import NoiseParams
from hilbridge.core.safety import SafetyParams
from hilbridge.core.trajectory import make_trajectory
from hilbridge.drives.base import Drives, drives_class
from hilbridge.drives.config import DrivesConfig
from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.endpoint import Endpoint
from hilbridge.nodes.robot import RobotNode
from hilbridge.sdnotify import SystemdNotifier
from hilbridge.transport import open_bus


def run(protocol: str, seconds: float, noise: NoiseParams, kill_at: float | None = None) -> dict:
    drives = DrivesConfig(protocol=protocol, consumer_ms=100)
    channel = f"bench-drives-{os.getpid()}-{protocol}-{time.monotonic_ns()}"
    c_bus, r_bus = (
        open_bus(interface="virtual", channel=channel),
        open_bus(interface="virtual", channel=channel),
    )
    try:
        controller = ControllerNode(
            c_bus,
            safety=SafetyParams(),
            lockstep=True,
            lockstep_timeout=60.0,
            notifier=SystemdNotifier(None),
            brake_on_exit=False,
            drives=drives,
        )
        robot = RobotNode(
            r_bus,
            noise=noise,
            drive=DriveParams(),
            lockstep=True,
            lockstep_timeout=60.0 if kill_at is None else 1.0,
            wait_for_controller=60.0,
            record=kill_at is not None,
            reference=make_trajectory(controller.params.trajectory),
            drives=drives,
        )
        stop = threading.Event()
        worker = threading.Thread(target=controller.run, args=(stop,), daemon=True)
        marks: dict[str, float] = {}

        def on_period(r: RobotNode) -> None:
            if kill_at is not None and "kill" not in marks and r.t >= kill_at:
                marks["kill"] = r.t
                marks["v0"] = max(abs(d.speed) for d in r.drives)
                stop.set()

        worker.start()
        t0 = time.perf_counter()
        summary = robot.run(threading.Event(), duration=seconds, on_period=on_period)
        wall = time.perf_counter() - t0
        stop.set()
        worker.join(30)
        if controller.drives is not None:
            controller.drives.close()
        out = {
            "rms_ss": summary["rms_ss"],
            "max_ss": summary["max_ss"],
            "wall_s": wall,
            "safe_stops": sum(
                1 for t in controller.safety.transitions if t.to_state.name == "SAFE_STOP"
            ),
        }
        if kill_at is not None:
            zero = next(
                s.t
                for s in robot.samples
                if s.t > marks["kill"] and all(abs(v) < 1e-9 for v in s.speeds)
            )
            out.update(
                stop_s=zero - marks["kill"],
                v0=marks["v0"],
                bound_s=drives.consumer_time + marks["v0"] / robot.drive_params.brake_decel,
            )
        return out
    finally:
        c_bus.shutdown()
        r_bus.shutdown()


def _loadavg() -> str:
    return Path("/proc/loadavg").read_text().strip()


def _adapter(protocol: str, fast: bool, bus: can.BusABC) -> tuple[Drives, Endpoint]:
    endpoint = Endpoint(bus, Codec(), name=f"bench-{protocol}")
    d = drives_class(protocol)(DrivesConfig(protocol=protocol), endpoint.send_message)
    d.fast_setpoints = fast  # type: ignore[attr-defined]
    d.assume_ready(0.0)
    return d, endpoint


def setpoint_cost(protocol: str, ticks: int, warmup: int) -> dict[str, dict[str, float]]:
    """Per-tick ``command()`` time (us) of the generic and the fast path, interleaved."""
    channel = f"bench-setpoint-{os.getpid()}-{protocol}-{time.monotonic_ns()}"
    bus = open_bus(interface="virtual", channel=channel)
    try:
        paths = {"generic": _adapter(protocol, False, bus), "fast": _adapter(protocol, True, bus)}
        times: dict[str, list[float]] = {name: [] for name in paths}
        frames = {name: 0 for name in paths}
        sent = {name: 0 for name in paths}
        order = list(paths)
        clock = time.perf_counter_ns
        gc.collect()
        for k in range(warmup + ticks):
            t = 0.01 * k  # a moving set-point: every target changes every tick (pp: 2 RPDOs)
            wheels = [
                (1.0 + 0.5 * math.sin(0.01 * k + i), 0.4 * math.sin(0.003 * k + i))
                for i in range(4)
            ]
            order.reverse()  # alternate which path goes first
            for name in order:
                d, endpoint = paths[name]
                before = endpoint.frames_tx
                t0 = clock()
                d.command(t, wheels)
                dt = clock() - t0
                if k >= warmup:
                    times[name].append(dt / 1e3)
                    frames[name] += endpoint.frames_tx - before
                    sent[name] += 1
        for d, _ in paths.values():
            d.close()
        out = {}
        for name, ts in times.items():
            ts.sort()
            out[name] = {
                "p50_us": statistics.median(ts),
                "p99_us": ts[int(0.99 * (len(ts) - 1))],
                "frames_per_tick": frames[name] / sent[name],
            }
        return out
    finally:
        bus.shutdown()


def setpoint_main(ticks: int, warmup: int) -> None:
    print(f"loadavg before: {_loadavg()}")
    print(f"set-point cost per tick (Drives.command), {ticks} ticks each, interleaved")
    for protocol in ("cia402", "odrive"):
        r = setpoint_cost(protocol, ticks, warmup)
        g, f = r["generic"], r["fast"]
        assert g["frames_per_tick"] == f["frames_per_tick"], r
        print(
            f"{protocol:7s} generic p50 {g['p50_us']:7.1f} us  p99 {g['p99_us']:7.1f} us | "
            f"fast p50 {f['p50_us']:7.1f} us  p99 {f['p99_us']:7.1f} us | "
            f"p50 ratio {g['p50_us'] / f['p50_us']:5.2f}x  frames/tick {f['frames_per_tick']:.1f}"
        )
    print(f"loadavg after: {_loadavg()}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--noise", default="none")
    ap.add_argument("--sigma", type=float, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--setpoint", action="store_true", help="the set-point cost per tick")
    ap.add_argument("--ticks", type=int, default=20000, help="--setpoint: measured ticks")
    ap.add_argument("--warmup", type=int, default=2000, help="--setpoint: discarded ticks")
    a = ap.parse_args()
    if a.setpoint:
        setpoint_main(a.ticks, a.warmup)
        return
    kw = {"kind": a.noise, "seed": a.seed}
    if a.sigma is not None:
        kw["sigma"] = a.sigma
    noise = NoiseParams(**kw)
    print(f"loadavg before: {_loadavg()}")
    ref = None
    for p in ("dbc", "cia402", "odrive"):
        r = run(p, a.seconds, noise)  # dbc: the nodes' own WheelCmd / DriveStatus frames
        ref = r["rms_ss"] if ref is None else ref
        print(
            f"{p:7s} rms_ss {r['rms_ss'] * 1e3:8.3f} mm  max_ss {r['max_ss'] * 1e3:8.3f} mm  "
            f"ratio {r['rms_ss'] / ref:6.3f}  safe_stops {r['safe_stops']}  "
            f"wall {r['wall_s']:.1f} s"
        )
    for p in ("cia402", "odrive"):
        r = run(p, 8.0, noise, kill_at=5.0)
        print(
            f"{p:7s} kill -> all wheels at zero in {r['stop_s'] * 1e3:.0f} ms "
            f"(consumer 100 ms + ramp {r['v0'] / 5.0 * 1e3:.0f} ms from {r['v0']:.2f} m/s "
            f"= {r['bound_s'] * 1e3:.0f} ms)"
        )
    print(f"loadavg after: {_loadavg()}")
    assert math.isfinite(ref or math.nan)


if __name__ == "__main__":
    main()
