"""The CAN wire contract: typed encode/decode of the frames in ``dbc/hilbridge.dbc``.

This is the only module that imports :mod:`cantools` or reads the DBC. Every frame a node
sends or receives goes through a :class:`Codec`:

* :meth:`Codec.encode` saturates every value to the DBC range (and reports which signals it
  saturated), maps non-finite values to a safe value (wheel: speed 0 and brake), and applies
  AUTOSAR E2E profile 2 (CRC-8H2F in byte 0, 4-bit alive counter in the low nibble of byte 1,
  a data ID per message) to the protected frames (position and wheel commands);
* :meth:`Codec.decode` never raises: anything it cannot accept becomes a :class:`Rejection`
  counted in :attr:`Codec.rejections` by reason.

The E2E data ID of a protected message is the DBC message attribute ``HilE2EDataID``
(``HilE2EProfile = "P02"`` marks the message as protected); it is passed to
:func:`cantools.autosar.end_to_end.compute_profile2_crc` as an int (the DBC format carries no
AUTOSAR E2E properties that cantools could read itself).

cantools' CRC goes through ``crccheck``, pure Python (about 6 us a frame). When the compiled
``fastcrc`` package is installed, the codec computes the same CRC-8H2F with it (about 0.1 us)
after checking at start-up that it agrees with ``compute_profile2_crc`` on a set of payloads;
:attr:`Codec.crc_backend` says which is in use.
"""

from __future__ import annotations

import collections
import importlib.resources
import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Any

import can
import cantools
from cantools.autosar.end_to_end import compute_profile2_crc

from hilbridge.core.safety import ControllerState
from hilbridge.errors import HilbridgeError

_fast_crc8: Callable[[bytes], int] | None
try:  # optional compiled CRC-8H2F (same polynomial/init/xorout as crccheck.Crc8Autosar)
    from fastcrc.crc8 import autosar as _fast_crc8
except ImportError:  # pragma: no cover - depends on the environment
    _fast_crc8 = None

__all__ = [
    "COUNTER_MODULO",
    "DBC_NODES",
    "DEFAULT_MAX_DELTA_COUNTER",
    "NODE_CONTROLLER",
    "NODE_ROBOT",
    "POSITION_QUALITY_INVALID",
    "REJECTION_REASONS",
    "Codec",
    "CodecError",
    "ControllerState",
    "ControllerStatusFrame",
    "DriveStatusFrame",
    "DriveUnit",
    "Encoded",
    "Frame",
    "HeartbeatFrame",
    "MessageInfo",
    "PositionFrame",
    "Rejection",
    "WheelCommandFrame",
    "default_dbc_path",
]

#: E2E profile 2 alive counter: 4 bits.
COUNTER_MODULO = 16
#: Largest accepted counter step (1 = no frame lost). A larger step is "counter_stale": with a
#: 4-bit counter a step of 8..15 is more likely an old (delayed/replayed) frame than 7+ lost
#: ones, and by then the controller's safety monitor has stopped the robot anyway.
DEFAULT_MAX_DELTA_COUNTER = 7
#: Heartbeat node numbers (heartbeat ID = 0x700 + node, CANopen style).
NODE_CONTROLLER = 1
NODE_ROBOT = 2
#: Position quality meaning "no fix": sent when the sensor's position is non-finite.
POSITION_QUALITY_INVALID = 15
#: The DBC nodes (BU_) each hilbridge node stands for (receive filters).
DBC_NODES: dict[str, tuple[str, ...]] = {
    "controller": ("CONTROLLER",),
    "robot": ("LOC_SENSOR", "DU_FL", "DU_FR", "DU_RL", "DU_RR", "ROBOT"),
}

REJECTION_REASONS = (
    "unknown_id",
    "dlc",
    "crc",
    "counter_repeated",
    "counter_stale",
    "out_of_range",
    "malformed",
    "remote",
    "error_frame",
)


class DriveUnit(IntEnum):
    """Drive unit (wheel) index; order FL, FR, RL, RR everywhere."""

    FL = 0
    FR = 1
    RL = 2
    RR = 3


class CodecError(HilbridgeError):
    """The DBC cannot be found or does not define the frames the codec needs."""


# --------------------------------------------------------------------------- frames


@dataclass(frozen=True)
class PositionFrame:
    """Robot position from the localisation sensor (world frame).

    Parameters
    ----------
    x, y : float
        Position (m); 1 mm resolution, DBC range +-8000 m.
    quality : int
        Fix quality 0..15: 0 good, 15 :data:`POSITION_QUALITY_INVALID` (no fix).
    counter : int
        E2E alive counter (set on decode; ignored by encode, which uses its own).
    lost : int
        Frames lost just before this one, from the counter step (set on decode).
    """

    x: float
    y: float
    quality: int = 0
    counter: int = 0
    lost: int = 0


