"""One interface for the robot's drives, a registry of protocols, and their emulated twins.

In the style of python-can's backends (``can.interfaces.BACKENDS``: a name -> (module, class)
table, imported on first use): the controller codes against :class:`Drives`, never a
protocol; the virtual robot against :class:`DriveTwin`. The protocols: ``dbc`` (our own
``WheelCmd`` / ``DriveStatus`` frames, :mod:`hilbridge.drives.dbc`), ``cia402`` and
``odrive``, each with its twin. Frames go in and out through the node's one endpoint: a
backend is given ``send`` (a callable taking a ``can.Message``; :meth:`Drives.for_node` and
:meth:`DriveTwin.for_node` also give it the node's codec) and is fed every received message
whose ID is in :meth:`Drives.receive_ids` by :meth:`Drives.handle`. Nothing here opens a
bus or starts a thread that reads one.
"""

from __future__ import annotations

import importlib
import math
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import can

from hilbridge.core.drive import DriveUnitModel
from hilbridge.drives.config import DrivesConfig
from hilbridge.idplan import IdUse

if TYPE_CHECKING:
    from hilbridge.codec import Codec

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
    "open_drives",
    "open_twin",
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
    #: The axes must be brought up before they follow set-points (and are not ready until
    #: then): the controller waits for :attr:`ready` before it tracks, and a re-run leaves
    #: the recorded start-up frames out. False: ready from the start (``dbc``).
    startup: ClassVar[bool] = True
    #: Longest wait (s) between two calls of :meth:`tick` (start-up steps, heartbeats,
    #: timeouts); ``math.inf``: :meth:`tick` has nothing to do and the node does not call it.
    service_interval: ClassVar[float] = 0.005

    def __init__(self, config: DrivesConfig, send: Send) -> None:
        self.config = config
        self.send = send
        self._faults: list[DriveFault] = []
        self.fault_log: list[DriveFault] = []

    @classmethod
    def for_node(
        cls,
        config: DrivesConfig,
        send: Send,
        codec: Codec,
        saturated: Counter[str] | None = None,
        period: float | None = None,
    ) -> Drives:
        """The backend of a node whose endpoint sends with ``send`` and decodes with ``codec``.

        ``saturated``: the node's count of saturated signals; ``period``: the node's sensor
        period (s; None: the default rate's). A protocol of its own needs only ``send``;
        ``dbc`` sends the node's own DBC frames with the node's codec, and its drive units
        report every ``HilTickDivider`` sensor periods.
        """
        return cls(config, send)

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
    def command(
        self, now: float, wheels: Sequence[tuple[float, float]], brake: bool = False
    ) -> None:
        """Set-points of the four wheels ``(speed m/s, angle rad)``, FL first.

        ``brake``: the controller is stopping (its stop action); a protocol with a brake
        flag sets it (``dbc``), the others follow the (ramped) zero speed they are sent.
        """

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

    def observe(self, frame: object, now: float) -> None:  # noqa: B027 - optional hook
        """A frame of the node's own DBC that the node does not act on itself, received at
        ``now`` (s; decoded by the node's codec; ``dbc``: the ``DriveStatus`` frames). A
        no-op by default; a fault it finds waits in :attr:`faults_pending`."""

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
    #: The drives boot and are configured before they follow set-points: the robot ticks
    #: the twin while it waits for the controller. False (``dbc``): nothing to bring up;
    #: the twin is first ticked with the first position frame.
    startup: ClassVar[bool] = True

    def __init__(self, config: DrivesConfig, send: Send, models: Sequence[DriveUnitModel]) -> None:
        if len(models) != 4:
            raise ValueError(f"models: need 4 drive units, got {len(models)}")
        self.config = config
        self.send = send
        self.models = list(models)
        self._arrived: dict[int, set[str]] = {}

    @classmethod
    def for_node(
        cls,
        config: DrivesConfig,
        send: Send,
        models: Sequence[DriveUnitModel],
        codec: Codec,
        saturated: Counter[str] | None = None,
        period: float | None = None,
    ) -> DriveTwin:
        """The twin of a robot node whose endpoint sends with ``send`` and decodes with
        ``codec`` (as :meth:`Drives.for_node`); ``period``: the robot's sensor period (s).
        A protocol of its own needs only ``send``; ``dbc`` answers with the node's DBC."""
        return cls(config, send, models)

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
        """Wheel ``unit``'s current set-point in wheel units: (speed m/s, angle rad, enabled);
        not enabled: the wheel ramps to zero (a disabled axis, or a brake command)."""

    def speeds(self) -> list[float]:
        """The four wheel speeds (m/s) of the models."""
        return [m.speed for m in self.models]


#: registry: name -> (module, Drives class, DriveTwin class), imported on first use
#: ("": no DriveTwin class)
BACKENDS: dict[str, tuple[str, str, str]] = {
    "dbc": ("hilbridge.drives.dbc", "DbcDrives", "DbcTwin"),
    "cia402": ("hilbridge.drives.cia402", "Cia402Drives", "Cia402Twin"),
    "odrive": ("hilbridge.drives.odrive", "OdriveDrives", "OdriveTwin"),
}
#: the protocols with an emulated twin class
TWINS = {name: entry for name, entry in BACKENDS.items() if entry[2]}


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
    """The :class:`DriveTwin` registered as ``name``.

    Raises
    ------
    ValueError
        ``name`` is not registered, or has no twin class.
    """
    if name in BACKENDS and not BACKENDS[name][2]:
        raise ValueError(f"drives: protocol {name!r} has no DriveTwin")
    return _load(name, 2)


def open_twin(
    config: DrivesConfig,
    send: Send,
    models: Sequence[DriveUnitModel],
    codec: Codec,
    saturated: Counter[str] | None = None,
    period: float | None = None,
) -> DriveTwin:
    """The twin of ``config.protocol`` for a robot node (:meth:`DriveTwin.for_node`)."""
    return twin_class(config.protocol).for_node(config, send, models, codec, saturated, period)


def open_drives(
    config: DrivesConfig,
    send: Send,
    codec: Codec,
    saturated: Counter[str] | None = None,
    period: float | None = None,
) -> Drives:
    """The backend of ``config.protocol`` for a node (:meth:`Drives.for_node`)."""
    return drives_class(config.protocol).for_node(config, send, codec, saturated, period)


def finite(x: float) -> float:
    """``x`` if finite else NaN (feedback that is not a number is no feedback)."""
    return x if math.isfinite(x) else math.nan
