"""Run the controller and the virtual robot together, in one process, on one bus.

Each node gets its own bus object on the same channel (python-can's ``virtual`` interface
connects bus objects of one process; SocketCAN connects any), and runs in its own thread:
the controller in a worker thread, the robot in the caller's. Lockstep or real time.
The run's numbers (tracking error against ground truth, frames, rejections, watchdog
events, latency, bus load) are gathered into a :class:`RunResult`.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import can
import numpy as np

from hilbridge.codec import Codec
from hilbridge.core.drive import DriveParams, RobotParams
from hilbridge.core.metrics import max_ss, rms_ss
from hilbridge.core.model_error import ModelError
from hilbridge.core.params import ControllerParams, NoiseParams
from hilbridge.core.safety import ControllerState, SafetyParams
from hilbridge.core.trajectory import make_trajectory
from hilbridge.drives.base import drives_class
from hilbridge.drives.config import DrivesConfig
from hilbridge.nodes.controller import ControllerNode
from hilbridge.nodes.endpoint import Listener
from hilbridge.nodes.robot import RobotNode
from hilbridge.timing import GcPauses, QuietGc
from hilbridge.transport import describe, open_bus, resolve_bus_kwargs

if TYPE_CHECKING:  # the type only: a run needs the node sections, not the loader
    from hilbridge.config import Config

__all__ = ["RunConfig", "RunResult", "reference_times", "run_in_process", "tracking_metrics"]

#: Longest wall-clock wait (s) of the robot for a controller whose drives start up.
DRIVES_START_TIMEOUT = 30.0

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunConfig:
    """What one in-process run does.

    Attributes
    ----------
    controller, safety, drive, robot, noise
        Parameters of the two nodes (``safety`` default: ``SafetyParams()``; the sensor rate
        is ``controller.rate_hz``).
    model_error : ModelError
        The virtual robot's plant model error (default: none).
    duration : float
        Simulated time (s); sample ``k`` runs from 0 to ``floor(duration * rate)``, like
        ``hilbridge sim``.
    lockstep : bool
        Lockstep (deterministic, as fast as possible) or real time.
    bus : dict
        Bus keyword arguments (see :func:`hilbridge.transport.open_bus`); default
        hilbridge's default bus.
    t_ss : float
        Start of the steady-state window of the metrics (s).
    budget : float, optional
        Controller tick budget (s).
    drives : DrivesConfig, optional
        Drive protocol of both nodes (the controller's backend, the robot's twin); None or
        ``"dbc"``: our own frames. With real drives the robot waits (up to
        ``DRIVES_START_TIMEOUT`` wall s) for the controller, which advertises itself once all
        axes are ready, so that both time bases start at the first position frame.
    lockstep_timeout : float, optional
        Lockstep: the longest wall-clock wait (s) of each node for the other (the robot for
        its commands, the controller for a position frame); None: the nodes' defaults.
        Both share this process and a failing node ends the run (the stop event), so only
        a hung node needs it: the default is long, and a machine that stalls (load,
        emulation) cannot change what a lockstep run computes.
    quiet_gc : bool
        Keep garbage collection out of the loops (:class:`hilbridge.timing.QuietGc`: start-up
        frozen, automatic collection off during the run, collections after controller ticks).
        False: Python's default collector (the pauses are measured either way).
    outage : (float, float), optional
        ``(start, duration)`` (s of robot time): the localisation sensor is silent then.
    """

    controller: ControllerParams = field(default_factory=ControllerParams)
    safety: SafetyParams | None = None
    drive: DriveParams = field(default_factory=DriveParams)
    robot: RobotParams = field(default_factory=RobotParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    model_error: ModelError = field(default_factory=ModelError)
    duration: float = 30.0
    lockstep: bool = True
    bus: dict[str, Any] = field(default_factory=dict)
    t_ss: float = 10.0
    budget: float | None = None
    drives: DrivesConfig | None = None
    lockstep_timeout: float | None = 60.0
    quiet_gc: bool = True
    outage: tuple[float, float] | None = None

    @classmethod
    def from_config(cls, config: Config, **run: Any) -> RunConfig:
        """The run of a whole configuration (its node sections), with ``run``'s fields."""
        return cls(
            controller=config.controller,
            safety=config.safety,
            drive=config.drive,
            robot=config.robot,
            noise=config.noise,
            model_error=config.model_error,
            **run,
        )

    def __post_init__(self) -> None:
        if self.outage is not None:
            start, length = self.outage
            if not (math.isfinite(start) and start >= 0 and math.isfinite(length) and length > 0):
                raise ValueError(f"outage: (start >= 0, duration > 0) in s, got {self.outage!r}")


