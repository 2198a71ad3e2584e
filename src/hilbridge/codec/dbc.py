"""A DBC's messages as dicts of signal values: the machinery every codec of hilbridge shares.

:class:`DbcCodec` loads one DBC (cantools, strict mode) and encodes and decodes its messages
as ``{signal: value}`` in physical units: encoding saturates every value to its DBC range
(and reports the signals it saturated) and applies AUTOSAR E2E profile 2 (:mod:`.e2e`) to
protected messages; decoding never raises and turns anything it cannot accept into a
:class:`~hilbridge.codec.frames.Rejection`, counted by reason. :class:`hilbridge.codec.Codec`
is this machinery plus the typed frames of ``dbc/hilbridge.dbc``; a codec for another DBC
(a drive's) is built the same way, e.g. ``DbcCodec(path, id_offset=node_id << 5)``.
"""

from __future__ import annotations

import collections
import importlib.resources
import math
import os
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import can
import cantools

from hilbridge.codec.e2e import (
    DEFAULT_MAX_DELTA_COUNTER,
    CounterReceiver,
    CounterSender,
    profile2_crcs,
    protect,
)
from hilbridge.codec.frames import Encoded, MessageInfo, Rejection
from hilbridge.errors import HilbridgeError

__all__ = [
    "CodecError",
    "DbcCodec",
    "MessageSpec",
    "SignalSpec",
    "default_dbc_path",
    "load_dbc",
]


class CodecError(HilbridgeError):
    """The DBC cannot be found or does not define the frames the codec needs."""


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
    return Path(__file__).resolve().parents[3] / "dbc" / "hilbridge.dbc"


def load_dbc(
    path: str | os.PathLike[str], text: str | None = None
) -> cantools.database.can.Database:
    """Load a DBC in cantools' strict mode: the file ``path``, or ``text`` (``path`` names it).

    Raises
    ------
    CodecError
        The file is missing, not a DBC, or breaks cantools' strict checks.
    """
    try:
        if text is not None:
            db = cantools.database.load_string(text, database_format="dbc", strict=True)
        else:
            db = cantools.database.load_file(str(path), strict=True)
    except FileNotFoundError as exc:
        raise CodecError(f"DBC not found: {path}") from exc
    except Exception as exc:
        raise CodecError(f"cannot load DBC {path}: {exc}") from exc
    if not isinstance(db, cantools.database.can.Database):
        raise CodecError(f"{path} is not a CAN database")
    return db


def finite(value: Any) -> bool:
    """True for a finite real number; False for NaN, inf, non-numbers and ints beyond float."""
    try:
        return math.isfinite(value)
    except (TypeError, OverflowError):
        return False


class SignalSpec:
    """Range and step of one signal, and how a value is brought into that range."""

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
        self.is_int: bool = scale == 1 and offset == 0 and not signal.is_float
        # every raw value decodes within the DBC range: no range check on decode
        self.raw_covered: bool = self.lo - self.tol <= lo and hi <= self.hi + self.tol

    def clamp(self, value: float, saturated: list[str]) -> float:
        """``value`` limited to the DBC range; the signal's name appended when it was not."""
        if value < self.lo:
            saturated.append(self.name)
            return self.lo
        if value > self.hi:
            saturated.append(self.name)
            return self.hi
        return value

    def saturate(self, value: Any, saturated: list[str], safe: float = 0.0) -> float | int:
        """The value to send: in range (an int for integer signals); non-finite -> ``safe``.

        Every replaced or limited value appends the signal's name to ``saturated``.
        """
        try:
            if self.lo <= value <= self.hi:  # the usual case: nothing to saturate
                return int(round(value)) if self.is_int else float(value)
        except TypeError:
            pass
        if not finite(value):
            saturated.append(self.name)
            v = min(max(safe, self.lo), self.hi)
            return int(v) if self.is_int else v
        v = self.clamp(float(value), saturated)
        return int(round(v)) if self.is_int else v


