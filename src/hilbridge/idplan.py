"""The bus's ID plan: which CAN IDs the DBC, the CANopen drives and the ODrive axes use.

Pure computation (no CAN, no I/O). One bus carries our DBC frames, CiA 402 drives (CANopen's
predefined connection set, CiA 301 section 7.3.3, "Pre-defined connection set") and ODrive
axes (CANSimple: ``node_id << 5 | cmd_id``, each axis a block of 32 IDs; ODrive
``docs/can-protocol.rst`` and ``odrive_can/odrive_base/include/can_simple_messages.hpp``).
:func:`check` refuses any ID claimed twice and names both users.

CANopen's predefined connection set, function code (4 bits) << 7 | node ID (7 bits):

=====================  =============  ================================================
object                 COB-ID         range over nodes 1..127
=====================  =============  ================================================
NMT                    0x000          (broadcast, master -> all)
SYNC                   0x080          (broadcast)
EMCY                   0x080 + n      0x081-0x0FF
TIME                   0x100          (broadcast)
TPDO1 / RPDO1          0x180 / 0x200  0x181-0x1FF / 0x201-0x27F
TPDO2 / RPDO2          0x280 / 0x300  0x281-0x2FF / 0x301-0x37F
TPDO3 / RPDO3          0x380 / 0x400  0x381-0x3FF / 0x401-0x47F
TPDO4 / RPDO4          0x480 / 0x500  0x481-0x4FF / 0x501-0x57F
SDO server -> client   0x580 + n      0x581-0x5FF
SDO client -> server   0x600 + n      0x601-0x67F
NMT error control      0x700 + n      0x701-0x77F (heartbeat, boot-up)
LSS                    0x7E4 / 0x7E5  (slave -> master / master -> slave)
=====================  =============  ================================================

Free for our own frames: 0x001-0x07F, 0x101-0x180, 0x580, 0x600, 0x680-0x700,
0x780-0x7E3, 0x7E6-0x7FF. The DBC uses 0x101-0x17F and 0x680-0x6FF.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from hilbridge.errors import HilbridgeError

__all__ = [
    "CANOPEN_RESERVED",
    "IdPlanError",
    "IdUse",
    "ODRIVE_COMMANDS",
    "canopen_network_ids",
    "canopen_node_ids",
    "check",
    "odrive_ids",
    "reserved_by_canopen",
]


class IdPlanError(HilbridgeError, ValueError):
    """Two users claim one CAN ID, or a node ID is out of its protocol's range."""


@dataclass(frozen=True)
class IdUse:
    """One CAN ID and who uses it (``user`` names the node and the object, for errors)."""

    can_id: int
    user: str


#: CANopen's reserved ranges for any node 1..127: (first, last, what) inclusive.
CANOPEN_RESERVED: tuple[tuple[int, int, str], ...] = (
    (0x000, 0x000, "NMT"),
    (0x080, 0x080, "SYNC"),
    (0x081, 0x0FF, "EMCY"),
    (0x100, 0x100, "TIME"),
    (0x181, 0x57F, "PDO"),
    (0x581, 0x5FF, "SDO server->client"),
    (0x601, 0x67F, "SDO client->server"),
    (0x701, 0x77F, "NMT error control (heartbeat)"),
    (0x7E4, 0x7E5, "LSS"),
)

#: Function codes (COB-ID base) of one node's predefined connection set.
_NODE_OBJECTS: tuple[tuple[int, str], ...] = (
    (0x080, "EMCY"),
    (0x180, "TPDO1"),
    (0x200, "RPDO1"),
    (0x280, "TPDO2"),
    (0x300, "RPDO2"),
    (0x380, "TPDO3"),
    (0x400, "RPDO3"),
    (0x480, "TPDO4"),
    (0x500, "RPDO4"),
    (0x580, "SDO tx"),
    (0x600, "SDO rx"),
    (0x700, "heartbeat"),
)

