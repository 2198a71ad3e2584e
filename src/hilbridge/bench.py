"""``hilbridge bench``: the controller tick against the floor of the library work it does.

Two measurements, interleaved sample by sample on python-can's in-process ``virtual`` bus
(so that machine noise, frequency scaling and cache state hit both alike):

tick
    the full controller tick as the controller node runs it per position frame: codec
    decode (E2E CRC, counter, ranges) -> safety monitor -> :class:`ControllerCore` step
    (Kalman prefilter, robust observer (14)-(15), sliding-mode law (30)-(40), 4WIS
    kinematics, limits) -> four wheel commands encoded (E2E) and sent, plus the status and
    heartbeat frames the node sends on its own schedule.
floor
    the same library work alone: one cantools decode of the position payload with its CRC
    check, one filterpy ``predict``/``update`` of the same size, four cantools encodes with
    their CRCs, four ``can.Message`` constructions and ``bus.send`` calls.

``ratio_p50 = tick_p50 / floor_p50`` is the cost of hilbridge's own code relative to the
libraries it stands on. Each sample is one ``time.perf_counter_ns`` difference; the
robot side (plant integration, encoding the next position, draining the receive queue)
runs between samples and is not timed.

Start-up and memory are measured in fresh interpreters (:func:`measure_startup`): the time
from spawning the process to the first wheel command frame on the bus, and the resident
set size after a few thousand ticks.

The floor calls the cantools message objects the codec loaded (``Codec.db``), so the DBC
is parsed by :mod:`hilbridge.codec` alone; the CRC is computed with the same backend the
codec uses (``Codec.crc_backend``).
"""

from __future__ import annotations

import cProfile
import gc
import io
import json
import math
import os
import platform
import pstats
import statistics
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import can

from hilbridge import transport
from hilbridge.codec import Codec, DriveUnit, PositionFrame
from hilbridge.config import Config
from hilbridge.core.plant import Unicycle, UnicycleState
from hilbridge.core.safety import ControllerState
from hilbridge.nodes.controller import ControllerNode
from hilbridge.sdnotify import SystemdNotifier

__all__ = [
    "TARGETS",
    "BenchTargets",
    "format_report",
    "measure_breakdown",
    "measure_startup",
    "measure_ticks",
    "run_bench",
]


@dataclass(frozen=True)
class BenchTargets:
    """What the deployment must show on the reference machine.

    Attributes
    ----------
    ratio_p50 : float
        Largest median tick / median floor.
    tick_p99_us : float
        Largest 99th-percentile tick (µs).
    rss_mb : float
        Largest controller resident memory (MB).
    startup_s : float
        Longest time from process start to the first command frame (s).
    """

    ratio_p50: float = 1.5
    tick_p99_us: float = 400.0
    rss_mb: float = 150.0
    startup_s: float = 3.0


TARGETS = BenchTargets()


def _percentile(sorted_ns: list[int], q: float) -> float:
    """Nearest-rank percentile (``q`` in 0..100) of sorted nanoseconds, in µs."""
    if not sorted_ns:
        return math.nan
    rank = min(len(sorted_ns) - 1, max(0, math.ceil(q / 100.0 * len(sorted_ns)) - 1))
    return sorted_ns[rank] / 1e3


def _summary(prefix: str, ns: list[int]) -> dict[str, float]:
    s = sorted(ns)
    return {
        f"{prefix}_p50_us": round(_percentile(s, 50), 2),
        f"{prefix}_p90_us": round(_percentile(s, 90), 2),
        f"{prefix}_p99_us": round(_percentile(s, 99), 2),
        f"{prefix}_max_us": round(s[-1] / 1e3, 2) if s else math.nan,
        f"{prefix}_mean_us": round(statistics.fmean(s) / 1e3, 2) if s else math.nan,
    }


