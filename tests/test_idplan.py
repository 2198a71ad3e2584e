"""The ID plan: the DBC stays out of CANopen's predefined connection set; overlaps are refused."""

from __future__ import annotations

import pytest

from hilbridge.codec import Codec
from hilbridge.idplan import (
    CANOPEN_RESERVED,
    IdPlanError,
    IdUse,
    canopen_network_ids,
    canopen_node_ids,
    check,
    odrive_ids,
    reserved_by_canopen,
)


def _reserved_for_any_node() -> set[int]:
    """CANopen's COB-IDs for every node 1..127, built from the function codes (CiA 301)."""
    ids = {0x000, 0x080, 0x100, 0x7E4, 0x7E5}
    for n in range(1, 128):
        for base in (0x080, 0x180, 0x200, 0x280, 0x300, 0x380, 0x400, 0x480, 0x500, 0x580):
            ids.add(base + n)
        ids.update({0x600 + n, 0x700 + n})
    return ids


def test_reserved_table_is_the_predefined_connection_set() -> None:
    table = {i for lo, hi, _ in CANOPEN_RESERVED for i in range(lo, hi + 1)}
    # the table's PDO range also holds the node-0 slots of the PDO function codes
    assert table - _reserved_for_any_node() == {0x200, 0x280, 0x300, 0x380, 0x400, 0x480, 0x500}
    assert _reserved_for_any_node() <= table
    assert reserved_by_canopen(0x101) is None and reserved_by_canopen(0x680) is None
    assert reserved_by_canopen(0x100) == "TIME" and reserved_by_canopen(0x77F).startswith("NMT")


def test_no_dbc_id_in_canopen_ranges() -> None:
    reserved = _reserved_for_any_node()
    ids = {m.frame_id: m.name for m in Codec().db.messages}
    assert len(ids) == 12
    bad = {f"0x{i:03X} {name}" for i, name in ids.items() if i in reserved}
    assert not bad
    # the examples of collisions are gone: TIME, RPDO1 of nodes 1-3, heartbeats 1/2
    assert not ids.keys() & {0x100, 0x201, 0x202, 0x203, 0x701, 0x702}


def test_canopen_node_objects() -> None:
    ids = {u.can_id: u.user for u in canopen_node_ids(5, "FR steering")}
    assert sorted(ids) == [
        0x85,
        0x185,
        0x205,
        0x285,
        0x305,
        0x385,
        0x405,
        0x485,
        0x505,
        0x585,
        0x605,
        0x705,
    ]
    assert ids[0x705] == "FR steering (CANopen node 5) heartbeat"
    assert ids[0x205].endswith("RPDO1") and ids[0x185].endswith("TPDO1")
    for bad in (0, 128, -1, True, 1.0):
        with pytest.raises(IdPlanError, match="FR steering: CANopen node ID must be"):
            canopen_node_ids(bad, "FR steering")  # type: ignore[arg-type]


def test_odrive_blocks() -> None:
    ids = {u.can_id: u.user for u in odrive_ids(8, "FL traction")}
    assert sorted(ids) == list(range(0x100, 0x120))
    assert ids[0x100 | 0x01].endswith("Heartbeat") and ids[0x10D].endswith("Set_Input_Vel")
    assert ids[0x108].endswith("cmd 0x08")
    with pytest.raises(IdPlanError, match="ODrive node ID must be an integer 0..63"):
        odrive_ids(64, "x")


def test_check_refuses_overlap_and_names_both_users() -> None:
    dbc = [IdUse(m.frame_id, f"DBC {m.name}") for m in Codec().db.messages]
    # ODrive node 8 is the block 0x100-0x11F: over the wheel commands and the position
    with pytest.raises(IdPlanError) as info:
        check(dbc + odrive_ids(8, "FL traction"))
    text = str(info.value)
    assert "0x101 is used by both DBC WheelCmd_FL and FL traction (ODrive node 8)" in text
    assert "more)" in text  # 0x101-0x104 and 0x110: five clashes, three shown
    # two CANopen drives configured with one node ID
    with pytest.raises(IdPlanError, match=r"0x083 is used by both FL traction .*and FR traction"):
        check(canopen_node_ids(3, "FL traction") + canopen_node_ids(3, "FR traction"))
    # an ODrive block over a CANopen node's RPDO1
    with pytest.raises(IdPlanError, match=r"0x201 is used by both .*RPDO1 and .*ODrive node 16"):
        check(canopen_node_ids(1, "a") + odrive_ids(16, "b"))


def test_a_plan_that_shares_the_bus() -> None:
    uses = [IdUse(m.frame_id, f"DBC {m.name}") for m in Codec().db.messages]
    uses += canopen_network_ids()
    for n in range(1, 9):
        uses += canopen_node_ids(n, f"axis {n}")
    for n in (0x11, 0x12, 0x13, 0x14):  # blocks 0x220-0x29F minus... checked below
        uses += odrive_ids(n, f"odrive {n}")
    with pytest.raises(IdPlanError, match="0x281 is used by both axis 1"):
        check(uses)  # node 0x14's block 0x280-0x29F holds TPDO2 of nodes 1-8
    ok = [u for u in uses if "odrive 20" not in u.user]
    owner = check(ok)
    assert owner[0x101] == "DBC WheelCmd_FL" and owner[0x000] == "CANopen master NMT"
    assert len(owner) == 12 + 3 + 8 * 12 + 3 * 32