class MessageSpec:
    """One DBC message and what a codec needs to encode and decode it per frame.

    Attributes
    ----------
    name : str
    frame_id : int
        The ID on the bus (the DBC's plus the codec's ``id_offset``).
    length : int
    data_id : int or None
        AUTOSAR E2E profile 2 data ID; None for an unprotected message.
    signals : dict of str to SignalSpec
    kind : object
        What the codec that owns the message maps it to (e.g. a frame type), or None.
    key : int
        The codec's own index of the message within its kind (a drive unit, a node).
    """

    __slots__ = (
        "db_msg",
        "name",
        "frame_id",
        "length",
        "data_id",
        "signals",
        "crc",
        "checks",
        "pack",
        "unpack",
        "kind",
        "key",
    )

    def __init__(self, db_msg: Any, id_offset: int = 0) -> None:
        self.db_msg = db_msg
        self.name: str = db_msg.name
        self.frame_id: int = db_msg.frame_id + id_offset
        self.length: int = db_msg.length
        attrs = db_msg.dbc.attributes if db_msg.dbc is not None else {}
        protected = "HilE2EProfile" in attrs and attrs["HilE2EProfile"].value in (1, "P02")
        self.data_id: int | None = int(attrs["HilE2EDataID"].value) if protected else None
        self.signals: dict[str, SignalSpec] = {s.name: SignalSpec(s) for s in db_msg.signals}
        # E2E CRC function of the payload (set by the codec for protected messages)
        self.crc: Callable[[bytes], int] | None = None
        # only the signals whose DBC range is narrower than their raw bits can be out of
        # range on decode
        self.checks: tuple[tuple[str, float, float], ...] = tuple(
            (name, sig.lo - sig.tol, sig.hi + sig.tol)
            for name, sig in self.signals.items()
            if not sig.raw_covered
        )
        self.pack: Callable[..., bytes] = db_msg.encode
        self.unpack: Callable[..., Any] = db_msg.decode
        self.kind: Any = None
        self.key = 0