class _Floor:
    """The library work of one tick, with nothing of hilbridge in between."""

    def __init__(self, codec: Codec, bus: can.BusABC, q: float, r: float, dt: float) -> None:
        import numpy as np
        from filterpy.kalman import predict, update

        self._np = np
        self._predict = predict
        self._update = update
        info = {m.name: m for m in codec.message_info()}

        def data_id(name: str) -> int:
            did = info[name].e2e_data_id
            if did is None:
                raise ValueError(f"{name} is not E2E protected in {codec.dbc_path}")
            return did

        self._pos: Any = codec.db.get_message_by_name("Position")
        self._pos_did = data_id("Position")
        self._cmds: list[tuple[Any, int]] = []
        for unit in DriveUnit:
            name = f"WheelCmd_{unit.name}"
            self._cmds.append((codec.db.get_message_by_name(name), data_id(name)))
        self._db: Any = codec.db
        self._data_ids = {m.name: m.e2e_data_id for m in info.values() if m.e2e_data_id is not None}
        self._crc = self._crc_function(codec.crc_backend)
        self._bus = bus
        self._counter = 0
        # the prefilter's "motion" model: F = B = H = I (2x2), Q = q dt I, R = r I
        self._x = np.zeros(2)
        self._P = np.eye(2)
        self._F = np.eye(2)
        self._B = np.eye(2)
        self._H = np.eye(2)
        self._Q = np.eye(2) * (q * dt)
        self._R = np.eye(2) * r

    @staticmethod
    def _crc_function(backend: str) -> Callable[[bytes, int], int]:
        if backend == "fastcrc":
            from fastcrc.crc8 import autosar

            def fast(payload: bytes, data_id: int) -> int:
                return int(autosar(payload[1:] + bytes((data_id,))))

            return fast
        # the pure-Python CRC the codec falls back to (cantools' E2E helper, as the codec
        # package imports it: nothing outside hilbridge.codec imports cantools)
        from hilbridge.codec.e2e import compute_profile2_crc

        def slow(payload: bytes, data_id: int) -> int:
            return int(compute_profile2_crc(payload, data_id) or 0)

        return slow

    def extra_frames(self, messages: list[can.Message]) -> list[tuple[Any, dict[str, Any], int]]:
        """The non-command frames a tick sent (status, heartbeat), to encode the same."""
        out = []
        command_ids = {db_msg.frame_id for db_msg, _ in self._cmds}
        for msg in messages:
            if msg.arbitration_id in command_ids:
                continue
            db_msg = self._db.get_message_by_frame_id(msg.arbitration_id)
            values = dict(db_msg.decode(bytes(msg.data), decode_choices=False))
            out.append((db_msg, values, self._data_ids.get(db_msg.name, -1)))
        return out

    def run(
        self,
        msg: can.Message,
        wheels: list[tuple[float, float]],
        extra: Sequence[tuple[Any, dict[str, Any], int]] = (),
    ) -> int:
        """One floor sample (ns).

        Parameters
        ----------
        msg : can.Message
            The position frame the tick decodes.
        wheels : list of (float, float)
            Four (speed m/s, angle rad) to encode.
        extra : list
            Further frames to encode and send (what the tick also sent: status, heartbeat).
        """
        np = self._np
        crc = self._crc
        t0 = time.perf_counter_ns()
        data = bytes(msg.data)
        ok = crc(data, self._pos_did) == data[0]
        values = self._pos.decode(data, decode_choices=False, scaling=True)
        z = np.array([values["X"], values["Y"]])
        self._x, self._P = self._predict(self._x, self._P, self._F, self._Q, np.zeros(2), self._B)
        self._x, self._P = self._update(self._x, self._P, z, self._R, self._H)
        counter = self._counter
        send = self._bus.send
        for (db_msg, data_id), (speed, angle) in zip(self._cmds, wheels, strict=True):
            payload = bytearray(
                db_msg.encode(
                    {
                        "CRC": 0,
                        "Counter": counter,
                        "Enable": 1,
                        "Brake": 0,
                        "Speed": speed,
                        "Angle": angle,
                    },
                    strict=False,
                )
            )
            payload[0] = crc(bytes(payload), data_id)
            send(can.Message(arbitration_id=db_msg.frame_id, data=payload, is_extended_id=False))
        for db_msg, signals, data_id in extra:
            payload = bytearray(db_msg.encode(signals, strict=False))
            if data_id >= 0:
                payload[0] = crc(bytes(payload), data_id)
            send(can.Message(arbitration_id=db_msg.frame_id, data=payload, is_extended_id=False))
        dt = time.perf_counter_ns() - t0
        self._counter = (counter + 1) % 16
        if not ok:  # pragma: no cover - the harness encodes valid frames
            raise RuntimeError("floor: CRC mismatch on a frame the codec encoded")
        return dt

    def run_phases(
        self,
        msg: can.Message,
        wheels: list[tuple[float, float]],
        extra: Sequence[tuple[Any, dict[str, Any], int]] = (),
    ) -> dict[str, int]:
        """:meth:`_Floor.run` with a time stamp between its phases (ns per phase)."""
        np = self._np
        crc = self._crc
        clock = time.perf_counter_ns
        t0 = clock()
        data = bytes(msg.data)
        crc(data, self._pos_did)
        values = self._pos.decode(data, decode_choices=False, scaling=True)
        t1 = clock()
        z = np.array([values["X"], values["Y"]])
        self._x, self._P = self._predict(self._x, self._P, self._F, self._Q, np.zeros(2), self._B)
        self._x, self._P = self._update(self._x, self._P, z, self._R, self._H)
        t2 = clock()
        enc = snd = 0
        frames: list[tuple[Any, dict[str, Any], int]] = [
            (
                db_msg,
                {"CRC": 0, "Counter": 0, "Enable": 1, "Brake": 0, "Speed": sp, "Angle": an},
                did,
            )
            for (db_msg, did), (sp, an) in zip(self._cmds, wheels, strict=True)
        ]
        t3 = clock()
        for db_msg, signals, data_id in [*frames, *extra]:
            a = clock()
            payload = bytearray(db_msg.encode(signals, strict=False))
            if data_id >= 0:
                payload[0] = crc(bytes(payload), data_id)
            b = clock()
            self._bus.send(
                can.Message(arbitration_id=db_msg.frame_id, data=payload, is_extended_id=False)
            )
            enc += b - a
            snd += clock() - b
        del t3  # building the dicts above is the floor's "node" work, not counted
        return {"decode": t1 - t0, "filterpy": t2 - t1, "encode": enc, "send": snd}


