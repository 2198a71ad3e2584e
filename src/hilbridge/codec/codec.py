"""The codec of hilbridge's wire contract: typed frames <-> CAN messages of ``dbc/hilbridge.dbc``.

Every frame a node sends or receives goes through a :class:`Codec`:

* :meth:`Codec.encode` saturates every value to the DBC range (and reports which signals it
  saturated), maps non-finite values to a safe value (wheel: speed 0 and brake), and applies
  AUTOSAR E2E profile 2 (:mod:`hilbridge.codec.e2e`) to the protected frames (position and
  wheel commands);
* :meth:`Codec.decode` never raises: anything it cannot accept becomes a
  :class:`~hilbridge.codec.frames.Rejection` counted in :attr:`Codec.rejections` by reason.

Each frame type has one :class:`_Kind`: how it is encoded and how its messages are decoded,
looked up by the frame's type on encode and by the message on decode. The frames of every
tick (position decode with its E2E check, the four wheel commands, the controller status)
have fast paths with the generic path's bytes, frames and rejections
(tests/codec/test_codec_fast_paths.py compares them over many frames, good and bad).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from hilbridge.codec.dbc import (
    CodecError,
    DbcCodec,
    MessageSpec,
    SignalSpec,
    default_dbc_path,
    finite,
)
from hilbridge.codec.e2e import COUNTER_MODULO, DEFAULT_MAX_DELTA_COUNTER
from hilbridge.codec.frames import (
    NODE_CONTROLLER,
    NODE_ROBOT,
    POSITION_QUALITY_INVALID,
    ControllerState,
    ControllerStatusFrame,
    DriveStatusFrame,
    DriveUnit,
    Encoded,
    Frame,
    HeartbeatFrame,
    PositionFrame,
    Rejection,
    WheelCommandFrame,
)

__all__ = ["DBC_NODES", "ID_BLOCK_MASK", "Codec"]

#: The DBC nodes (BU_) each hilbridge node stands for (receive filters).
DBC_NODES: dict[str, tuple[str, ...]] = {
    "controller": ("CONTROLLER",),
    "robot": ("LOC_SENSOR", "DU_FL", "DU_FR", "DU_RL", "DU_RR", "ROBOT"),
}
#: Which ControllerStatus signals (State, Error, P3Hat, P4Hat, Latency, Overruns) are
#: integers: the layout the status fast path is written for.
_STATUS_INTS = (True, False, False, False, False, True)
#: Kernel filters work on ID blocks of this mask (0x100: commands, position, drive and
#: controller statuses; 0x600: heartbeats; see the ID plan in docs/drives.md).
ID_BLOCK_MASK = 0x700


@dataclass(frozen=True)
class _Kind:
    """How one frame type is encoded, and how its DBC messages decode into it."""

    frame: type
    messages: tuple[tuple[str, int], ...]  # (DBC message name, key) pairs
    encode: Callable[[Codec, Any, int | None], Encoded]
    decode: Callable[[MessageSpec, dict[str, Any], int, int], Frame]


def _units(prefix: str) -> tuple[tuple[str, int], ...]:
    return tuple((f"{prefix}_{u.name}", int(u)) for u in DriveUnit)


class Codec(DbcCodec):
    """Encode and decode hilbridge frames (one instance per node: it owns the E2E counters).

    Parameters
    ----------
    dbc_path : str or os.PathLike, optional
        DBC file; default :func:`~hilbridge.codec.dbc.default_dbc_path`.
    max_delta_counter : int
        Largest accepted E2E counter step (:data:`~hilbridge.codec.e2e.DEFAULT_MAX_DELTA_COUNTER`).

    Attributes
    ----------
    position_id, controller_status_id : int
    command_ids, drive_status_ids : dict of DriveUnit to int
    heartbeat_ids : dict of int to int
        Node number -> heartbeat ID.

    The counters, ``compiled`` and ``crc_backend`` are those of :class:`DbcCodec`.

    Raises
    ------
    CodecError
        The DBC cannot be loaded or lacks a message (or E2E protection) of the contract.
    """

    def __init__(
        self,
        dbc_path: str | os.PathLike[str] | None = None,
        *,
        max_delta_counter: int = DEFAULT_MAX_DELTA_COUNTER,
    ) -> None:
        path = dbc_path if dbc_path is not None else default_dbc_path()
        super().__init__(path, max_delta_counter=max_delta_counter)
        self._by_type: dict[type, _Kind] = {kind.frame: kind for kind in _KINDS}
        self._specs: dict[tuple[type, int], MessageSpec] = {}
        for kind in _KINDS:
            for name, key in kind.messages:
                spec = self.spec(name)
                spec.kind, spec.key = kind, key
                self._specs[kind.frame, key] = spec
        for unit in DriveUnit:
            if self._spec(WheelCommandFrame, unit).crc is None:
                raise CodecError(f"DBC {self.dbc_path}: WheelCmd_{unit.name} must be E2E protected")
        if self._spec(PositionFrame).crc is None:
            raise CodecError(f"DBC {self.dbc_path}: Position must be E2E protected")
        # the DBC's own messages outside the contract are unknown to this codec
        for fid in [fid for fid, spec in self.specs.items() if spec.kind is None]:
            del self.specs[fid]
        self._last_angle: dict[int, float] = {int(u): 0.0 for u in DriveUnit}
        # a wheel command's message and its Speed / Angle signals, by unit (four per tick)
        self._wheels: dict[int, tuple[MessageSpec, SignalSpec, SignalSpec]] = {}
        for u in DriveUnit:
            spec = self._spec(WheelCommandFrame, u)
            self._wheels[int(u)] = (spec, spec.signals["Speed"], spec.signals["Angle"])
        # the hot paths (see encode_wheel, _encode_controller_status, decode) read the E2E
        # sender's and receiver's counters directly: same package, same dicts
        self._tx_next = self._tx.counters
        self._rx_last = self._rx.counters
        self._position = self._spec(PositionFrame)
        status = self._spec(ControllerStatusFrame)
        self._status = status
        self._status_signals = tuple(
            status.signals[n] for n in ("State", "Error", "P3Hat", "P4Hat", "Latency", "Overruns")
        )
        # the status fast path writes State and Overruns as ints, the others as floats
        is_int = tuple(sig.is_int for sig in self._status_signals)
        self._status_fast = is_int == _STATUS_INTS and status.crc is None

        self.position_id = self._spec(PositionFrame).frame_id
        self.command_ids = {u: self._spec(WheelCommandFrame, u).frame_id for u in DriveUnit}
        self.drive_status_ids = {u: self._spec(DriveStatusFrame, u).frame_id for u in DriveUnit}
        self.controller_status_id = self._spec(ControllerStatusFrame).frame_id
        self.heartbeat_ids = {
            n: self._spec(HeartbeatFrame, n).frame_id for n in (NODE_CONTROLLER, NODE_ROBOT)
        }
        if not self.compiled:
            warnings.warn(
                "cantools is not using the compiled bitstruct.c: encode/decode are several "
                "times slower (reinstall bitstruct with its C extension)",
                RuntimeWarning,
                stacklevel=2,
            )

    def _spec(self, frame: type, key: int = 0) -> MessageSpec:
        return self._specs[frame, int(key)]

    # ------------------------------------------------------------------ introspection

    def receive_ids(self, node: str) -> tuple[int, ...]:  # type: ignore[override]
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
            names = DBC_NODES[node]
        except KeyError:
            raise ValueError(f"node: must be one of {sorted(DBC_NODES)}, got {node!r}") from None
        return super().receive_ids(names)

    def can_filters(self, node: str) -> list[dict[str, Any]]:
        """python-can ``can_filters`` passing the ID blocks of :meth:`receive_ids` (``node``).

        Set on a SocketCAN bus (``bus.set_filters(...)``), the kernel drops every frame
        outside the blocks the node consumes from, so a babbler flooding the high-priority
        IDs below 0x100 costs the node nothing. Whole blocks rather than exact IDs pass, so
        that a stray or unknown ID inside the project's ID space still reaches the codec and
        is rejected and counted (``unknown_id``) instead of vanishing unseen. Error frames
        are not affected by these filters.
        """
        blocks = sorted({fid & ID_BLOCK_MASK for fid in self.receive_ids(node)})
        return [{"can_id": b, "can_mask": ID_BLOCK_MASK, "extended": False} for b in blocks]

    # ------------------------------------------------------------------ encode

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
        kind = self._by_type.get(type(frame))
        if kind is None:
            raise TypeError(f"not a hilbridge frame: {type(frame).__name__}")
        return kind.encode(self, frame, counter)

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
        """``encode(WheelCommandFrame(unit, speed, angle, enable, brake))`` without the objects.

        The controller sends four of these per tick; the same bytes and saturation rules.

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
            E2E counter 0..15 to send instead of this codec's own (see :meth:`encode`).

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
            spec, sig_speed, sig_angle = self._wheels[unit]
        except (KeyError, TypeError):
            raise ValueError(f"unit: unknown drive unit {unit!r}") from None
        saturated: list[str] = []  # stays empty in the usual case (in range)
        try:  # (NaN compares False: non-finite values are out of range here)
            in_range = (
                sig_speed.lo <= speed <= sig_speed.hi and sig_angle.lo <= angle <= sig_angle.hi
            )
        except TypeError:
            in_range = False
        if not in_range:
            if finite(speed) and finite(angle):
                speed = sig_speed.clamp(float(speed), saturated)
                angle = sig_angle.clamp(float(angle), saturated)
            else:  # a broken command stops the wheel, steering held
                if not finite(speed):
                    saturated.append("Speed")
                if finite(angle):
                    angle = sig_angle.clamp(float(angle), saturated)
                else:
                    saturated.append("Angle")
                    angle = self._last_angle[spec.key]
                speed, brake = 0.0, True
        self._last_angle[spec.key] = angle
        # = self.pack(spec, data, counter), inlined: four per tick (test_codec_fast_paths.py)
        fid = spec.frame_id
        if counter is None:
            c = self._tx_next.get(fid, 0)
            self._tx_next[fid] = (c + 1) % COUNTER_MODULO
        else:
            c = self._tx.next(fid, counter)
        data = {
            "Enable": 1 if enable else 0,
            "Brake": 1 if brake else 0,
            "Speed": speed,
            "Angle": angle,
            "Counter": c,
            "CRC": 0,  # profile 2: the CRC covers bytes 1.. and the data ID, not byte 0
        }
        raw = spec.pack(data, strict=False)
        payload = bytearray(raw)
        payload[0] = spec.crc(raw)  # type: ignore[misc]  # protected: checked at load
        msg = can.Message(arbitration_id=fid, data=payload, dlc=spec.length, is_extended_id=False)
        return msg, tuple(saturated) if saturated else ()

    def _encode_wheel(self, frame: WheelCommandFrame, counter: int | None) -> Encoded:
        msg, saturated = self.encode_wheel(
            DriveUnit(frame.unit),
            frame.speed,
            frame.angle,
            frame.enable,
            frame.brake,
            counter=counter,
        )
        return Encoded(msg, saturated)

    def _encode_position(self, frame: PositionFrame, counter: int | None) -> Encoded:
        spec = self._spec(PositionFrame)
        if finite(frame.x) and finite(frame.y):
            return self.encode_values(
                spec, {"X": frame.x, "Y": frame.y, "Quality": frame.quality}, counter=counter
            )
        # no fix: sent as such, the receiver treats it as a lost measurement
        saturated = tuple(n for n, v in (("X", frame.x), ("Y", frame.y)) if not finite(v))
        data: dict[str, float | int] = {"X": 0.0, "Y": 0.0, "Quality": POSITION_QUALITY_INVALID}
        return Encoded(self.pack(spec, data, counter), saturated)

    def _encode_drive_status(self, frame: DriveStatusFrame, counter: int | None) -> Encoded:
        values = {
            "Speed": frame.speed,
            "Angle": frame.angle,
            "Enabled": bool(frame.enabled),
            "Watchdog": bool(frame.watchdog),
            "Limit": bool(frame.limit),
            "Fault": bool(frame.fault),
        }
        return self.encode_values(
            self._spec(DriveStatusFrame, DriveUnit(frame.unit)), values, counter=counter
        )

    def _encode_controller_status(
        self, frame: ControllerStatusFrame, counter: int | None
    ) -> Encoded:
        state, error, p3, p4 = frame.state, frame.error, frame.p3_hat, frame.p4_hat
        latency, overruns = frame.latency_ms, frame.overruns
        spec = self._status
        if self._status_fast and counter is None:
            # every value in range (the usual case): encode_values' result, without its
            # per-signal calls (one status per two ticks; test_codec_fast_paths.py)
            s_state, s_error, s_p3, s_p4, s_latency, s_overruns = self._status_signals
            try:  # (NaN compares False: non-finite values take the generic path)
                usual = (
                    s_state.lo <= state <= s_state.hi
                    and s_error.lo <= error <= s_error.hi
                    and s_p3.lo <= p3 <= s_p3.hi
                    and s_p4.lo <= p4 <= s_p4.hi
                    and s_latency.lo <= latency <= s_latency.hi
                    and s_overruns.lo <= overruns <= s_overruns.hi
                )
            except TypeError:
                usual = False
            if usual:
                data = {
                    "State": int(round(state)),
                    "Error": float(error),
                    "P3Hat": float(p3),
                    "P4Hat": float(p4),
                    "Latency": float(latency),
                    "Overruns": int(round(overruns)),
                }
                payload = spec.pack(data, strict=False)
                msg = can.Message(
                    arbitration_id=spec.frame_id,
                    data=payload,
                    dlc=spec.length,
                    is_extended_id=False,
                )
                return Encoded(msg, ())
        values = {
            "State": state,
            "Error": error,
            "P3Hat": p3,
            "P4Hat": p4,
            "Latency": latency,
            "Overruns": overruns,
        }
        return self.encode_values(spec, values, counter=counter)

    def _encode_heartbeat(self, frame: HeartbeatFrame, counter: int | None) -> Encoded:
        try:
            spec = self._spec(HeartbeatFrame, int(frame.node))
        except KeyError:
            raise ValueError(
                f"node: unknown heartbeat node {frame.node!r}, "
                f"expected one of {sorted(self.heartbeat_ids)}"
            ) from None
        alive = int(frame.alive) % 256 if finite(frame.alive) else 0  # a rolling counter
        return self.encode_values(spec, {"State": frame.state, "Alive": alive}, counter=counter)

    # ------------------------------------------------------------------ decode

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
            if msg.arbitration_id == self.position_id:
                position = self._decode_position_fast(msg)
                if position is not None:
                    return position
        except Exception:  # noqa: BLE001 - nothing was changed: the generic path judges it
            pass
        decoded = self.decode_values(msg)
        if isinstance(decoded, Rejection):
            return decoded
        spec, values, counter, lost = decoded
        try:
            frame: Frame = spec.kind.decode(spec, values, counter, lost)
        except Exception as exc:  # decode must never raise into a control loop
            return self.reject("malformed", spec.frame_id, f"{type(exc).__name__}: {exc}")
        return frame

    def _decode_position_fast(self, msg: can.Message) -> PositionFrame | None:
        """The position frame :meth:`decode` gives, for a frame it accepts with a counter step
        of 1..``max_delta_counter``; None for anything else (the generic path judges it).

        Every check of :meth:`decode_values`, in its order; nothing changes before all have
        passed, so a None (or an exception) leaves the codec as it was. The sensor sends one
        per tick (tests/codec/test_codec_fast_paths.py compares it with the generic path).
        """
        if msg.is_error_frame or msg.is_remote_frame or msg.is_fd or msg.is_extended_id:
            return None
        spec = self._position
        data = bytes(msg.data)
        if len(data) != spec.length or msg.dlc != spec.length:
            return None
        if spec.crc(data) != data[0]:  # type: ignore[misc]  # protected: checked at load
            return None
        fid = spec.frame_id
        counter = data[1] & 0x0F
        last = self._rx_last.get(fid)
        if last is None:  # the first frame
            return None
        step = (counter - last) % COUNTER_MODULO
        if not 0 < step <= self._rx.max_delta_counter:
            return None
        values = spec.unpack(data, decode_choices=False, scaling=True)
        for name, lo, hi in spec.checks:
            if not (lo <= values[name] <= hi):
                return None
        frame = _position_frame(
            float(values["X"]), float(values["Y"]), int(values["Quality"]), counter, step - 1
        )
        self._rx.accept(fid, counter)
        if step > 1:
            self.skipped += 1
            self.lost_frames += step - 1
        return frame


