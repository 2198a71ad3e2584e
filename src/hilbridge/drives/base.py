"""One interface for the robot's drives, a registry of protocols, and their emulated twins.

In the style of python-can's backends (``can.interfaces.BACKENDS``: a name -> (module, class)
table, imported on first use): the controller codes against :class:`Drives`, never a
protocol; the virtual robot against :class:`DriveTwin`. Frames go in and out through the
node's one endpoint: a backend is given ``send`` (a callable taking a ``can.Message``) and is
fed every received message whose ID is in :meth:`Drives.receive_ids` by :meth:`Drives.handle`.
Nothing here opens a bus or starts a thread that reads one.
"""

from __future__ import annotations

import importlib
import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import ClassVar

import can

from hilbridge.core.drive import DriveUnitModel
from hilbridge.drives.config import DrivesConfig
from hilbridge.idplan import IdUse

__all__ = [
    "BACKENDS",
    "TWINS",
    "AxisFeedback",
    "DriveFault",
    "DriveTwin",
    "Drives",
    "Send",
    "Traffic",
    "drives_class",
    "twin_class",
]

Send = Callable[[can.Message], object]


@dataclass(frozen=True)
class DriveFault:
    """A drive fault the controller must act on (SAFE_STOP, quick stop of the other axes).

    ``kind``: ``"emcy"``, ``"fault_bit"``, ``"axis_error"``, ``"heartbeat"`` (lost),
    ``"left_enabled"``, ``"power_cycle"`` (boot-up seen while running), ``"startup"``.
    """

    t: float
    axis: str
    kind: str
    detail: str

    def __str__(self) -> str:
        return f"{self.axis}: {self.kind}: {self.detail}"


@dataclass(frozen=True)
class AxisFeedback:
    """The last feedback of one axis: ``value`` in wheel units (m/s or rad; NaN: none yet)."""

    axis: str
    ready: bool
    value: float
    state: str


@dataclass(frozen=True)
class Traffic:
    """A periodic frame of a backend, for the bus load (``busload.MessageTiming``)."""

    name: str
    frame_id: int
    dlc: int
    cycle_time_ms: int = 0
    tick_divider: int = 0
    extended: bool = False


def _axis_name(unit: str, kind: str, node_id: int) -> str:
    return f"{unit} {kind} (node {node_id})"