class _Harness:
    """A controller node on a virtual bus, fed by a simulated robot between samples."""

    def __init__(self, config: Config, channel: str) -> None:
        self.config = config
        self.buses: list[can.BusABC] = []
        try:
            # the node and the robot; the floor sends on a twin pair (same cost per send)
            self.bus_c = self._open(channel)
            self.bus_r = self._open(channel)
            self.bus_f = self._open(channel + "-floor")
            self.bus_fr = self._open(channel + "-floor")
            params = config.controller
            self.node = ControllerNode(
                self.bus_c,
                params,
                config.safety,
                lockstep=True,  # safety on sensor time: samples come faster than real time
                notifier=SystemdNotifier(None),
                budget=math.inf,  # the bench measures latency itself; no overrun log lines
            )
            self.robot_codec = Codec()
            self.floor = _Floor(
                self.node.codec,
                self.bus_f,
                params.prefilter.q,
                params.prefilter.r,
                1.0 / params.rate_hz,
            )
        except BaseException:
            self.close()
            raise
        self.period = 1.0 / params.rate_hz
        self.plant = Unicycle()
        r = config.robot
        self.pose = UnicycleState(r.x0, r.y0, r.beta0)
        self.substeps = r.substeps
        self.msg = self._position()
        self.extra: list[tuple[Any, dict[str, Any], int]] = []

    def _open(self, channel: str) -> can.BusABC:
        bus = transport.open_bus(interface="virtual", channel=channel)
        self.buses.append(bus)
        return bus

    def _position(self) -> can.Message:
        return self.robot_codec.encode(PositionFrame(self.pose.x, self.pose.y)).message

    def tick(self) -> int:
        """One controller tick (ns) on the current position frame.

        :meth:`ControllerNode.handle`: what the node's loop does with a received frame.
        """
        handle = self.node.handle
        msg = self.msg
        t0 = time.perf_counter_ns()
        handle(msg)
        return time.perf_counter_ns() - t0

    def wheels(self) -> list[tuple[float, float]]:
        out = self.node.last_out
        if out is None:
            return [(0.0, 0.0)] * 4
        return [(w.speed, w.angle) for w in out.wheels]

    def advance(self) -> None:
        """Robot side, untimed: drain the bus, move the plant one period, next position."""
        sent = []
        while (msg := self.bus_r.recv(0.0)) is not None:
            sent.append(msg)
        while self.bus_fr.recv(0.0) is not None:
            pass
        # the floor of the next sample sends what this tick sent beyond the four commands
        self.extra = self.floor.extra_frames(sent)
        out = self.node.last_out
        v, omega = (out.v, out.omega) if out is not None else (0.0, 0.0)
        self.pose = self.plant.step(self.pose, v, omega, self.period, self.substeps)
        self.msg = self._position()

    def close(self) -> None:
        for bus in self.buses:
            bus.shutdown()
        self.buses.clear()


