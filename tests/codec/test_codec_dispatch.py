"""The codec's one dispatch: a frame type's kind encodes it and decodes its messages."""

from __future__ import annotations

import pytest

from hilbridge.codec import (
    NODE_ROBOT,
    Codec,
    ControllerState,
    ControllerStatusFrame,
    DriveStatusFrame,
    DriveUnit,
    HeartbeatFrame,
    PositionFrame,
    WheelCommandFrame,
)

FRAMES = [
    PositionFrame(1.0, 2.0, 3),
    WheelCommandFrame(DriveUnit.RL, 1.0, -0.5, True, False),
    DriveStatusFrame(DriveUnit.FR, 0.5, 0.25, True, False, True, False),
    ControllerStatusFrame(ControllerState.DEGRADED, 0.1, 0.5, -0.5, 1.25, 7),
    HeartbeatFrame(NODE_ROBOT, 4, 9),
]


@pytest.mark.parametrize("frame", FRAMES, ids=lambda f: type(f).__name__)
def test_each_frame_type_round_trips_through_its_kind(frame: object) -> None:
    tx, rx = Codec(), Codec()
    msg = tx.encode(frame).message  # type: ignore[arg-type]
    spec = rx.specs[msg.arbitration_id]
    assert spec.kind.frame is type(frame)
    assert rx.decode(msg) == frame


def test_every_message_of_the_codec_has_a_kind() -> None:
    codec = Codec()
    assert len(codec.specs) == 12
    assert all(spec.kind is not None for spec in codec.specs.values())


def test_no_upper_case_instance_attributes() -> None:
    """Per-instance values are attributes in lower case; constants live in the modules."""
    names = vars(Codec()).keys()
    assert [n for n in names if n.isupper() or n.lstrip("_")[:1].isupper()] == []