@dataclass
class RunResult:
    """Outcome of an in-process run (nodes kept for plots and tests)."""

    summary: dict[str, Any]
    controller: ControllerNode
    robot: RobotNode


def _controller_times(robot: RobotNode) -> np.ndarray:
    """The controller's time of each recorded robot sample: ``k`` periods of its rate."""
    rh = robot.history
    if rh is None:
        return np.zeros(0)
    k = np.round(rh.column("t") / robot.period)
    return k * robot.nominal_period


def reference_times(robot: RobotNode, controller: ControllerNode) -> np.ndarray:
    """The controller's reference time at each of the robot's recorded samples (s).

    The controller's tick for sample ``k`` runs at sensor time ``k / rate``; its reference
    time ``t_ref`` is that time unless the reference was held while the robot was stopped
    (``trajectory.on_stop = "hold"``). Samples without a tick of their own (lost or late
    frames) are interpolated between ticks. Without a controller history: the samples' times.
    """
    ch = controller.history
    t = _controller_times(robot)
    if ch is None or not len(ch):
        return t
    tc, tr = ch.column("t"), ch.column("t_ref")
    # one value per tick time (a timer's stop tick may repeat the last time): the last one
    keep = np.append(tc[1:] != tc[:-1], True)
    tc, tr = tc[keep], tr[keep]
    order = np.argsort(tc, kind="stable")
    return np.interp(t, tc[order], tr[order])


def tracking_metrics(
    robot: RobotNode,
    controller: ControllerParams,
    t_ss: float = 10.0,
    t_ref: np.ndarray | None = None,
) -> dict[str, float]:
    """Tracking error of a recorded robot run against the controller's reference.

    The controller's time base starts at the robot's first position frame (true when the
    controller listens before the robot starts), so sample ``k`` is compared with
    ``r(t_ref[k])``, the controller's reference time at that sample (default: ``k / rate``,
    see :func:`reference_times`). Same definitions as ``hilbridge sim``: norms over
    ``t >= t_ss``.
    """
    hist = robot.history
    if hist is None or not len(hist):
        return {"rms_ss": math.nan, "max_ss": math.nan, "rms_meas_ss": math.nan}
    traj = make_trajectory(controller.trajectory)
    t = _controller_times(robot)
    if t_ref is None:
        t_ref = t
    truth = np.column_stack((hist.column("x"), hist.column("y")))
    meas = np.column_stack((hist.column("x_meas"), hist.column("y_meas")))
    ref = traj.positions(t_ref)
    return {
        "rms_ss": rms_ss(t, truth - ref, t_ss),
        "max_ss": max_ss(t, truth - ref, t_ss),
        "rms_meas_ss": rms_ss(t, meas - ref, t_ss),
    }


def _waits(cfg: RunConfig) -> dict[str, Any]:
    return {} if cfg.lockstep_timeout is None else {"lockstep_timeout": cfg.lockstep_timeout}


class _BitCounter:
    """Listener counting worst-case frame bits (observed bus load) without keeping frames."""

    def __init__(self) -> None:
        from hilbridge.busload import frame_bits_worst_case

        self._bits = frame_bits_worst_case
        self._cache: dict[tuple[int, bool], int] = {}
        self.bits = 0
        self.frames = 0

    def __call__(self, msg: can.Message) -> None:
        key = (msg.dlc, msg.is_extended_id)
        b = self._cache.get(key)
        if b is None:
            b = self._cache[key] = self._bits(msg.dlc, msg.is_extended_id)
        self.bits += b
        self.frames += 1