def measure_ticks(
    config: Config | None = None,
    samples: int = 20_000,
    warmup: int = 2_000,
    profile: bool = False,
) -> dict[str, Any]:
    """Interleaved tick and floor samples.

    Parameters
    ----------
    config : Config, optional
        Controller, safety and robot parameters (default: the defaults).
    samples : int
        Measured samples of each kind.
    warmup : int
        Samples of each kind run first and discarded (imports, caches, observer transient).
    profile : bool
        Also run ``samples`` ticks under cProfile and return the top functions.

    Returns
    -------
    dict
        ``tick_*_us``, ``floor_*_us``, ``ratio_p50``, ``tracking_fraction`` and context.
    """
    if samples < 1 or warmup < 0:
        raise ValueError(f"samples must be >= 1 and warmup >= 0, got {samples}, {warmup}")
    config = config if config is not None else Config()
    harness = _Harness(config, f"hilbridge-bench-{os.getpid()}-{time.monotonic_ns()}")
    tick_ns: list[int] = []
    floor_ns: list[int] = []
    tracking = 0
    try:
        gc.collect()
        for i in range(warmup + samples):
            wheels = harness.wheels()
            # alternate the order so neither measurement always runs on a warmer cache
            if i % 2:
                t_tick = harness.tick()
                t_floor = harness.floor.run(harness.msg, wheels, harness.extra)
            else:
                t_floor = harness.floor.run(harness.msg, wheels, harness.extra)
                t_tick = harness.tick()
            if i >= warmup:
                tick_ns.append(t_tick)
                floor_ns.append(t_floor)
                tracking += harness.node.state is ControllerState.TRACKING
            harness.advance()
        result: dict[str, Any] = {"samples": samples, "warmup": warmup}
        result.update(_summary("tick", tick_ns))
        result.update(_summary("floor", floor_ns))
        result["ratio_p50"] = round(result["tick_p50_us"] / result["floor_p50_us"], 3)
        result["ratio_mean"] = round(result["tick_mean_us"] / result["floor_mean_us"], 3)
        result["tracking_fraction"] = round(tracking / samples, 4)
        result["controller"] = config.controller.controller
        result["prefilter"] = config.controller.prefilter.model
        result["crc_backend"] = harness.node.codec.crc_backend
        result["cantools_compiled"] = harness.node.codec.compiled
        if profile:
            result["profile"] = _profile(harness, samples)
    finally:
        harness.close()
    return result


class _Timer:
    """Accumulates the time spent in wrapped callables, per phase (ns)."""

    def __init__(self) -> None:
        self.ns: dict[str, int] = {}

    def wrap(self, phase: str, func: Callable[..., Any]) -> Callable[..., Any]:
        ns = self.ns
        ns.setdefault(phase, 0)
        clock = time.perf_counter_ns

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return func(*args, **kwargs)
            finally:
                ns[phase] += clock() - t0

        return timed

    def take(self) -> dict[str, int]:
        out = dict(self.ns)
        for k in self.ns:
            self.ns[k] = 0
        return out


def _instrument(harness: _Harness, timer: _Timer) -> None:
    """Wrap the node's phases (instance attributes shadow the methods; diagnostics only)."""
    node = harness.node
    core = node.core
    node.codec.decode = timer.wrap("decode", node.codec.decode)  # type: ignore[method-assign]
    node.codec.encode = timer.wrap("encode", node.codec.encode)  # type: ignore[method-assign]
    node.codec.encode_wheel = timer.wrap(  # type: ignore[method-assign]
        "encode", node.codec.encode_wheel
    )
    harness.bus_c.send = timer.wrap("send", harness.bus_c.send)  # type: ignore[method-assign]
    core.step = timer.wrap("core", core.step)  # type: ignore[method-assign]
    # inside the core (private attributes of ControllerCore: skipped if they change)
    for attr, methods, phase in (
        ("_pf", ("predict", "update"), "core.prefilter"),
        ("_obs", ("predict", "correct"), "core.observer"),
        ("_law", ("xi",), "core.law"),
    ):
        obj = getattr(core, attr, None)
        for name in methods:
            if obj is not None and callable(getattr(obj, name, None)):
                setattr(obj, name, timer.wrap(phase, getattr(obj, name)))


