"""The CAN wire contract: the only code of hilbridge that imports cantools or reads a DBC.

* :mod:`.frames`: the frames of ``dbc/hilbridge.dbc`` as dataclasses (the codec's interface);
* :mod:`.e2e`: AUTOSAR E2E profile 2 (CRC-8H2F, alive counter);
* :mod:`.dbc`: :class:`DbcCodec`, any DBC's messages as dicts of signal values (range
  saturation, E2E, counted rejections), the machinery every codec shares;
* :mod:`.codec`: :class:`Codec`, hilbridge's frames <-> CAN messages.
"""

from hilbridge.codec.codec import DBC_NODES, ID_BLOCK_MASK, Codec
from hilbridge.codec.dbc import CodecError, DbcCodec, MessageSpec, default_dbc_path
from hilbridge.codec.e2e import COUNTER_MODULO, DEFAULT_MAX_DELTA_COUNTER
from hilbridge.codec.frames import (
    NODE_CONTROLLER,
    NODE_ROBOT,
    POSITION_QUALITY_INVALID,
    REJECTION_REASONS,
    ControllerState,
    ControllerStatusFrame,
    DriveStatusFrame,
    DriveUnit,
    Encoded,
    Frame,
    HeartbeatFrame,
    MessageInfo,
    PositionFrame,
    Rejection,
    WheelCommandFrame,
)

__all__ = [
    "COUNTER_MODULO",
    "DBC_NODES",
    "DEFAULT_MAX_DELTA_COUNTER",
    "ID_BLOCK_MASK",
    "NODE_CONTROLLER",
    "NODE_ROBOT",
    "POSITION_QUALITY_INVALID",
    "REJECTION_REASONS",
    "Codec",
    "CodecError",
    "ControllerState",
    "ControllerStatusFrame",
    "DbcCodec",
    "DriveStatusFrame",
    "DriveUnit",
    "Encoded",
    "Frame",
    "HeartbeatFrame",
    "MessageInfo",
    "MessageSpec",
    "PositionFrame",
    "Rejection",
    "WheelCommandFrame",
    "default_dbc_path",
]