@dataclass(frozen=True)
class WheelCommandFrame:
    """Command to one drive unit.

    Parameters
    ----------
    unit : DriveUnit
    speed : float
        Wheel speed along the wheel heading (m/s, signed); 1 mm/s resolution, range +-5 m/s.
    angle : float
        Steering angle from the body x axis (rad, CCW positive); 1 mrad, range +-1.6 rad.
    enable, brake : bool
    counter, lost : int
        As in :class:`PositionFrame`.
    """

    unit: DriveUnit
    speed: float
    angle: float
    enable: bool = True
    brake: bool = False
    counter: int = 0
    lost: int = 0


@dataclass(frozen=True)
class DriveStatusFrame:
    """Status of one drive unit: measured speed (m/s, +-10) and angle (rad, +-1.7), flags."""

    unit: DriveUnit
    speed: float
    angle: float
    enabled: bool
    watchdog: bool
    limit: bool
    fault: bool


@dataclass(frozen=True)
class ControllerStatusFrame:
    """Controller status.

    Parameters
    ----------
    state : ControllerState
    error : float
        Tracking error norm (m), 0..16.383 m, 1 mm resolution.
    p3_hat, p4_hat : float
        Observer estimates of sin/cos(beta), eq. (14)-(15); range -2.048..2.047, 0.001 step.
    latency_ms : float
        Tick latency (ms), 0..40.95 ms, 0.01 ms step.
    overruns : int
        Ticks that missed their deadline, saturates at 4095.
    """

    state: ControllerState
    error: float
    p3_hat: float
    p4_hat: float
    latency_ms: float
    overruns: int


@dataclass(frozen=True)
class HeartbeatFrame:
    """Heartbeat of a node (:data:`NODE_CONTROLLER` or :data:`NODE_ROBOT`).

    ``state`` is 0..255 (saturated); ``alive`` is a rolling counter, encoded modulo 256.
    """

    node: int
    state: int
    alive: int


Frame = (
    PositionFrame | WheelCommandFrame | DriveStatusFrame | ControllerStatusFrame | HeartbeatFrame
)

_new = object.__new__


def _position_frame(x: float, y: float, quality: int, counter: int, lost: int) -> PositionFrame:
    """``PositionFrame(x, y, quality, counter, lost)`` for the decode hot path.

    A frozen dataclass's generated __init__ sets each field through object.__setattr__;
    filling the instance dict gives the same object (equal, hashable, same repr) at a
    third of the cost. PositionFrame has no __post_init__, so nothing is skipped.
    """
    f = _new(PositionFrame)
    d = f.__dict__
    d["x"] = x
    d["y"] = y
    d["quality"] = quality
    d["counter"] = counter
    d["lost"] = lost
    return f


@dataclass(frozen=True)
class Rejection:
    """A received frame the codec did not accept; ``reason`` is one of :data:`REJECTION_REASONS`."""

    reason: str
    arbitration_id: int
    detail: str


@dataclass(frozen=True)
class Encoded:
    """An encoded frame and the DBC names of the signals that were saturated/replaced."""

    message: can.Message
    saturated: tuple[str, ...]


@dataclass(frozen=True)
class MessageInfo:
    """Plain description of one DBC message (input of :mod:`hilbridge.busload`).

    Parameters
    ----------
    name : str
    frame_id : int
    dlc : int
        Payload length (bytes).
    cycle_time_ms : int
        ``GenMsgCycleTime`` (ms) at the 100 Hz default rate.
    tick_divider : int
        ``HilTickDivider``: sent every N controller/sensor ticks (period scales with the
        rate); 0 = fixed period ``cycle_time_ms``.
    extended : bool
        29-bit identifier.
    e2e_data_id : int or None
        AUTOSAR E2E profile 2 data ID, None if not protected.
    senders : tuple of str
    """

    name: str
    frame_id: int
    dlc: int
    cycle_time_ms: int
    tick_divider: int
    extended: bool
    e2e_data_id: int | None
    senders: tuple[str, ...]


# --------------------------------------------------------------------------- DBC lookup


def default_dbc_path() -> Path:
    """The DBC to load when none is given.

    Order: ``$HILBRIDGE_DBC``; the packaged ``hilbridge/data/hilbridge.dbc`` (wheels); the
    repository's ``dbc/hilbridge.dbc`` relative to this file (editable installs).
    """
    env = os.environ.get("HILBRIDGE_DBC")
    if env:
        return Path(env)
    try:
        packaged = importlib.resources.files("hilbridge").joinpath("data", "hilbridge.dbc")
        if packaged.is_file():
            return Path(str(packaged))
    except (ModuleNotFoundError, OSError):  # pragma: no cover - unusual installs
        pass
    return Path(__file__).resolve().parents[2] / "dbc" / "hilbridge.dbc"