def measure_breakdown(config: Config | None = None, samples: int = 5_000) -> dict[str, Any]:
    """Mean time per phase of the tick and of the floor (µs), from instrumented runs.

    The wrappers add about 0.1-0.3 µs per call, so the phases sum to a little more than
    an uninstrumented tick; use :func:`measure_ticks` for the figures themselves.
    """
    config = config if config is not None else Config()
    harness = _Harness(config, f"hilbridge-breakdown-{os.getpid()}-{time.monotonic_ns()}")
    timer = _Timer()
    try:
        for _ in range(500):  # warm-up, and the core's first step re-creates its parts
            harness.tick()
            harness.advance()
        _instrument(harness, timer)
        timer.take()
        totals: dict[str, float] = {}
        total = 0
        for _ in range(samples):
            total += harness.tick()
            for k, v in timer.take().items():
                totals[k] = totals.get(k, 0.0) + v
            harness.advance()
        floor_totals: dict[str, float] = {}
        floor_total = 0
        for _ in range(samples):
            phases = harness.floor.run_phases(harness.msg, harness.wheels(), harness.extra)
            for k, v in phases.items():
                floor_totals[k] = floor_totals.get(k, 0.0) + v
            floor_total += sum(phases.values())
            harness.advance()
    finally:
        harness.close()
    tick = {k: round(v / samples / 1e3, 2) for k, v in totals.items()}
    inner = sum(tick.get(k, 0.0) for k in ("core.prefilter", "core.observer", "core.law"))
    tick["core.rest"] = round(tick.get("core", 0.0) - inner, 2)  # kinematics, limits, output
    outer = sum(tick.get(k, 0.0) for k in ("decode", "encode", "send", "core"))
    tick["total"] = round(total / samples / 1e3, 2)
    tick["node"] = round(tick["total"] - outer, 2)  # safety, plausibility, stats, frames
    floor = {k: round(v / samples / 1e3, 2) for k, v in floor_totals.items()}
    floor["total"] = round(floor_total / samples / 1e3, 2)
    return {"tick_phases_us": tick, "floor_phases_us": floor}


def _profile(harness: _Harness, n: int, top: int = 25) -> str:
    prof = cProfile.Profile()
    for _ in range(n):
        prof.enable()
        harness.tick()
        prof.disable()
        harness.advance()
    out = io.StringIO()
    stats = pstats.Stats(prof, stream=out)
    stats.sort_stats("tottime").print_stats(top)
    return out.getvalue()


# --------------------------------------------------------------------------- start-up

_CHILD = r"""
import json, sys, time
t_main = time.monotonic()
for name in filter(None, sys.argv[4].split(",")):
    sys.modules[name] = None  # emulate an install without this optional package
t0 = time.perf_counter()
import hilbridge.commands.controller  # the command's own imports
from hilbridge import transport
from hilbridge.codec import Codec, PositionFrame, WheelCommandFrame
from hilbridge.config import load_config
from hilbridge.nodes.controller import ControllerNode
from hilbridge.sdnotify import SystemdNotifier
import_s = time.perf_counter() - t0

config = load_config(sys.argv[2] if len(sys.argv) > 2 and sys.argv[2] else None)
bus_c = transport.open_bus(interface="virtual", channel=sys.argv[1])
bus_r = transport.open_bus(interface="virtual", channel=sys.argv[1])
try:
    node = ControllerNode(bus_c, config.controller, config.safety, lockstep=True,
                          notifier=SystemdNotifier(None))
    t_ready = time.monotonic()
    # the feeder (the robot, another process in real life): its set-up is not start-up
    t1 = time.perf_counter()
    robot = Codec()
    feeder_s = time.perf_counter() - t1
    first = None
    k = 0
    import math
    while k < int(sys.argv[3]):
        t = k / config.controller.rate_hz
        x, y = 2.0 * math.sin(t), 2.0 * math.cos(t)
        bus_r.send(robot.encode(PositionFrame(x, y)).message)
        node.poll(0.1)
        while (msg := bus_r.recv(0.0)) is not None:
            if first is None and isinstance(robot.decode(msg), WheelCommandFrame):
                first = time.monotonic()
        k += 1
    status = {}
    with open("/proc/self/status") as fh:
        for line in fh:
            key, _, value = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                status[key] = int(value.split()[0])
    print(json.dumps({
        "t_main": t_main, "t_ready": t_ready, "t_first_cmd": first, "import_s": import_s,
        "feeder_s": feeder_s, "rss_kb": status.get("VmRSS"), "hwm_kb": status.get("VmHWM"),
        "matplotlib": any(m == "matplotlib" or m.startswith("matplotlib.") for m in sys.modules),
        "heavy": [m for m in ("asammdf", "pandas", "scipy", "matplotlib") if sys.modules.get(m)],
        "modules": len(sys.modules), "state": node.state.name,
    }))
finally:
    bus_c.shutdown()
    bus_r.shutdown()
"""


