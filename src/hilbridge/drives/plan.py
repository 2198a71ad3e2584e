"""The whole bus plan of a configuration: DBC frames plus the drives', checked and budgeted.

:func:`check_plan` refuses an ID with two users (:func:`hilbridge.idplan.check`, both users
named); :func:`plan_messages` lists the periodic frames of the plan for
:func:`hilbridge.busload.bus_load`. The DBC's drive frames (WheelCmd / DriveStatus) are the
``dbc`` backend's: the plan holds the DBC's other frames and the backend's
(:meth:`~hilbridge.drives.base.Drives.id_uses`, :meth:`~hilbridge.drives.base.Drives.traffic`),
so with real drives, whose own protocol carries set-points and feedback, they leave the
plan's ID uses and its load.
"""

from __future__ import annotations

from typing import Any

from hilbridge.codec import Codec
from hilbridge.drives.base import Drives, Traffic, open_drives
from hilbridge.drives.config import DrivesConfig
from hilbridge.drives.dbc import DRIVE_MESSAGES
from hilbridge.idplan import IdUse, check

__all__ = ["check_plan", "plan_messages", "plan_uses"]


def _backend(drives: DrivesConfig, codec: Codec) -> Drives:
    return open_drives(drives, lambda msg: None, codec)


def plan_uses(drives: DrivesConfig, codec: Codec) -> list[IdUse]:
    """Every ID of the plan and its user."""
    backend = _backend(drives, codec)
    try:
        uses = [
            IdUse(m.frame_id, f"DBC {m.name}")
            for m in codec.db.messages
            if not m.name.startswith(DRIVE_MESSAGES)
        ]
        return uses + backend.id_uses()
    finally:
        backend.close()


def check_plan(drives: DrivesConfig, codec: Codec) -> dict[int, str]:
    """``{can_id: user}`` of the plan; raises :class:`hilbridge.idplan.IdPlanError` on overlap."""
    return check(plan_uses(drives, codec))


def plan_messages(drives: DrivesConfig, codec: Codec, rate_hz: float) -> list[Any]:
    """The plan's periodic frames (``busload.MessageTiming``-like) at ``rate_hz``."""
    backend = _backend(drives, codec)
    try:
        msgs: list[Any] = [m for m in codec.message_info() if not m.name.startswith(DRIVE_MESSAGES)]
        traffic: list[Traffic] = backend.traffic(rate_hz)
        return msgs + traffic
    finally:
        backend.close()