class _Sig:
    """Range and step of one signal, precomputed for the hot path."""

    __slots__ = ("name", "lo", "hi", "tol", "is_int", "raw_covered")

    def __init__(self, signal: Any) -> None:
        self.name: str = signal.name
        scale = float(signal.conversion.scale)
        offset = float(signal.conversion.offset)
        # the physical range the raw bits can carry
        raw_lo = -(2 ** (signal.length - 1)) if signal.is_signed else 0
        raw_hi = 2 ** (signal.length - 1) - 1 if signal.is_signed else 2**signal.length - 1
        lo, hi = sorted((raw_lo * scale + offset, raw_hi * scale + offset))
        # a signal without a DBC range gets that range
        self.lo: float = float(signal.minimum) if signal.minimum is not None else lo
        self.hi: float = float(signal.maximum) if signal.maximum is not None else hi
        # a decoded value may differ from the range limit by rounding of the raw value
        self.tol: float = 0.5 * abs(scale)
        self.is_int: bool = scale == 1 and offset == 0
        # every raw value decodes within the DBC range: no range check on decode
        self.raw_covered: bool = self.lo - self.tol <= lo and hi <= self.hi + self.tol


class _Msg:
    """One DBC message with what the codec needs per frame."""

    __slots__ = (
        "db_msg",
        "frame_id",
        "length",
        "data_id",
        "sigs",
        "kind",
        "key",
        "crc",
        "checks",
        "pack",
        "unpack",
        "scratch",
        "s_lo",
        "s_hi",
        "a_lo",
        "a_hi",
    )

    def __init__(self, db_msg: Any, kind: str, key: int) -> None:
        self.db_msg = db_msg
        self.frame_id: int = db_msg.frame_id
        self.length: int = db_msg.length
        attrs = db_msg.dbc.attributes if db_msg.dbc is not None else {}
        protected = "HilE2EProfile" in attrs and attrs["HilE2EProfile"].value in (1, "P02")
        self.data_id: int | None = int(attrs["HilE2EDataID"].value) if protected else None
        self.sigs: dict[str, _Sig] = {s.name: _Sig(s) for s in db_msg.signals}
        self.kind = kind
        self.key = key
        # E2E CRC function of the payload (set by the codec for protected messages)
        self.crc: Callable[[bytes], int] | None = None
        # hot path: only the signals whose DBC range is narrower than their raw bits can be
        # out of range on decode; the bound cantools methods; one reusable signal dict
        # (cantools reads it and keeps no reference)
        self.checks: tuple[tuple[str, float, float], ...] = tuple(
            (name, sig.lo - sig.tol, sig.hi + sig.tol)
            for name, sig in self.sigs.items()
            if not sig.raw_covered
        )
        self.pack: Callable[..., bytes] = db_msg.encode
        self.unpack: Callable[..., Any] = db_msg.decode
        self.scratch: dict[str, float | int] = {}
        # Speed / Angle range of a wheel command or drive status (NaN: no such signals)
        speed = self.sigs.get("Speed")
        angle = self.sigs.get("Angle")
        self.s_lo, self.s_hi = (speed.lo, speed.hi) if speed else (math.nan, math.nan)
        self.a_lo, self.a_hi = (angle.lo, angle.hi) if angle else (math.nan, math.nan)


def _cantools_crc(data_id: int) -> Callable[[bytes], int]:
    """Profile 2 CRC of a payload through cantools (``crccheck``, pure Python)."""

    def crc(payload: bytes) -> int:
        value = compute_profile2_crc(payload, data_id)
        assert value is not None  # protected payloads have >= 2 bytes
        return value

    return crc


def _fast_crc(data_id: int) -> Callable[[bytes], int] | None:
    """The same CRC with ``fastcrc`` if installed and it agrees with cantools, else None."""
    if _fast_crc8 is None:
        return None
    fast = _fast_crc8
    suffix = bytes((data_id,))

    def crc(payload: bytes) -> int:
        # profile 2: CRC over bytes 1..n-1, then the data ID byte
        return int(fast(payload[1:] + suffix))

    reference = _cantools_crc(data_id)
    probes = [bytes(8), b"\xff" * 8, bytes(range(8)), b"\x00\x12\x34\x56\x78\x9a", b"\x00\x0f"]
    probes += [bytes((k * 37 + j * 11) & 0xFF for j in range(8)) for k in range(16)]
    if all(crc(p) == reference(p) for p in probes):
        return crc
    return None  # pragma: no cover - a fastcrc that disagrees is not used


def _finite(value: Any) -> bool:
    """True for a finite real number; False for NaN, inf, non-numbers and ints beyond float."""
    try:
        return math.isfinite(value)
    except (TypeError, OverflowError):
        return False


# --------------------------------------------------------------------------- codec


