"""The whole bus plan of a configuration: DBC frames plus the drives', checked and budgeted.

:func:`check_plan` refuses an ID with two users (:func:`hilbridge.idplan.check`, both users
named); :func:`plan_messages` lists the periodic frames of the plan for
:func:`hilbridge.busload.bus_load`. With real drives the DBC's WheelCmd / DriveStatus frames
are not sent (the drives' own protocol carries set-points and feedback), so they leave the
plan's ID uses and its load.
"""

from __future__ import annotations

from typing import Any

from hilbridge.codec import Codec
from hilbridge.drives.base import Traffic, drives_class
from hilbridge.drives.config import DrivesConfig
from hilbridge.idplan import IdUse, check

__all__ = ["check_plan", "plan_messages", "plan_uses"]

_REPLACED = ("WheelCmd_", "DriveStatus_")


def _backend(drives: DrivesConfig) -> Any:
    if drives.protocol == "dbc":
        return None
    return drives_class(drives.protocol)(drives, lambda msg: None)


def plan_uses(drives: DrivesConfig, codec: Codec) -> list[IdUse]:
    """Every ID of the plan and its user."""
    backend = _backend(drives)
    try:
        uses = [
            IdUse(m.frame_id, f"DBC {m.name}")
            for m in codec.db.messages
            if backend is None or not m.name.startswith(_REPLACED)
        ]
        if backend is not None:
            uses += backend.id_uses()
        return uses
    finally:
        if backend is not None:
            backend.close()


def check_plan(drives: DrivesConfig, codec: Codec) -> dict[int, str]:
    """``{can_id: user}`` of the plan; raises :class:`hilbridge.idplan.IdPlanError` on overlap."""
    return check(plan_uses(drives, codec))


def plan_messages(drives: DrivesConfig, codec: Codec, rate_hz: float) -> list[Any]:
    """The plan's periodic frames (``busload.MessageTiming``-like) at ``rate_hz``."""
    backend = _backend(drives)
    try:
        msgs: list[Any] = [
            m for m in codec.message_info() if backend is None or not m.name.startswith(_REPLACED)
        ]
        if backend is not None:
            traffic: list[Traffic] = backend.traffic(rate_hz)
            msgs += traffic
        return msgs
    finally:
        if backend is not None:
            backend.close()