def _with_outage(
    outage: tuple[float, float], on_period: Callable[[RobotNode], None] | None
) -> Callable[[RobotNode], None]:
    """An ``on_period`` that silences the robot's sensor over ``outage`` (start, duration)."""
    start, length = outage

    def script(robot: RobotNode) -> None:
        # after publishing frame k: frames from start to start + length are not sent
        t_next = (robot.k + 1) * robot.period
        robot.sensor_fault = "silent" if start - 1e-9 <= t_next < start + length - 1e-9 else None
        if on_period is not None:
            on_period(robot)

    return script


def run_in_process(
    cfg: RunConfig,
    *,
    listeners: Iterable[Listener] = (),
    on_period: Callable[[RobotNode], None] | None = None,
    wrap_bus: Callable[[str, can.BusABC], can.BusABC] | None = None,
    stop: threading.Event | None = None,
    bitrate: int = 500_000,
) -> RunResult:
    """Run controller and robot together and summarise.

    Parameters
    ----------
    cfg : RunConfig
        The run.
    listeners : iterable of callables
        Get every frame on the bus once, e.g. a RunLog: attached to the controller's
        endpoint, which sees the robot's frames as it received them (with the bus's
        timestamps, its event times) and its own as sent; a re-run of such a log makes the
        controller's decisions.
    on_period : callable, optional
        Called by the robot after every sensor period (progress, fault scripts).
    wrap_bus : callable, optional
        ``wrap_bus(node_name, bus) -> bus``: e.g. a fault-injecting wrapper per node.
    stop : threading.Event, optional
        Set to end the run early (e.g. on SIGINT).
    bitrate : int
        Bit rate for the observed bus-load figure (bit/s).

    Returns
    -------
    RunResult
    """
    bus_kwargs = resolve_bus_kwargs(cfg.bus)
    stop = stop if stop is not None else threading.Event()
    period = 1.0 / cfg.controller.rate_hz  # the sensor's too: one tick per position frame
    safety = cfg.safety if cfg.safety is not None else SafetyParams()
    # drives with a start-up (cia402, odrive): the robot waits for the controller
    with_drives = cfg.drives is not None and drives_class(cfg.drives.protocol).startup
    stop_requested = False  # the caller ended the run early (e.g. SIGINT)
    if cfg.outage is not None:
        on_period = _with_outage(cfg.outage, on_period)
    # histories sized for the run (preallocated: recording allocates nothing per tick); at
    # most a position tick and a timer tick per period
    n_samples = math.floor(cfg.duration / period + 1e-9) + 1 if math.isfinite(cfg.duration) else 0
    rows_robot = n_samples + 1 if n_samples else True
    rows_controller = 2 * n_samples + 16 if n_samples else True
    counter = _BitCounter()
    buses: list[can.BusABC] = []
    quiet = QuietGc() if cfg.quiet_gc else None
    pauses = quiet.pauses if quiet is not None else GcPauses()
    try:
        for name in ("controller", "robot"):
            bus = open_bus(**bus_kwargs)
            buses.append(bus)
            if wrap_bus is not None:
                buses[-1] = wrap_bus(name, bus)
        c_bus, r_bus = buses
        controller = ControllerNode(
            c_bus,
            cfg.controller,
            safety,
            codec=Codec(),
            listeners=listeners,
            lockstep=cfg.lockstep,
            budget=cfg.budget,
            record=rows_controller,
            brake_on_exit=False,  # the robot has finished: nothing left to stop
            drives=cfg.drives,
            quiet_gc=quiet,  # (one process: the controller's quiet points serve both)
            **_waits(cfg),
        )
        robot = RobotNode(
            r_bus,
            cfg.robot,
            cfg.drive,
            cfg.noise,
            cfg.controller.geometry,
            codec=Codec(),
            listeners=[counter],
            lockstep=cfg.lockstep,
            record=rows_robot,
            drives=cfg.drives,
            wait_for_controller=DRIVES_START_TIMEOUT if with_drives else 0.0,
            model_error=cfg.model_error,
            rate_hz=cfg.controller.rate_hz,
            **_waits(cfg),
        )
        errors: list[BaseException] = []

        def controller_main() -> None:
            try:
                # it ends after answering the robot's last frame (not when it notices the
                # robot is gone): a run that tracked to its end ends TRACKING
                controller.run(stop, max_ticks=n_samples or None)
            except BaseException as exc:  # noqa: BLE001 - reported by the caller's thread
                errors.append(exc)
                stop.set()

        worker = threading.Thread(target=controller_main, name="hilbridge-controller")
        if quiet is not None:
            quiet.start()  # start-up is done: freeze it, no automatic collection from here
        else:
            pauses.start()
        wall0 = time.perf_counter()
        worker.start()
        try:
            robot.run(stop, duration=cfg.duration, on_period=on_period)
            stop_requested = stop.is_set() and not errors
        finally:
            wall = time.perf_counter() - wall0
            stop.set()
            worker.join(timeout=10.0)
        # the last frames (the robot's after the controller's last tick, the controller's
        # last status) are counted and logged too
        while robot.endpoint.recv_message(0.0) is not None:
            pass
        while controller.endpoint.recv_message(0.0) is not None:
            pass
        if errors:
            raise errors[0]
        if worker.is_alive():  # pragma: no cover - the controller polls stop every 0.1 s
            raise RuntimeError("controller thread did not stop")
    finally:
        if quiet is not None:
            quiet.stop()
        pauses.stop()
        for bus in buses:
            bus.shutdown()

    sim_s = max(0, robot.k - 1) * period  # time of the last sample
    csum = controller.summary()
    rsum = robot.summary()
    metrics = tracking_metrics(robot, cfg.controller, cfg.t_ss, reference_times(robot, controller))
    lat = controller.stats.summary()
    summary: dict[str, Any] = {
        "controller": cfg.controller.controller,
        "noise": cfg.noise.kind,
        "sigma": cfg.noise.sigma,
        "seed": cfg.noise.seed,
        "mode": "lockstep" if cfg.lockstep else "realtime",
        "ideal_drives": cfg.drive.ideal,
        "bus": describe(bus_kwargs),
        **{k: float(v) for k, v in metrics.items()},
        "frames_tx": csum["frames_tx"] + rsum["frames_tx"],
        "frames_rx": csum["frames_rx"] + rsum["frames_rx"],
        "rejected": csum["rejected"] + rsum["rejected"],
        "rejections": {
            "controller": csum["rejections"],
            "robot": rsum["rejections"],
        },
        "lost_frames": csum["lost_frames"] + rsum["lost_frames"],
        "watchdog_trips": rsum["watchdog_trips"],
        "safe_stops": csum["safe_stops"],
        "controller_state": csum["state"],
        "controller_stopped_by": csum["stopped_by"],
        "stopped_by": "stop" if stop_requested else "duration",
        "lockstep_timeouts": rsum["lockstep_timeouts"],
        "saturated": {**csum["saturated"]},
        "latency_p50_ms": lat.p50_ms,
        "latency_p99_ms": lat.p99_ms,
        "latency_max_ms": lat.max_ms,
        "latency_jitter_ms": lat.jitter_ms,
        "overruns": lat.overruns,
        "budget_ms": lat.budget_ms,
        "quiet_gc": cfg.quiet_gc,
        "outage": list(cfg.outage) if cfg.outage is not None else None,
        **pauses.as_dict(),
        "bus_load": counter.bits / sim_s / bitrate if sim_s > 0 else math.nan,
        "bus_bitrate": bitrate,
        "wall_s": wall,
        "sim_s": sim_s,
        "wall_per_sim": wall / sim_s if sim_s > 0 else math.nan,
        "transitions": csum["transitions"],
        "drives": cfg.drives.protocol if cfg.drives is not None else "dbc",
    }
    if "drives" in csum:
        summary["drive_faults"] = csum["drives"]["faults"]
        summary["drives_ready"] = csum["drives"]["ready"]
    if not cfg.lockstep:
        summary["sensor_deadline_p99_ms"] = rsum.get("deadline_p99_ms")
        summary["arrival_jitter_p99_ms"] = csum.get("arrival_jitter_p99_ms")
        summary["sensor_missed"] = rsum["sensor_missed"]
    if controller.safety.state is ControllerState.SAFE_STOP:
        log.warning("run ended with the controller in SAFE_STOP")
    return RunResult(summary=summary, controller=controller, robot=robot)
