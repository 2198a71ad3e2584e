"""The ``dbc`` protocol: hilbridge's own frames (``WheelCmd_*`` out, ``DriveStatus_*`` back).

Our own drive units (the virtual robot's, or firmware written to dbc/hilbridge.dbc) take one
``WheelCmd`` frame per wheel and tick, speed and angle in wheel units with the E2E CRC and
counter, and report a ``DriveStatus`` frame every ``HilTickDivider`` ticks. They have no
start-up to run: a unit follows the first command it receives, and its own watchdog stops
the wheel when the commands stop (``core/drive.py``). So :class:`DbcDrives` is always
ready, needs no service between set-points, and sends exactly the four command frames of a
tick: those of the node's codec (its DBC, its E2E counters), through the codec's wheel
command fast path (``Codec.encode_wheel``, tested against the generic path in
tests/codec/test_codec_fast_paths.py).

The ``DriveStatus`` frames are decoded by the node's codec (the node's counters, its
real-time time base) and shown to the backend with :meth:`DbcDrives.observe`: they are the
axes' :meth:`~DbcDrives.feedback`. They raise no :class:`~hilbridge.drives.base.DriveFault`:
a status with ``Fault`` or ``Watchdog`` set is shown in the feedback, and the controller's
safety table acts on the sensor as it always did for our frames.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence

import can

from hilbridge.codec import Codec, DriveStatusFrame
from hilbridge.drives.base import AxisFeedback, Drives, Send, Traffic
from hilbridge.drives.config import UNITS, DrivesConfig
from hilbridge.idplan import IdUse

__all__ = ["DRIVE_MESSAGES", "DbcDrives"]

#: name prefixes of the DBC messages that are this backend's (the plan's drive frames)
DRIVE_MESSAGES = ("WheelCmd_", "DriveStatus_")


def _state(frame: DriveStatusFrame | None) -> str:
    if frame is None:
        return "no status"
    if frame.fault:
        return "fault"
    if frame.watchdog:
        return "watchdog"
    return "enabled" if frame.enabled else "disabled"


class DbcDrives(Drives):
    """Our own drive units on the node's DBC: four ``WheelCmd`` frames per tick.

    Parameters
    ----------
    config : DrivesConfig
        ``protocol = "dbc"``; the node IDs and scaling of the other protocols are not used
        (our frames carry wheel units).
    send : callable
        Sends one ``can.Message`` through the node's endpoint.
    codec : Codec, optional
        The node's codec (default: a new one on the default DBC): the frames, and the E2E
        counters, of the node.
    saturated : collections.Counter, optional
        The node's count of saturated signals (``Endpoint.saturated``), by signal name.
    """

    name = "dbc"
    startup = False
    service_interval = math.inf

    def __init__(
        self,
        config: DrivesConfig,
        send: Send,
        codec: Codec | None = None,
        saturated: Counter[str] | None = None,
    ) -> None:
        super().__init__(config, send)
        self.codec = codec if codec is not None else Codec()
        self.saturated: Counter[str] = saturated if saturated is not None else Counter()
        self._encode = self.codec.encode_wheel
        self._status: list[DriveStatusFrame | None] = [None] * len(UNITS)
        self._angles = [0.0] * len(UNITS)  # last commanded (quick stop holds them)

    @classmethod
    def for_node(
        cls,
        config: DrivesConfig,
        send: Send,
        codec: Codec,
        saturated: Counter[str] | None = None,
    ) -> Drives:
        return cls(config, send, codec, saturated)

    def receive_ids(self) -> frozenset[int]:
        # DriveStatus frames are the node's codec's to decode (see observe)
        return frozenset()

    def handle(self, msg: can.Message, now: float) -> bool:
        return False

    def observe(self, frame: object) -> None:
        if isinstance(frame, DriveStatusFrame):
            self._status[int(frame.unit)] = frame

    def tick(self, now: float) -> None:
        """Nothing to do: our units need no start-up, heartbeat or timeout of ours."""

    def command(
        self, now: float, wheels: Sequence[tuple[float, float]], brake: bool = False
    ) -> None:
        # four per tick: Endpoint.send's bookkeeping inlined over the codec's fast path
        encode, send, saturated, angles = self._encode, self.send, self.saturated, self._angles
        for unit, (speed, angle) in enumerate(wheels):
            msg, sat = encode(unit, speed, angle, True, brake)
            if sat:
                saturated.update(sat)
            send(msg)
            angles[unit] = angle

    def quick_stop(self, now: float) -> None:
        """Zero speed with the brake flag, steering held at the last commanded angles."""
        self.command(now, [(0.0, a) for a in self._angles], brake=True)

    @property
    def ready(self) -> bool:
        return True

    def feedback(self) -> list[AxisFeedback]:
        out = []
        for unit, frame in zip(UNITS, self._status, strict=True):
            ok = frame is not None and frame.enabled and not frame.fault
            state = _state(frame)
            speed = frame.speed if frame is not None else math.nan
            angle = frame.angle if frame is not None else math.nan
            out.append(AxisFeedback(f"{unit} traction", ok, speed, state))
            out.append(AxisFeedback(f"{unit} steering", ok, angle, state))
        return out

    def recover(self, now: float) -> None:
        """Nothing to restart (no start-up)."""

    def setpoint_ids(self) -> dict[int, tuple[int, str]]:
        return {fid: (int(u), f"WheelCmd_{u.name}") for u, fid in self.codec.command_ids.items()}

    def sent_ids(self) -> frozenset[int]:
        return frozenset(self.codec.command_ids.values())

    def assume_ready(self, now: float) -> None:
        """Always ready."""

    def id_uses(self) -> list[IdUse]:
        return [
            IdUse(m.frame_id, f"DBC {m.name}")
            for m in self.codec.message_info()
            if m.name.startswith(DRIVE_MESSAGES)
        ]

    def traffic(self, rate_hz: float) -> list[Traffic]:
        return [
            Traffic(m.name, m.frame_id, m.dlc, m.cycle_time_ms, m.tick_divider, m.extended)
            for m in self.codec.message_info()
            if m.name.startswith(DRIVE_MESSAGES)
        ]