class DbcCodec:
    """Encode and decode the messages of one DBC as signal values (one instance per node).

    It owns the E2E counters of the node: TX counters per protected message sent, RX state
    per protected message received.

    Parameters
    ----------
    dbc_path : str or os.PathLike
        DBC file, loaded once in cantools' strict mode.
    text : str, optional
        DBC text to load instead of the file (``dbc_path`` then names it in messages).
    id_offset : int
        Added to every DBC frame ID (e.g. ``node_id << 5`` for a DBC written for node 0).
    max_delta_counter : int
        Largest accepted E2E counter step (:data:`~hilbridge.codec.e2e.DEFAULT_MAX_DELTA_COUNTER`).

    Attributes
    ----------
    db : cantools.database.can.Database
    dbc_path : Path
    specs : dict of int to MessageSpec
        Every message of the DBC, by its ID on the bus.
    rejections : collections.Counter[str]
        Rejected received frames, by reason.
    skipped : int
        Accepted protected frames that followed lost ones (counter step > 1).
    lost_frames : int
        Total frames lost, summed over the counter steps of accepted frames.
    compiled : bool
        True when cantools packs with the compiled ``bitstruct.c``.
    crc_backend : str
        ``"fastcrc"`` (compiled, checked against cantools) or ``"cantools"``; ``"none"`` when
        the DBC protects no message.

    Raises
    ------
    CodecError
        The DBC cannot be loaded, or a protected message has no room for CRC and counter.
    """

    def __init__(
        self,
        dbc_path: str | os.PathLike[str],
        *,
        text: str | None = None,
        id_offset: int = 0,
        max_delta_counter: int = DEFAULT_MAX_DELTA_COUNTER,
    ) -> None:
        self._rx = CounterReceiver(max_delta_counter)
        self._tx = CounterSender()
        self.dbc_path = Path(dbc_path)
        self.db = load_dbc(self.dbc_path, text)
        self.max_delta_counter = max_delta_counter
        self.id_offset = id_offset
        try:
            self.specs: dict[int, MessageSpec] = {
                spec.frame_id: spec
                for spec in (MessageSpec(m, id_offset) for m in self.db.messages)
                if not spec.db_msg.is_extended_frame
            }
        except Exception as exc:  # e.g. a protected message without HilE2EDataID
            raise CodecError(f"DBC {self.dbc_path} does not fit the codec: {exc!r}") from exc
        protected = [spec for spec in self.specs.values() if spec.data_id is not None]
        for spec in protected:
            if spec.length < 2:
                raise CodecError(f"DBC {self.dbc_path}: {spec.name}: E2E needs DLC >= 2")
        data_ids = {spec.frame_id: spec.data_id for spec in protected if spec.data_id is not None}
        crcs, backend = profile2_crcs(data_ids.values())
        for spec in protected:
            spec.crc = crcs[data_ids[spec.frame_id]]
        self.crc_backend = backend if protected else "none"
        self.rejections: collections.Counter[str] = collections.Counter()
        self.skipped = 0
        self.lost_frames = 0
        self.compiled = self._check_compiled()

    # ------------------------------------------------------------------ introspection

    def spec(self, name: str) -> MessageSpec:
        """The message called ``name``.

        Raises
        ------
        CodecError
            The DBC has no such message.
        """
        for spec in self.specs.values():
            if spec.name == name:
                return spec
        raise CodecError(f"DBC {self.dbc_path} has no message {name!r}")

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
            spec = self.specs.get(m.frame_id + self.id_offset)
            rows.append(
                MessageInfo(
                    name=m.name,
                    frame_id=m.frame_id + self.id_offset,
                    dlc=m.length,
                    cycle_time_ms=int(m.cycle_time or 0),
                    tick_divider=divider,
                    extended=bool(m.is_extended_frame),
                    e2e_data_id=spec.data_id if spec is not None else None,
                    senders=tuple(m.senders),
                )
            )
        return tuple(rows)

    def receive_ids(self, dbc_nodes: Iterable[str]) -> tuple[int, ...]:
        """IDs of the standard-ID messages with a signal one of ``dbc_nodes`` receives, sorted."""
        names = set(dbc_nodes)
        ids = {
            m.frame_id + self.id_offset
            for m in self.db.messages
            if not m.is_extended_frame
            and any(names.intersection(sig.receivers) for sig in m.signals)
        }
        return tuple(sorted(ids))

    def message_name(self, arbitration_id: int) -> str | None:
        """DBC name of a known standard ID, else None."""
        spec = self.specs.get(arbitration_id)
        return spec.name if spec is not None else None

    def signal_values(self, msg: can.Message) -> tuple[str, list[tuple[str, Any, str]]] | None:
        """Every DBC signal of ``msg`` as the DBC names it: ``(message, [(signal, value,
        unit), ...])`` in the DBC's signal order, CRC and counter included.

        For exports that must join with cantools and the DBC (``report``'s signals.csv):
        scaled physical values, choices as numbers, no range, CRC or counter check and no
        change to the E2E receive state (so it may be called beside :meth:`decode_values`).

        Returns
        -------
        tuple or None
            None for an error, remote or FD frame, an ID not in the DBC (standard IDs) or a
            payload whose length is not the message's.
        """
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd or msg.is_extended_id:
            return None
        spec = self.specs.get(msg.arbitration_id)
        if spec is None:
            return None
        data = bytes(msg.data) if msg.data is not None else b""
        if len(data) != spec.length:
            return None
        values: Any = spec.db_msg.decode(data, decode_choices=False, scaling=True)  # a dict
        return spec.name, [(s.name, values[s.name], s.unit or "") for s in spec.db_msg.signals]

    def reset_counters(self) -> None:
        """Forget the E2E TX/RX counter history (e.g. after a node restart)."""
        self._tx.reset()
        self._rx.reset()

    # ------------------------------------------------------------------ encode

    def pack(
        self, spec: MessageSpec, data: dict[str, float | int], counter: int | None = None
    ) -> can.Message:
        """The CAN message of ``data`` (every value signal, already in range).

        A protected message gets its E2E counter (this codec's next, or ``counter``) and CRC;
        ``data`` is completed with them.

        Raises
        ------
        ValueError
            ``counter`` given for an unprotected message, or out of 0..15.
        """
        crc = spec.crc
        if crc is None:
            if counter is not None:
                raise ValueError(f"counter: {spec.name} has no E2E counter")
            payload: bytes | bytearray = spec.pack(data, strict=False)
        else:
            data["Counter"] = self._tx.next(spec.frame_id, counter)
            data["CRC"] = 0  # profile 2: the CRC covers bytes 1.. and the data ID, not byte 0
            payload = protect(spec.pack(data, strict=False), crc)
        return can.Message(
            arbitration_id=spec.frame_id, data=payload, dlc=spec.length, is_extended_id=False
        )

    def encode_values(
        self,
        message: str | MessageSpec,
        values: Mapping[str, Any],
        *,
        counter: int | None = None,
    ) -> Encoded:
        """Encode one message from physical signal values.

        Every value is brought into its DBC range (non-finite values become 0, or the range
        limit nearest 0); the signals concerned are listed in :attr:`Encoded.saturated`.

        Parameters
        ----------
        message : str or MessageSpec
        values : mapping
            A value for every signal except the E2E ``CRC`` and ``Counter``; saturated
            signals are reported in this order.
        counter : int, optional
            E2E counter to send instead of this codec's own (see :meth:`pack`).

        Raises
        ------
        KeyError
            A value for a signal the message does not have (a programming error).
        """
        spec = self.spec(message) if isinstance(message, str) else message
        saturated: list[str] = []
        signals = spec.signals
        data = {name: signals[name].saturate(v, saturated) for name, v in values.items()}
        return Encoded(self.pack(spec, data, counter), tuple(saturated))

    # ------------------------------------------------------------------ decode

    def reject(self, reason: str, arbitration_id: int, detail: str) -> Rejection:
        """A counted :class:`Rejection`."""
        self.rejections[reason] += 1
        return Rejection(reason=reason, arbitration_id=arbitration_id, detail=detail)

    def decode_values(
        self, msg: can.Message
    ) -> tuple[MessageSpec, dict[str, Any], int, int] | Rejection:
        """Decode a received message into ``(spec, values, counter, lost)``; never raises.

        Checks, in order: error/remote/FD/extended frames, known ID, DLC, then for protected
        frames the E2E CRC and counter step (:class:`~hilbridge.codec.e2e.CounterReceiver`),
        then every value against its DBC range. ``counter`` and ``lost`` are 0 for an
        unprotected message. Only an accepted protected frame advances the receiver.
        """
        try:
            return self._decode_values(msg)
        except Exception as exc:  # decode must never raise into a control loop
            try:
                arbitration_id = int(getattr(msg, "arbitration_id", -1))
            except Exception:
                arbitration_id = -1
            return self.reject("malformed", arbitration_id, f"{type(exc).__name__}: {exc}")

    def _decode_values(
        self, msg: can.Message
    ) -> tuple[MessageSpec, dict[str, Any], int, int] | Rejection:
        fid = msg.arbitration_id
        if msg.is_error_frame:
            return self.reject("error_frame", fid, "CAN error frame")
        if msg.is_remote_frame:
            return self.reject("remote", fid, "remote frame")
        if msg.is_fd:
            return self.reject("malformed", fid, "CAN FD frame on a classic CAN contract")
        if msg.is_extended_id:
            return self.reject("unknown_id", fid, f"extended ID 0x{fid:08X}")
        spec = self.specs.get(fid)
        if spec is None:
            return self.reject("unknown_id", fid, f"ID 0x{fid:03X} not in the DBC")
        data = bytes(msg.data) if msg.data is not None else b""
        if len(data) != spec.length or msg.dlc != spec.length:
            detail = f"{spec.name}: DLC {msg.dlc}/{len(data)} bytes, want {spec.length}"
            return self.reject("dlc", fid, detail)
        counter = lost = 0
        if spec.crc is not None:
            crc = spec.crc(data)
            if crc != data[0]:
                detail = f"{spec.name}: CRC 0x{data[0]:02X}, computed 0x{crc:02X}"
                return self.reject("crc", fid, detail)
            counter = data[1] & 0x0F
            reason, lost = self._rx.check(fid, counter)
            if reason == "counter_repeated":
                return self.reject(reason, fid, f"{spec.name}: counter {counter} repeated")
            if reason is not None:
                detail = (
                    f"{spec.name}: counter {self._rx.last(fid)} -> {counter} "
                    f"(step {lost} > {self.max_delta_counter})"
                )
                return self.reject(reason, fid, detail)
        values = spec.unpack(data, decode_choices=False, scaling=True)
        for name, lo, hi in spec.checks:
            v = values[name]
            if not (lo <= v <= hi):
                sig = spec.signals[name]
                detail = f"{spec.name}.{name} = {v} outside [{sig.lo}, {sig.hi}]"
                return self.reject("out_of_range", fid, detail)
        if spec.crc is not None:
            # only an accepted frame advances the receiver: a rejected one then shows up as
            # lost in the next step, which keeps the controller's time base right
            self._rx.accept(fid, counter)
            if lost:
                self.skipped += 1
                self.lost_frames += lost
        return spec, values, counter, lost