#: CANSimple command IDs (firmware 0.6; odrive_can ``can_simple_messages.hpp``, whose
#: 0x000-0x01F agree with firmware 0.5.6 ``Firmware/communication/can/can_simple.hpp``
#: where both define one). Unnamed IDs of the 32-ID block are still the axis's.
ODRIVE_COMMANDS: dict[int, str] = {
    0x000: "Get_Version",
    0x001: "Heartbeat",
    0x002: "Estop",
    0x003: "Get_Error",
    0x004: "RxSdo",
    0x005: "TxSdo",
    0x006: "Address",
    0x007: "Set_Axis_State",
    0x009: "Get_Encoder_Estimates",
    0x00B: "Set_Controller_Mode",
    0x00C: "Set_Input_Pos",
    0x00D: "Set_Input_Vel",
    0x00E: "Set_Input_Torque",
    0x00F: "Set_Limits",
    0x011: "Set_Traj_Vel_Limit",
    0x012: "Set_Traj_Accel_Limits",
    0x013: "Set_Traj_Inertia",
    0x014: "Get_Iq",
    0x015: "Get_Temperature",
    0x016: "Reboot",
    0x017: "Get_Bus_Voltage_Current",
    0x018: "Clear_Errors",
    0x019: "Set_Absolute_Position",
    0x01A: "Set_Pos_Gain",
    0x01B: "Set_Vel_Gains",
    0x01C: "Get_Torques",
    0x01D: "Get_Powers",
    0x01F: "Enter_DFU_Mode",
}


def reserved_by_canopen(can_id: int) -> str | None:
    """The CANopen object whose range (any node 1..127) holds ``can_id``, else None."""
    for lo, hi, what in CANOPEN_RESERVED:
        if lo <= can_id <= hi:
            return what
    return None


def _check_node(protocol: str, node_id: object, lo: int, hi: int, label: str) -> int:
    if not isinstance(node_id, int) or isinstance(node_id, bool) or not lo <= node_id <= hi:
        raise IdPlanError(
            f"{label}: {protocol} node ID must be an integer {lo}..{hi}, got {node_id!r}"
        )
    return node_id


def canopen_network_ids(label: str = "CANopen master") -> list[IdUse]:
    """The broadcast objects a CANopen network uses whatever its nodes: NMT, SYNC, TIME."""
    return [
        IdUse(0x000, f"{label} NMT"),
        IdUse(0x080, f"{label} SYNC"),
        IdUse(0x100, f"{label} TIME"),
    ]


def canopen_node_ids(node_id: int, label: str) -> list[IdUse]:
    """Every COB-ID of CANopen node ``node_id``'s predefined connection set (12 objects).

    All of them are claimed even when a drive maps fewer PDOs: another master or a
    configuration tool may use them, and the plan must not depend on a PDO mapping.

    Raises
    ------
    IdPlanError
        ``node_id`` is not 1..127.
    """
    n = _check_node("CANopen", node_id, 1, 127, label)
    return [IdUse(base + n, f"{label} (CANopen node {n}) {what}") for base, what in _NODE_OBJECTS]


def odrive_ids(node_id: int, label: str) -> list[IdUse]:
    """The 32 IDs ``node_id << 5 | cmd`` (cmd 0..31) of one ODrive axis.

    Raises
    ------
    IdPlanError
        ``node_id`` is not 0..63.
    """
    n = _check_node("ODrive", node_id, 0, 63, label)
    return [
        IdUse(
            n << 5 | cmd,
            f"{label} (ODrive node {n}) {ODRIVE_COMMANDS.get(cmd, f'cmd 0x{cmd:02X}')}",
        )
        for cmd in range(32)
    ]


def check(uses: Iterable[IdUse]) -> dict[int, str]:
    """Refuse a plan in which one CAN ID has two users; return ``{can_id: user}``.

    A user listed twice for the same ID (the same string) is not a conflict.

    Raises
    ------
    IdPlanError
        Names the first conflicts (ID, both users) and how many there are in all.
    """
    owner: dict[int, str] = {}
    clashes: list[str] = []
    for use in uses:
        if not 0 <= use.can_id <= 0x7FF:
            raise IdPlanError(f"{use.user}: 0x{use.can_id:X} is not an 11-bit CAN ID")
        first = owner.setdefault(use.can_id, use.user)
        if first != use.user:
            clashes.append(f"0x{use.can_id:03X} is used by both {first} and {use.user}")
    if clashes:
        more = f" (and {len(clashes) - 3} more)" if len(clashes) > 3 else ""
        raise IdPlanError("ID plan overlap: " + "; ".join(clashes[:3]) + more)
    return owner