def _one_startup(
    config_path: str | None, frames: int, importtime: bool, without: Sequence[str] = ()
) -> dict[str, Any]:
    cmd = [sys.executable]
    if importtime:
        cmd += ["-X", "importtime"]
    channel = f"hilbridge-startup-{os.getpid()}-{time.monotonic_ns()}"
    cmd += ["-c", _CHILD, channel, config_path or "", str(frames), ",".join(without)]
    t_spawn = time.monotonic()  # CLOCK_MONOTONIC is system-wide: comparable with the child's
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        raise RuntimeError(f"start-up child failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    child = json.loads(proc.stdout.strip().splitlines()[-1])
    if child["t_first_cmd"] is None:
        raise RuntimeError("start-up child sent no wheel command")
    child["startup_s"] = child["t_first_cmd"] - t_spawn - child["feeder_s"]
    child["interpreter_s"] = child["t_main"] - t_spawn
    if importtime:
        child["imports"] = _top_imports(proc.stderr)
    return child


def _top_imports(stderr: str, top: int = 12) -> list[tuple[str, float]]:
    """Top-level packages by cumulative import time (ms) from ``-X importtime`` output."""
    best: dict[str, float] = {}
    for line in stderr.splitlines():
        if not line.startswith("import time:") or "|" not in line:
            continue
        parts = line[len("import time:") :].split("|")
        if len(parts) != 3 or not parts[1].strip().isdigit():
            continue
        name = parts[2].rstrip()
        if name.startswith("  "):
            continue  # nested import: counted in its parent's cumulative time
        name = name.strip()
        best[name] = max(best.get(name, 0.0), int(parts[1]) / 1e3)
    return sorted(best.items(), key=lambda kv: -kv[1])[:top]


def measure_startup(
    config_path: str | None = None,
    runs: int = 3,
    frames: int = 3000,
    importtime: bool = False,
    without: Sequence[str] = (),
) -> dict[str, Any]:
    """Start-up to first command and resident memory, in fresh interpreters.

    Parameters
    ----------
    config_path : str, optional
        Configuration file the child loads (default: the defaults).
    runs : int
        Child processes; the median start-up is reported.
    frames : int
        Position frames each child processes before it reads its resident memory.
    importtime : bool
        Run one more child under ``-X importtime`` and report the slowest imports.
    without : sequence of str
        Packages the child must not import (as if not installed), e.g. ``["asammdf"]`` to
        measure a deployment without python-can's ``mf4`` extra in a development venv.

    Returns
    -------
    dict
        ``startup_s`` (median), ``startup_max_s``, ``interpreter_s``, ``import_s``,
        ``rss_mb``, ``rss_peak_mb``, ``matplotlib_imported``, ``modules``.
    """
    children = [_one_startup(config_path, frames, False, without) for _ in range(max(1, runs))]
    out: dict[str, Any] = {
        "startup_s": round(statistics.median(c["startup_s"] for c in children), 3),
        "startup_max_s": round(max(c["startup_s"] for c in children), 3),
        "startup_runs": len(children),
        "interpreter_s": round(statistics.median(c["interpreter_s"] for c in children), 3),
        "import_s": round(statistics.median(c["import_s"] for c in children), 3),
        "rss_mb": round(max(c["rss_kb"] for c in children) / 1024, 1),
        "rss_peak_mb": round(max(c["hwm_kb"] for c in children) / 1024, 1),
        "matplotlib_imported": any(c["matplotlib"] for c in children),
        "modules": max(c["modules"] for c in children),
        # packages that cost start-up time and memory (asammdf/pandas: python-can[mf4],
        # imported by `import can` when installed; scipy: imported by filterpy)
        "heavy_imports": children[-1]["heavy"],
        "startup_state": children[-1]["state"],
        "startup_without": list(without),
    }
    if importtime:
        out["slowest_imports_ms"] = _one_startup(config_path, 10, True, without)["imports"]
    return out


# --------------------------------------------------------------------------- all of it


def _check(result: dict[str, Any], targets: BenchTargets) -> dict[str, dict[str, Any]]:
    checks: dict[str, dict[str, Any]] = {}
    for key, limit in (
        ("ratio_p50", targets.ratio_p50),
        ("tick_p99_us", targets.tick_p99_us),
        ("rss_mb", targets.rss_mb),
        ("startup_s", targets.startup_s),
    ):
        if key in result:
            value = result[key]
            checks[key] = {"value": value, "limit": limit, "ok": bool(value <= limit)}
    if "matplotlib_imported" in result:
        ok = not result["matplotlib_imported"]
        checks["matplotlib_imported"] = {"value": result["matplotlib_imported"], "ok": ok}
    if "tracking_fraction" in result:
        # a bench that measured stop ticks would flatter the controller
        ok = result["tracking_fraction"] >= 0.99
        checks["tracking"] = {"value": result["tracking_fraction"], "limit": 0.99, "ok": ok}
    return checks


def run_bench(
    config: Config | None = None,
    config_path: str | None = None,
    samples: int = 20_000,
    warmup: int = 2_000,
    startup_runs: int = 3,
    profile: bool = False,
    importtime: bool = False,
    without: Sequence[str] = (),
    targets: BenchTargets = TARGETS,
) -> dict[str, Any]:
    """Ticks, floor, start-up and memory in one run, checked against ``targets``."""
    result: dict[str, Any] = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "load_avg_1m": round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else None,
    }
    result.update(measure_ticks(config, samples, warmup, profile))
    if startup_runs > 0:
        result.update(
            measure_startup(config_path, startup_runs, importtime=importtime, without=without)
        )
    checks = _check(result, targets)
    result["checks"] = checks
    result["ok"] = all(c["ok"] for c in checks.values())
    return result


