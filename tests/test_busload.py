"""Worst-case bus load (Davis et al. 2007 frame lengths)."""

from __future__ import annotations

import pytest

from hilbridge.busload import bus_load, format_table, frame_bits_worst_case, message_period
from hilbridge.codec import Codec, MessageInfo


def test_frame_bits_known_values() -> None:
    # 8-byte frames: 135 bits (11-bit ID) and 160 bits (29-bit ID), the textbook figures
    assert frame_bits_worst_case(8) == 135
    assert frame_bits_worst_case(8, extended=True) == 160
    assert frame_bits_worst_case(0) == 47 + (34 - 1) // 4
    for n in range(9):
        assert frame_bits_worst_case(n) == 47 + 8 * n + (34 + 8 * n - 1) // 4
    with pytest.raises(ValueError, match="dlc"):
        frame_bits_worst_case(9)


def info(divider: int, cycle_ms: int, dlc: int = 8) -> MessageInfo:
    return MessageInfo("M", 0x100, dlc, cycle_ms, divider, False, None, ())


def test_period_scaling() -> None:
    assert message_period(info(1, 10), 100.0) == pytest.approx(0.01)
    assert message_period(info(1, 10), 200.0) == pytest.approx(0.005)
    assert message_period(info(2, 20), 50.0) == pytest.approx(0.04)
    assert message_period(info(0, 100), 400.0) == pytest.approx(0.1)  # fixed heartbeats
    assert message_period(info(0, 0)) is None
    with pytest.raises(ValueError, match="rate_hz"):
        message_period(info(1, 10), 0.0)


def test_single_message_load() -> None:
    r = bus_load([info(1, 10)], bitrate=500_000, rate_hz=100.0)
    assert r.load == pytest.approx(135 * 100 / 500_000)


def test_hilbridge_budget_at_500k_and_250k() -> None:
    msgs = Codec().message_info()
    r500 = bus_load(msgs, 500_000, 100.0)
    r250 = bus_load(msgs, 250_000, 100.0)
    assert r500.load <= 0.30
    assert r250.load == pytest.approx(2 * r500.load)
    assert sum(m.load for m in r500.messages) == pytest.approx(r500.load)
    assert bus_load(msgs, 500_000, 200.0).load > r500.load


def test_table_columns_stay_apart_and_overload_is_said() -> None:
    """Issue 13: at 1e6 Hz the columns ran together ("872501500174500.30")."""
    infos = Codec().message_info()
    for rate, bitrate in ((100.0, 500_000), (1e5, 125_000), (1e6, 10_000)):
        result = bus_load(infos, bitrate=bitrate, rate_hz=rate)
        lines = format_table(result).splitlines()
        rows = lines[1 : 1 + len(infos)]
        for row, info in zip(rows, infos, strict=True):
            cells = row.split()
            assert cells[0] == f"0x{info.frame_id:03X}" and cells[1] == info.name
            assert float(cells[-1]) == pytest.approx(
                100 * next(m.load for m in result.messages if m.frame_id == info.frame_id),
                abs=0.01,
            )
        total = lines[1 + len(infos)].split()
        assert total[0] == "total" and float(total[-1]) == pytest.approx(
            100 * result.load, abs=0.01
        )
        assert float(total[-2]) == pytest.approx(result.bits_per_s, abs=1)
        assert ("overloaded" in lines[-1]) == (result.load > 1.0)
