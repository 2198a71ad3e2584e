"""A lockstep loop of a Drives adapter and its twin on two in-process virtual buses."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence

import can

from hilbridge.core.drive import DriveParams, DriveUnitModel
from hilbridge.drives.base import Drives, DriveTwin, drives_class, twin_class
from hilbridge.drives.config import DrivesConfig


class Loop:
    """Controller adapter on ``bus_c``, twin on ``bus_r``; ``step`` is one tick of ``dt``."""

    def __init__(
        self,
        make_bus: Callable[[], can.BusABC],
        config: DrivesConfig,
        dt: float = 0.01,
        drive: DriveParams | None = None,
    ) -> None:
        self.bus_c, self.bus_r = make_bus(), make_bus()
        self.config = config
        self.dt = dt
        self.models = [DriveUnitModel(drive or DriveParams(), dt) for _ in range(4)]
        self.drives: Drives = drives_class(config.protocol)(config, self.bus_c.send)
        self.twin: DriveTwin = twin_class(config.protocol)(config, self.bus_r.send, self.models)
        self.t = 0.0
        self.killed = False
        self.faults: list = []  # type: ignore[type-arg]
        self.unhandled = 0

    def _drain(self, bus: can.BusABC, handle: Callable[[can.Message, float], bool]) -> None:
        while (msg := bus.recv(0)) is not None:
            if not handle(msg, self.t):
                self.unhandled += 1

    def step(self, wheels: Sequence[tuple[float, float]] = ((0.0, 0.0),) * 4) -> None:
        # lockstep: while the adapter's blocking SDO job runs in its worker, simulated time
        # stands still and only frames move (the job's own timeouts are wall-clock)
        spins = 0
        while getattr(self.drives, "configuring", False) and not self.killed and spins < 20000:
            self._drain(self.bus_c, self.drives.handle)
            self._drain(self.bus_r, self.twin.handle)
            self.twin.tick(self.t)
            time.sleep(0.0002)
            spins += 1
        if not self.killed:
            self._drain(self.bus_c, self.drives.handle)
            self.drives.tick(self.t)
            self.drives.command(self.t, wheels)
            for f in self.drives.poll_faults():
                self.faults.append(f)
        else:
            while self.bus_c.recv(0) is not None:
                pass
        self._drain(self.bus_r, self.twin.handle)
        for m in self.models:
            m.advance(self.t, self.dt)
        self.t = round(self.t + self.dt, 9)
        self.twin.tick(self.t)

    def run(self, n: int, wheels: Sequence[tuple[float, float]] = ((0.0, 0.0),) * 4) -> None:
        for _ in range(n):
            self.step(wheels)

    def until(self, cond: Callable[[], bool], limit: float, wheels=((0.0, 0.0),) * 4) -> float:  # type: ignore[no-untyped-def]
        """Step until ``cond()``; return the time it took (s); math.inf past ``limit``."""
        t0 = self.t
        while self.t - t0 <= limit:
            if cond():
                return self.t - t0
            self.step(wheels)
        return math.inf