class Codec:
    """Encode and decode hilbridge frames (one instance per node: it owns the E2E counters).

    Parameters
    ----------
    dbc_path : str or os.PathLike, optional
        DBC file; default :func:`default_dbc_path`. Loaded once, in cantools' strict mode.
    max_delta_counter : int
        Largest accepted E2E counter step (see :data:`DEFAULT_MAX_DELTA_COUNTER`).

    Attributes
    ----------
    rejections : collections.Counter[str]
        Rejected received frames, by reason.
    skipped : int
        Accepted protected frames that followed lost ones (counter step > 1).
    lost_frames : int
        Total frames lost, summed over the counter steps of accepted frames.
    POSITION_ID, CONTROLLER_STATUS_ID : int
    COMMAND_IDS, DRIVE_STATUS_IDS : dict[DriveUnit, int]
    HEARTBEAT_IDS : dict[int, int]
        Node number -> heartbeat ID.
    compiled : bool
        True when cantools packs with the compiled ``bitstruct.c`` (fast path).
    crc_backend : str
        ``"fastcrc"`` (compiled, checked against cantools at start-up) or ``"cantools"``.
    """

    def __init__(
        self,
        dbc_path: str | os.PathLike[str] | None = None,
        *,
        max_delta_counter: int = DEFAULT_MAX_DELTA_COUNTER,
    ) -> None:
        if not 1 <= max_delta_counter < COUNTER_MODULO:
            raise ValueError(f"max_delta_counter: must be in 1..15, got {max_delta_counter}")
        path = Path(dbc_path) if dbc_path is not None else default_dbc_path()
        try:
            db = cantools.database.load_file(str(path), strict=True)
        except FileNotFoundError as exc:
            raise CodecError(f"DBC not found: {path}") from exc
        except Exception as exc:
            raise CodecError(f"cannot load DBC {path}: {exc}") from exc
        if not isinstance(db, cantools.database.can.Database):
            raise CodecError(f"{path} is not a CAN database")
        self.db: cantools.database.can.Database = db
        self.dbc_path = path
        self.max_delta_counter = max_delta_counter

        by_name = {m.name: m for m in self.db.messages}

        def need(name: str) -> Any:
            try:
                return by_name[name]
            except KeyError:
                raise CodecError(f"DBC {path} has no message {name!r}") from None

        try:
            self._build(need)
        except CodecError:
            raise
        except Exception as exc:  # e.g. a protected message without HilE2EDataID
            raise CodecError(f"DBC {path} does not fit the hilbridge contract: {exc!r}") from exc

        self.rejections: collections.Counter[str] = collections.Counter()
        self.skipped = 0
        self.lost_frames = 0
        self._tx_counter: dict[int, int] = {}
        self._rx_counter: dict[int, int] = {}
        self._rx_pending: dict[int, int] = {}  # counter of the last "counter_stale" frame
        self._last_angle: dict[int, float] = {int(u): 0.0 for u in DriveUnit}

        self.compiled = self._check_compiled()
        if not self.compiled:
            warnings.warn(
                "cantools is not using the compiled bitstruct.c: encode/decode are several "
                "times slower (reinstall bitstruct with its C extension)",
                RuntimeWarning,
                stacklevel=2,
            )

    def _build(self, need: Callable[[str], Any]) -> None:
        """Index the DBC messages the contract needs; set the ID attributes and CRC functions."""
        self._by_id: dict[int, _Msg] = {}
        self._cmd: dict[DriveUnit, _Msg] = {}
        self._status: dict[DriveUnit, _Msg] = {}
        for unit in DriveUnit:
            self._cmd[unit] = _Msg(need(f"WheelCmd_{unit.name}"), "cmd", int(unit))
            self._status[unit] = _Msg(need(f"DriveStatus_{unit.name}"), "status", int(unit))
        self._pos = _Msg(need("Position"), "pos", 0)
        self._ctl = _Msg(need("ControllerStatus"), "ctl", 0)
        self._hb: dict[int, _Msg] = {
            NODE_CONTROLLER: _Msg(need("Heartbeat_Controller"), "hb", NODE_CONTROLLER),
            NODE_ROBOT: _Msg(need("Heartbeat_Robot"), "hb", NODE_ROBOT),
        }
        for m in (*self._cmd.values(), *self._status.values(), self._pos, self._ctl):
            self._by_id[m.frame_id] = m
        for m in self._hb.values():
            self._by_id[m.frame_id] = m
        self._cmd_by_key: dict[int, _Msg] = {int(u): m for u, m in self._cmd.items()}
        self.crc_backend = "fastcrc"
        for m in (*self._cmd.values(), self._pos):
            if m.data_id is None:
                raise CodecError(f"DBC {self.dbc_path}: {m.db_msg.name} must be E2E protected")
            if m.length < 2:
                raise CodecError(f"DBC {self.dbc_path}: {m.db_msg.name}: E2E needs DLC >= 2")
        for m in self._by_id.values():
            if m.data_id is not None:
                m.crc = _fast_crc(m.data_id)
                if m.crc is None:
                    self.crc_backend = "cantools"
        if self.crc_backend == "cantools":
            for m in self._by_id.values():
                if m.data_id is not None:
                    m.crc = _cantools_crc(m.data_id)

        self.POSITION_ID: int = self._pos.frame_id
        self.COMMAND_IDS: dict[DriveUnit, int] = {u: m.frame_id for u, m in self._cmd.items()}
        self.DRIVE_STATUS_IDS: dict[DriveUnit, int] = {
            u: m.frame_id for u, m in self._status.items()
        }
        self.CONTROLLER_STATUS_ID: int = self._ctl.frame_id
        self.HEARTBEAT_IDS: dict[int, int] = {n: m.frame_id for n, m in self._hb.items()}

    # ------------------------------------------------------------------ introspection

    def _check_compiled(self) -> bool:
        """True if every message's compiled format comes from ``bitstruct.c``."""
        try:
            for m in self.db.messages:
                codecs: Any = m._codecs
                formats = codecs["formats"]
                for fmt in (formats.big_endian, formats.little_endian):
                    if not type(fmt).__module__.startswith("bitstruct.c"):
                        return False
        except (AttributeError, KeyError, TypeError):
            return False
        return True

    def message_info(self) -> tuple[MessageInfo, ...]:
        """Plain descriptions of every DBC message, sorted by ID (for the bus-load budget)."""
        rows = []
        for m in sorted(self.db.messages, key=lambda m: m.frame_id):
            attrs = m.dbc.attributes if m.dbc is not None else {}
            divider = int(attrs["HilTickDivider"].value) if "HilTickDivider" in attrs else 0
            known = self._by_id.get(m.frame_id)
            rows.append(
                MessageInfo(
                    name=m.name,
                    frame_id=m.frame_id,
                    dlc=m.length,
                    cycle_time_ms=int(m.cycle_time or 0),
                    tick_divider=divider,
                    extended=bool(m.is_extended_frame),
                    e2e_data_id=known.data_id if known is not None else None,
                    senders=tuple(m.senders),
                )
            )
        return tuple(rows)

    def receive_ids(self, node: str) -> tuple[int, ...]:
        """IDs of the DBC messages a hilbridge node receives, sorted.

        A message is received by a node when one of its signals lists one of the node's DBC
        nodes (:data:`DBC_NODES`) as a receiver: the controller gets the position, the drive
        statuses and the robot heartbeat; the virtual robot (sensor, drive units and
        supervisor) the wheel commands, the controller status and heartbeat.

        Raises
        ------
        ValueError
            ``node`` is not ``"controller"`` or ``"robot"``.
        """
        try:
            names = set(DBC_NODES[node])
        except KeyError:
            raise ValueError(f"node: must be one of {sorted(DBC_NODES)}, got {node!r}") from None
        ids = {
            m.frame_id
            for m in self.db.messages
            if not m.is_extended_frame
            and any(names.intersection(sig.receivers) for sig in m.signals)
        }
        return tuple(sorted(ids))

    #: Kernel filters work on ID blocks of this mask (0x100: commands, position, drive and
    #: controller statuses; 0x600: heartbeats; see the ID plan in docs/drives.md).
    ID_BLOCK_MASK = 0x700

    def can_filters(self, node: str) -> list[dict[str, Any]]:
        """python-can ``can_filters`` passing the ID blocks of :meth:`receive_ids` (``node``).

        Set on a SocketCAN bus (``bus.set_filters(...)``), the kernel drops every frame
        outside the blocks the node consumes from, so a babbler flooding the high-priority
        IDs below 0x100 costs the node nothing. Whole blocks rather than exact IDs pass, so
        that a stray or unknown ID inside the project's ID space still reaches the codec and
        is rejected and counted (``unknown_id``) instead of vanishing unseen. Error frames
        are not affected by these filters.
        """
        blocks = sorted({fid & self.ID_BLOCK_MASK for fid in self.receive_ids(node)})
        return [
            {"can_id": block, "can_mask": self.ID_BLOCK_MASK, "extended": False} for block in blocks
        ]

    def message_name(self, arbitration_id: int) -> str | None:
        """DBC name of a known standard ID, else None."""
        m = self._by_id.get(arbitration_id)
        return m.db_msg.name if m is not None else None

    def reset_counters(self) -> None:
        """Forget the E2E TX/RX counter history (e.g. after a node restart)."""
        self._tx_counter.clear()
        self._rx_counter.clear()
        self._rx_pending.clear()

    # ------------------------------------------------------------------ encode

    @staticmethod
    def _clamp(sig: _Sig, value: float, saturated: list[str]) -> float:
        if value < sig.lo:
            saturated.append(sig.name)
            return sig.lo
        if value > sig.hi:
            saturated.append(sig.name)
            return sig.hi
        return value

    def _real(self, sig: _Sig, value: Any, saturated: list[str], safe: float = 0.0) -> float:
        """Finite value clamped to the signal range; non-finite -> ``safe`` (reported)."""
        try:
            if sig.lo <= value <= sig.hi:  # the usual case: nothing to saturate
                return float(value)
        except TypeError:
            pass
        if not _finite(value):
            saturated.append(sig.name)
            return min(max(safe, sig.lo), sig.hi)
        return self._clamp(sig, float(value), saturated)

    def _int(self, sig: _Sig, value: Any, saturated: list[str]) -> int:
        try:
            if sig.lo <= value <= sig.hi:  # the usual case: nothing to saturate
                return int(round(float(value)))
        except TypeError:
            pass
        if not _finite(value):
            saturated.append(sig.name)
            return int(min(max(0, sig.lo), sig.hi))
        return int(round(self._clamp(sig, float(value), saturated)))

    def _next_counter(self, frame_id: int, counter: int | None) -> int:
        """The E2E counter of the next frame: this codec's own (advanced), or ``counter``."""
        if counter is None:
            c = self._tx_counter.get(frame_id, 0)
            self._tx_counter[frame_id] = (c + 1) % COUNTER_MODULO
            return c
        if isinstance(counter, bool) or not isinstance(counter, int):
            raise TypeError(f"counter: must be an int, got {type(counter).__name__}")
        if not 0 <= counter < COUNTER_MODULO:
            raise ValueError(f"counter: must be in 0..{COUNTER_MODULO - 1}, got {counter}")
        return counter

    def _pack(self, m: _Msg, data: dict[str, float | int], counter: int | None = None) -> bytes:
        if m.data_id is None:
            if counter is not None:
                raise ValueError(f"counter: {m.db_msg.name} has no E2E counter")
            return bytes(m.pack(data, strict=False))
        data["Counter"] = self._next_counter(m.frame_id, counter)
        data["CRC"] = 0
        raw = m.pack(data, strict=False)
        assert m.crc is not None
        # profile 2: the CRC covers bytes 1.. and the data ID, not byte 0 (encoded as 0)
        payload = bytearray(raw)
        payload[0] = m.crc(raw)
        return bytes(payload)

    def encode_wheel(
        self,
        unit: int,
        speed: float,
        angle: float,
        enable: bool = True,
        brake: bool = False,
        *,
        counter: int | None = None,
    ) -> tuple[can.Message, tuple[str, ...]]:
        """Fast path of ``encode(WheelCommandFrame(unit, speed, angle, enable, brake))``.

        The same bytes and the same saturation rules as :meth:`encode`, without building a
        frame or an :class:`Encoded` (the controller sends four of these per tick).

        Parameters
        ----------
        unit : DriveUnit or int
            Drive unit 0..3 (FL FR RL RR).
        speed : float
            Wheel speed (m/s); saturated to +-5 m/s, non-finite -> 0 with brake.
        angle : float
            Steering angle (rad); saturated to +-1.6 rad, non-finite -> last encoded angle.
        enable, brake : bool
        counter : int, optional
            E2E counter 0..15 to send instead of this codec's own (which then does not
            advance): re-encoding a frame as its sender would have sent it.

        Returns
        -------
        tuple
            ``(message, saturated)``: the CAN message and the DBC names of the signals that
            were saturated or replaced.

        Raises
        ------
        ValueError
            Unknown drive unit, or ``counter`` out of range.
        """
        try:
            m = self._cmd_by_key[unit]
        except (KeyError, TypeError):
            raise ValueError(f"unit: unknown drive unit {unit!r}") from None
        sat: tuple[str, ...] = ()
        try:
            in_range = m.s_lo <= speed <= m.s_hi and m.a_lo <= angle <= m.a_hi
        except TypeError:
            in_range = False
        if not in_range:  # (NaN compares False: non-finite values go this way too)
            speed, angle, brake, sat = self._wheel_limits(m, speed, angle, brake)
        self._last_angle[m.key] = angle
        data = m.scratch
        data["Enable"] = 1 if enable else 0
        data["Brake"] = 1 if brake else 0
        data["Speed"] = speed
        data["Angle"] = angle
        fid = m.frame_id
        if counter is None:  # _next_counter, inlined
            c = self._tx_counter.get(fid, 0)
            self._tx_counter[fid] = (c + 1) % COUNTER_MODULO
            data["Counter"] = c
        else:
            data["Counter"] = self._next_counter(fid, counter)
        data["CRC"] = 0
        raw = m.pack(data, strict=False)
        crc = m.crc
        assert crc is not None  # wheel commands are E2E protected (checked at load)
        payload = bytearray(raw)
        payload[0] = crc(raw)
        msg = can.Message(arbitration_id=fid, data=payload, dlc=m.length, is_extended_id=False)
        return msg, sat

    def encode_controller_status(
        self,
        state: int,
        error: float,
        p3_hat: float,
        p4_hat: float,
        latency_ms: float,
        overruns: int,
    ) -> tuple[can.Message, tuple[str, ...]]:
        """Fast path of ``encode(ControllerStatusFrame(...))`` (same bytes, same saturation).

        Returns
        -------
        tuple
            ``(message, saturated)`` as :meth:`encode_wheel`.
        """
        m = self._ctl
        s = m.sigs
        sat: list[str] = []
        data = m.scratch
        data["State"] = self._int(s["State"], state, sat)
        data["Overruns"] = self._int(s["Overruns"], overruns, sat)
        data["Latency"] = self._real(s["Latency"], latency_ms, sat)
        data["Error"] = self._real(s["Error"], error, sat)
        data["P3Hat"] = self._real(s["P3Hat"], p3_hat, sat)
        data["P4Hat"] = self._real(s["P4Hat"], p4_hat, sat)
        payload = self._pack(m, data)
        msg = can.Message(
            arbitration_id=m.frame_id, data=payload, dlc=m.length, is_extended_id=False
        )
        return msg, tuple(sat) if sat else ()

    def _wheel_limits(
        self, m: _Msg, speed: Any, angle: Any, brake: bool
    ) -> tuple[float, float, bool, tuple[str, ...]]:
        """Saturate a wheel command; a broken one stops the wheel, steering held."""
        s = m.sigs
        sat: list[str] = []
        if _finite(speed) and _finite(angle):
            speed = self._clamp(s["Speed"], float(speed), sat)
            angle = self._clamp(s["Angle"], float(angle), sat)
        else:
            if not _finite(speed):
                sat.append("Speed")
            if _finite(angle):
                angle = self._clamp(s["Angle"], float(angle), sat)
            else:
                sat.append("Angle")
                angle = self._last_angle[m.key]
            speed, brake = 0.0, True
        return speed, angle, brake, tuple(sat)

    def encode(self, frame: Frame, *, counter: int | None = None) -> Encoded:
        """Encode ``frame`` as a CAN message.

        Values outside the DBC range are saturated; non-finite values are replaced by a safe
        value (wheel command: speed 0, brake on, steering held at the last encoded angle;
        position: x = y = 0 with quality 15 = invalid; status values: 0). The DBC names of the
        signals concerned are listed in :attr:`Encoded.saturated`. Protected frames get the
        next E2E counter of this codec and their profile 2 CRC.

        Parameters
        ----------
        frame : Frame
        counter : int, optional
            For a protected frame (position, wheel command): the E2E counter 0..15 to send
            instead of this codec's own, which then does not advance (re-encoding a frame as
            its sender would have sent it, e.g. fault injection). ``frame.counter`` is
            always ignored.

        Raises
        ------
        TypeError, ValueError
            Only for programming errors: an object that is not a frame, an unknown drive unit
            or heartbeat node, a counter out of range or given for an unprotected frame.
        """
        sat: list[str] = []
        if isinstance(frame, WheelCommandFrame):
            msg, sat_t = self.encode_wheel(
                DriveUnit(frame.unit),
                frame.speed,
                frame.angle,
                bool(frame.enable),
                bool(frame.brake),
                counter=counter,
            )
            return Encoded(msg, sat_t)
        data: dict[str, float | int]
        if isinstance(frame, PositionFrame):
            m = self._pos
            s = m.sigs
            if _finite(frame.x) and _finite(frame.y):
                data = {
                    "X": self._clamp(s["X"], float(frame.x), sat),
                    "Y": self._clamp(s["Y"], float(frame.y), sat),
                    "Quality": self._int(s["Quality"], frame.quality, sat),
                }
            else:
                sat.extend(n for n, v in (("X", frame.x), ("Y", frame.y)) if not _finite(v))
                data = {"X": 0.0, "Y": 0.0, "Quality": POSITION_QUALITY_INVALID}
        elif isinstance(frame, DriveStatusFrame):
            m = self._status[DriveUnit(frame.unit)]
            s = m.sigs
            data = {
                "Speed": self._real(s["Speed"], frame.speed, sat),
                "Angle": self._real(s["Angle"], frame.angle, sat),
                "Enabled": int(bool(frame.enabled)),
                "Watchdog": int(bool(frame.watchdog)),
                "Limit": int(bool(frame.limit)),
                "Fault": int(bool(frame.fault)),
            }
        elif isinstance(frame, ControllerStatusFrame):
            if counter is not None:
                raise ValueError(f"counter: {self._ctl.db_msg.name} has no E2E counter")
            msg, sat_t = self.encode_controller_status(
                frame.state,
                frame.error,
                frame.p3_hat,
                frame.p4_hat,
                frame.latency_ms,
                frame.overruns,
            )
            return Encoded(msg, sat_t)
        elif isinstance(frame, HeartbeatFrame):
            try:
                m = self._hb[int(frame.node)]
            except KeyError:
                raise ValueError(
                    f"node: unknown heartbeat node {frame.node!r}, "
                    f"expected one of {sorted(self._hb)}"
                ) from None
            s = m.sigs
            alive = int(frame.alive) % 256 if _finite(frame.alive) else 0
            data = {"State": self._int(s["State"], frame.state, sat), "Alive": alive}
        else:
            raise TypeError(f"not a hilbridge frame: {type(frame).__name__}")

        payload = self._pack(m, data, counter)
        msg = can.Message(
            arbitration_id=m.frame_id,
            data=payload,
            dlc=m.length,
            is_extended_id=False,
        )
        return Encoded(msg, tuple(sat))

    # ------------------------------------------------------------------ decode

    def _reject(self, reason: str, arbitration_id: int, detail: str) -> Rejection:
        self.rejections[reason] += 1
        return Rejection(reason=reason, arbitration_id=arbitration_id, detail=detail)

    def decode(self, msg: can.Message) -> Frame | Rejection:
        """Decode a received message; never raises.

        Checks, in order: error/remote/FD/extended frames, known ID, DLC, then for protected
        frames the E2E CRC and counter step, then every value against its DBC range.
        A counter step of 1 < n <= ``max_delta_counter`` is accepted with ``lost = n - 1``
        (and counted in :attr:`skipped`); step 0 is "counter_repeated"; a larger step is
        "counter_stale" and leaves the receiver where it was, unless the frame continues the
        sequence of the previous stale frame (sender restart or long outage): then the receiver
        resynchronises and accepts it with ``lost = 0`` (the true loss is unknown).
        """
        try:
            return self._decode(msg)
        except Exception as exc:  # decode must never raise into a control loop
            try:
                arbitration_id = int(getattr(msg, "arbitration_id", -1))
            except Exception:
                arbitration_id = -1
            return self._reject("malformed", arbitration_id, f"{type(exc).__name__}: {exc}")

    def _decode(self, msg: can.Message) -> Frame | Rejection:
        fid = msg.arbitration_id
        if msg.is_error_frame:
            return self._reject("error_frame", fid, "CAN error frame")
        if msg.is_remote_frame:
            return self._reject("remote", fid, "remote frame")
        if msg.is_fd:
            return self._reject("malformed", fid, "CAN FD frame on a classic CAN contract")
        if msg.is_extended_id:
            return self._reject("unknown_id", fid, f"extended ID 0x{fid:08X}")
        m = self._by_id.get(fid)
        if m is None:
            return self._reject("unknown_id", fid, f"ID 0x{fid:03X} not in the DBC")
        data = bytes(msg.data) if msg.data is not None else b""
        if len(data) != m.length or msg.dlc != m.length:
            return self._reject(
                "dlc", fid, f"{m.db_msg.name}: DLC {msg.dlc}/{len(data)} bytes, want {m.length}"
            )

        lost = 0
        counter = 0
        if m.crc is not None:
            crc = m.crc(data)
            if crc != data[0]:
                return self._reject(
                    "crc", fid, f"{m.db_msg.name}: CRC 0x{data[0]:02X}, computed 0x{crc:02X}"
                )
            counter = data[1] & 0x0F
            last = self._rx_counter.get(fid)
            if last is not None:
                delta = (counter - last) % COUNTER_MODULO
                if delta == 0:
                    return self._reject(
                        "counter_repeated", fid, f"{m.db_msg.name}: counter {counter} repeated"
                    )
                if delta <= self.max_delta_counter:
                    lost = delta - 1
                elif (pending := self._rx_pending.get(fid)) is None or (
                    counter - pending
                ) % COUNTER_MODULO != 1:
                    # a lone old (delayed, replayed) frame must not move the receiver: keep
                    # the last counter, and resynchronise only on two consecutive new ones
                    self._rx_pending[fid] = counter
                    return self._reject(
                        "counter_stale",
                        fid,
                        f"{m.db_msg.name}: counter {last} -> {counter} "
                        f"(step {delta} > {self.max_delta_counter})",
                    )
                # else: the sender restarted or a long outage: resynchronised, lost unknown (0)

        values = m.unpack(data, decode_choices=False, scaling=True)
        # (the signals whose raw bits cannot leave the DBC range are not checked)
        for name, lo, hi in m.checks:
            v = values[name]
            if not (lo <= v <= hi):
                sig = m.sigs[name]
                return self._reject(
                    "out_of_range",
                    fid,
                    f"{m.db_msg.name}.{name} = {v} outside [{sig.lo}, {sig.hi}]",
                )

        frame: Frame
        kind = m.kind
        # positional arguments: a frozen dataclass is built faster so (hot path)
        if kind == "pos":
            frame = _position_frame(
                float(values["X"]), float(values["Y"]), int(values["Quality"]), counter, lost
            )
        elif kind == "cmd":
            frame = WheelCommandFrame(
                DriveUnit(m.key),
                float(values["Speed"]),
                float(values["Angle"]),
                bool(values["Enable"]),
                bool(values["Brake"]),
                counter,
                lost,
            )
        elif kind == "status":
            frame = DriveStatusFrame(
                unit=DriveUnit(m.key),
                speed=float(values["Speed"]),
                angle=float(values["Angle"]),
                enabled=bool(values["Enabled"]),
                watchdog=bool(values["Watchdog"]),
                limit=bool(values["Limit"]),
                fault=bool(values["Fault"]),
            )
        elif kind == "ctl":
            frame = ControllerStatusFrame(
                state=ControllerState(int(values["State"])),
                error=float(values["Error"]),
                p3_hat=float(values["P3Hat"]),
                p4_hat=float(values["P4Hat"]),
                latency_ms=float(values["Latency"]),
                overruns=int(values["Overruns"]),
            )
        else:
            frame = HeartbeatFrame(
                node=m.key, state=int(values["State"]), alive=int(values["Alive"])
            )

        if m.data_id is not None:
            # only an accepted frame advances the receiver: a rejected one then shows up as
            # lost in the next step, which keeps the controller's time base right
            self._rx_counter[fid] = counter
            self._rx_pending.pop(fid, None)
            if lost:
                self.skipped += 1
                self.lost_frames += lost
        return frame