class Drives(ABC):
    """The controller's side of the drives: four wheels, two axes each.

    Parameters
    ----------
    config : DrivesConfig
        Node IDs, scaling, timings.
    send : callable
        Sends one ``can.Message`` through the node's endpoint.
    """

    #: registry name
    name: ClassVar[str] = ""

    def __init__(self, config: DrivesConfig, send: Send) -> None:
        self.config = config
        self.send = send
        self._faults: list[DriveFault] = []
        self.fault_log: list[DriveFault] = []

    # -- what the node asks -------------------------------------------------------------
    @abstractmethod
    def receive_ids(self) -> frozenset[int]:
        """IDs :meth:`handle` consumes (for receive filters and the node's dispatch)."""

    @abstractmethod
    def handle(self, msg: can.Message, now: float) -> bool:
        """Consume one received message at ``now`` (s); True if it was this backend's."""

    @abstractmethod
    def tick(self, now: float) -> None:
        """Periodic work at ``now`` (s): start-up steps, heartbeats, timeouts."""

    @abstractmethod
    def command(self, now: float, wheels: Sequence[tuple[float, float]]) -> None:
        """Set-points of the four wheels ``(speed m/s, angle rad)``, FL first."""

    @abstractmethod
    def quick_stop(self, now: float) -> None:
        """Stop every axis along its quick-stop ramp (after a fault elsewhere)."""

    @property
    @abstractmethod
    def ready(self) -> bool:
        """All eight axes are enabled and following set-points."""

    @abstractmethod
    def feedback(self) -> list[AxisFeedback]:
        """The eight axes' last feedback, FL traction first."""

    @abstractmethod
    def recover(self, now: float) -> None:
        """Explicit recovery: restart the start-up of every axis not ready (never implicit)."""

    @abstractmethod
    def setpoint_ids(self) -> dict[int, tuple[int, str]]:
        """IDs of the set-point frames :meth:`command` sends: ``{id: (wheel 0..3, name)}``."""

    @abstractmethod
    def sent_ids(self) -> frozenset[int]:
        """Every ID this backend sends (set-points, NMT, SDO requests, heartbeat)."""

    @abstractmethod
    def assume_ready(self, now: float) -> None:
        """Replay: take every axis as started (the recorded start-up is not re-run)."""

    @abstractmethod
    def id_uses(self) -> list[IdUse]:
        """Every CAN ID this backend's devices use (for :func:`hilbridge.idplan.check`)."""

    @abstractmethod
    def traffic(self, rate_hz: float) -> list[Traffic]:
        """Periodic frames at a controller rate of ``rate_hz`` (for the bus load)."""

    # -- faults --------------------------------------------------------------------------
    def _fault(self, now: float, axis: str, kind: str, detail: str) -> None:
        f = DriveFault(now, axis, kind, detail)
        self._faults.append(f)
        if len(self.fault_log) < 1000:
            self.fault_log.append(f)

    @property
    def faults_pending(self) -> bool:
        """Faults wait for :meth:`poll_faults` (the node acts on them at once)."""
        return bool(self._faults)

    def poll_faults(self) -> list[DriveFault]:
        """Faults since the last call, oldest first."""
        out, self._faults = self._faults, []
        return out

    def close(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Release what the backend holds (no bus: the node owns it)."""


class DriveTwin(ABC):
    """The virtual robot's side: a protocol in front of the drive-unit models.

    Parameters
    ----------
    config : DrivesConfig
        The same node IDs and scaling as the controller's.
    send : callable
        Sends one ``can.Message`` through the robot's endpoint.
    models : sequence of 4 DriveUnitModel
        The drive dynamics of FL, FR, RL, RR.
    """

    name: ClassVar[str] = ""

    def __init__(self, config: DrivesConfig, send: Send, models: Sequence[DriveUnitModel]) -> None:
        if len(models) != 4:
            raise ValueError(f"models: need 4 drive units, got {len(models)}")
        self.config = config
        self.send = send
        self.models = list(models)
        self._arrived: dict[int, set[str]] = {}

    @abstractmethod
    def receive_ids(self) -> frozenset[int]:
        """IDs the twin consumes."""

    @abstractmethod
    def handle(self, msg: can.Message, now: float) -> bool:
        """Consume one received message at ``now`` (s)."""

    @abstractmethod
    def tick(self, now: float) -> None:
        """After the models advanced to ``now``: watchdogs, heartbeats, feedback frames."""

    @abstractmethod
    def inject(self, fault: str, unit: str, axis: str = "traction", now: float = 0.0) -> None:
        """Inject a fault: ``"emcy"``, ``"fault_bit"``, ``"power_cycle"``, ``"silent"``
        (no heartbeat), ``"slow_sdo"`` / ``"no_sdo"`` (CiA 402), ``"axis_error"`` (ODrive)."""

    def take_setpoints(self) -> list[int]:
        """Wheels (0..3, FL first) whose two set-points (traction and steering) have both
        arrived since the wheel was last taken: the wheel's whole command is in."""
        done = sorted(u for u, axes in self._arrived.items() if len(axes) == 2)
        for u in done:
            del self._arrived[u]
        return done

    def _setpoint_arrived(self, unit: int, kind: str) -> None:
        self._arrived.setdefault(unit, set()).add(kind)

    @abstractmethod
    def setpoint(self, unit: int) -> tuple[float, float, bool]:
        """Wheel ``unit``'s current set-point in wheel units: (speed m/s, angle rad, enabled)."""

    def speeds(self) -> list[float]:
        """The four wheel speeds (m/s) of the models."""
        return [m.speed for m in self.models]


#: registry: name -> (module, Drives class, DriveTwin class), imported on first use
BACKENDS: dict[str, tuple[str, str, str]] = {
    "cia402": ("hilbridge.drives.cia402", "Cia402Drives", "Cia402Twin"),
    "odrive": ("hilbridge.drives.odrive", "OdriveDrives", "OdriveTwin"),
}
TWINS = BACKENDS


def _load(name: str, which: int) -> type:
    try:
        entry = BACKENDS[name]
    except KeyError:
        raise ValueError(
            f"drives: unknown protocol {name!r} (known: {', '.join(sorted(BACKENDS))})"
        ) from None
    module = importlib.import_module(entry[0])
    cls: type = getattr(module, entry[which])
    return cls


def drives_class(name: str) -> type[Drives]:
    """The :class:`Drives` implementation registered as ``name``."""
    return _load(name, 1)


def twin_class(name: str) -> type[DriveTwin]:
    """The :class:`DriveTwin` registered as ``name``."""
    return _load(name, 2)


def finite(x: float) -> float:
    """``x`` if finite else NaN (feedback that is not a number is no feedback)."""
    return x if math.isfinite(x) else math.nan