_new = object.__new__


def _position_frame(x: float, y: float, quality: int, counter: int, lost: int) -> PositionFrame:
    """``PositionFrame(x, y, quality, counter, lost)`` for the decode hot path.

    A frozen dataclass's __init__ sets each field through ``object.__setattr__``; filling the
    instance dict gives the same object (equal, hashed and printed alike) at a third of the
    cost. PositionFrame has no ``__post_init__``: nothing is skipped.
    """
    f = _new(PositionFrame)
    d = f.__dict__
    d["x"] = x
    d["y"] = y
    d["quality"] = quality
    d["counter"] = counter
    d["lost"] = lost
    return f


def _decode_position(spec: MessageSpec, v: dict[str, Any], counter: int, lost: int) -> Frame:
    return PositionFrame(float(v["X"]), float(v["Y"]), int(v["Quality"]), counter, lost)


def _decode_wheel(spec: MessageSpec, v: dict[str, Any], counter: int, lost: int) -> Frame:
    return WheelCommandFrame(
        DriveUnit(spec.key),
        float(v["Speed"]),
        float(v["Angle"]),
        bool(v["Enable"]),
        bool(v["Brake"]),
        counter,
        lost,
    )


def _decode_drive_status(spec: MessageSpec, v: dict[str, Any], counter: int, lost: int) -> Frame:
    return DriveStatusFrame(
        unit=DriveUnit(spec.key),
        speed=float(v["Speed"]),
        angle=float(v["Angle"]),
        enabled=bool(v["Enabled"]),
        watchdog=bool(v["Watchdog"]),
        limit=bool(v["Limit"]),
        fault=bool(v["Fault"]),
    )