def format_report(result: dict[str, Any]) -> str:
    """Human-readable report of :func:`run_bench`."""
    r = result
    lines = [
        f"hilbridge bench: {r['samples']} interleaved samples each (+{r['warmup']} warm-up), "
        f"controller {r['controller']}, prefilter {r['prefilter']}, "
        f"CRC {r['crc_backend']}; python {r['python']} {r['machine']}, "
        f"{r['cpus']} CPUs, load {r['load_avg_1m']}",
        f"  {'':8} {'p50':>9} {'p90':>9} {'p99':>9} {'max':>9} {'mean':>9}  (µs)",
    ]
    for name in ("tick", "floor"):
        vals = [r[f"{name}_{k}_us"] for k in ("p50", "p90", "p99", "max", "mean")]
        lines.append(f"  {name:8} " + " ".join(f"{v:9.1f}" for v in vals))
    lines.append(
        f"  ratio_p50 {r['ratio_p50']:.3f}   ratio_mean {r['ratio_mean']:.3f}   "
        f"tracking {r['tracking_fraction']:.1%}"
    )
    if "startup_s" in r:
        lines.append(
            f"  start-up to first command {r['startup_s']:.3f} s (median of "
            f"{r['startup_runs']}, max {r['startup_max_s']:.3f}; interpreter "
            f"{r['interpreter_s']:.3f} s, imports {r['import_s']:.3f} s)"
        )
        lines.append(
            f"  resident memory {r['rss_mb']:.1f} MB (peak {r['rss_peak_mb']:.1f} MB), "
            f"{r['modules']} modules, matplotlib imported: {r['matplotlib_imported']}, "
            f"heavy imports: {', '.join(r['heavy_imports']) or 'none'}"
            + (f" (run without: {', '.join(r['startup_without'])})" if r["startup_without"] else "")
        )
    for name, ms in r.get("slowest_imports_ms", []):
        lines.append(f"    import {name:30} {ms:8.1f} ms")
    for key, c in r["checks"].items():
        limit = f" (limit {c['limit']})" if "limit" in c else ""
        lines.append(f"  {'ok  ' if c['ok'] else 'FAIL'} {key} = {c['value']}{limit}")
    if "profile" in r:
        lines += ["", "cProfile of the tick (sorted by own time):", r["profile"]]
    return "\n".join(lines)
