"""The frames of the hilbridge wire contract (``dbc/hilbridge.dbc``) as plain dataclasses.

What a node sends and receives, in SI units; :class:`hilbridge.codec.Codec` turns them into
CAN messages and back. No cantools and no bus here: these types are the codec's interface.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import can

from hilbridge.core.safety import ControllerState

__all__ = [
    "NODE_CONTROLLER",
    "NODE_ROBOT",
    "POSITION_QUALITY_INVALID",
    "REJECTION_REASONS",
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
]

#: Heartbeat node numbers (HeartbeatFrame.node): Heartbeat_Controller, Heartbeat_Robot.
NODE_CONTROLLER = 1
NODE_ROBOT = 2
#: Position quality meaning "no fix": sent when the sensor's position is non-finite.
POSITION_QUALITY_INVALID = 15
#: Why :meth:`Codec.decode` rejects a frame (:attr:`Rejection.reason`).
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