def _decode_controller_status(
    spec: MessageSpec, v: dict[str, Any], counter: int, lost: int
) -> Frame:
    return ControllerStatusFrame(
        state=ControllerState(int(v["State"])),
        error=float(v["Error"]),
        p3_hat=float(v["P3Hat"]),
        p4_hat=float(v["P4Hat"]),
        latency_ms=float(v["Latency"]),
        overruns=int(v["Overruns"]),
    )


def _decode_heartbeat(spec: MessageSpec, v: dict[str, Any], counter: int, lost: int) -> Frame:
    return HeartbeatFrame(node=spec.key, state=int(v["State"]), alive=int(v["Alive"]))


_KINDS = (
    _Kind(PositionFrame, (("Position", 0),), Codec._encode_position, _decode_position),
    _Kind(WheelCommandFrame, _units("WheelCmd"), Codec._encode_wheel, _decode_wheel),
    _Kind(
        DriveStatusFrame, _units("DriveStatus"), Codec._encode_drive_status, _decode_drive_status
    ),
    _Kind(
        ControllerStatusFrame,
        (("ControllerStatus", 0),),
        Codec._encode_controller_status,
        _decode_controller_status,
    ),
    _Kind(
        HeartbeatFrame,
        (("Heartbeat_Controller", NODE_CONTROLLER), ("Heartbeat_Robot", NODE_ROBOT)),
        Codec._encode_heartbeat,
        _decode_heartbeat,
    ),
)
