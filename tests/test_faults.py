"""Fault-injection wrapper: each primitive, seeded and deterministic; scripts; CLI flags."""

from __future__ import annotations

import errno
import itertools
import json
import math

import can
import pytest

from hilbridge.codec import Codec, PositionFrame, Rejection
from hilbridge.core.params import ParameterError
from hilbridge.faults import (
    CAN_ERR_BUSOFF,
    Babbler,
    FaultRule,
    FaultScript,
    FaultyBus,
    frame_rate_capacity,
    load_script,
    parse_fault_flag,
    run_proxy,
)
from hilbridge.timing import ManualClock
from hilbridge.transport import classify_can_error

_channels = itertools.count()


def run_positions(
    rules: list[FaultRule], n: int = 100, seed: int = 3, period: float = 0.01
) -> tuple[list[object], FaultyBus, Codec]:
    """Send n position frames through a FaultyBus on the receive side; decode all."""
    channel = f"faults-run-{next(_channels)}"
    tx = can.Bus(interface="virtual", channel=channel)
    rx = can.Bus(interface="virtual", channel=channel)
    clock = ManualClock()
    faulty = FaultyBus(rx, FaultScript(tuple(rules), seed=seed), clock=clock)
    enc, dec = Codec(), Codec()
    out: list[object] = []
    try:
        for k in range(n):
            clock.t = k * period
            tx.send(enc.encode(PositionFrame(x=k * 0.001, y=1.0)).message)
            while (msg := faulty.recv(0)) is not None:
                out.append(dec.decode(msg))
        clock.t = n * period + 10.0  # release anything still held
        while (msg := faulty.recv(0)) is not None:
            out.append(dec.decode(msg))
    finally:
        tx.shutdown()
        faulty.shutdown()
    return out, faulty, dec


def accepted(out: list[object]) -> list[PositionFrame]:
    return [f for f in out if isinstance(f, PositionFrame)]


def test_no_faults_is_transparent() -> None:
    out, faulty, dec = run_positions([])
    assert len(accepted(out)) == 100 and not dec.rejections and not faulty.injected


def test_drop_random_detected_by_counter() -> None:
    out, faulty, dec = run_positions([FaultRule("drop", p=0.2)])
    dropped = faulty.injected["drop"]
    assert 5 < dropped < 40
    assert len(accepted(out)) == 100 - dropped
    # every dropped frame shows up as lost on the next accepted one (none after the last)
    trailing = 99 - round(accepted(out)[-1].x * 1000)
    assert not dec.rejections
    assert dec.lost_frames == dropped - trailing


def test_seeded_and_deterministic() -> None:
    rules = [FaultRule("drop", p=0.3), FaultRule("bitflip", p=0.3)]
    a, fa, _ = run_positions(rules, seed=11)
    b, fb, _ = run_positions(rules, seed=11)
    c, fc, _ = run_positions(rules, seed=12)
    assert a == b and fa.injected == fb.injected
    assert a != c


def test_rules_have_independent_streams() -> None:
    drops_alone = run_positions([FaultRule("drop", p=0.3)], seed=5)[1].injected["drop"]
    with_other = run_positions(
        [FaultRule("drop", p=0.3), FaultRule("duplicate", p=0.5, ids=frozenset({0x7FF}))], seed=5
    )[1].injected["drop"]
    assert drops_alone == with_other


def test_burst() -> None:
    out, faulty, dec = run_positions([FaultRule("burst", p=0.05, length=4)], n=400)
    assert faulty.injected["burst"] >= 8
    # back-to-back bursts of 8+ frames exceed the counter's reach: "counter_stale"
    assert len(accepted(out)) + sum(dec.rejections.values()) == 400 - faulty.injected["burst"]
    assert dec.skipped >= 2


@pytest.mark.parametrize("bits", [1, 2, 3])
def test_bitflip_every_corrupted_frame_rejected(bits: int) -> None:
    out, faulty, dec = run_positions([FaultRule("bitflip", p=0.3, length=bits)], n=300)
    assert faulty.injected["bitflip"] > 50
    # a 1-bit error is always caught by CRC-8H2F; with more bits a corrupted counter can also
    # land on "counter_*": either way the corrupted frame is rejected
    assert sum(dec.rejections.values()) == faulty.injected["bitflip"]
    if bits == 1:
        assert dec.rejections["crc"] == faulty.injected["bitflip"]


def test_duplicate_rejected_as_repeated() -> None:
    out, faulty, dec = run_positions([FaultRule("duplicate", p=0.2)])
    assert faulty.injected["duplicate"] > 5
    assert dec.rejections == {"counter_repeated": faulty.injected["duplicate"]}
    assert len(accepted(out)) == 100


def test_reorder_caught_by_counter() -> None:
    out, faulty, dec = run_positions([FaultRule("reorder", p=0.2)])
    assert faulty.injected["reorder"] > 5
    assert len(out) == 100  # nothing lost, only reordered
    assert dec.rejections["counter_stale"] > 0


def test_delay_and_jitter() -> None:
    out, faulty, dec = run_positions([FaultRule("delay", delay=0.02)], n=50)
    assert faulty.injected["delay"] == 50 and len(accepted(out)) == 50  # fixed delay: in order
    out, faulty, dec = run_positions([FaultRule("delay", delay=0.0, jitter=0.05)], n=200)
    assert len(out) == 200
    assert dec.rejections["counter_stale"] > 0  # jitter larger than a period reorders


def test_delay_holds_until_due() -> None:
    channel = f"faults-delay-{next(_channels)}"
    tx = can.Bus(interface="virtual", channel=channel)
    rx = can.Bus(interface="virtual", channel=channel)
    clock = ManualClock()
    faulty = FaultyBus(rx, [FaultRule("delay", delay=0.05)], clock=clock)
    try:
        tx.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        assert faulty.recv(0.01) is None and faulty.pending == 1
        clock.t = 0.049
        assert faulty.recv(0) is None
        clock.t = 0.05
        msg = faulty.recv(0)
        assert msg is not None and msg.data == b"\x01" and faulty.pending == 0
    finally:
        tx.shutdown()
        faulty.shutdown()


def test_freeze_repeats_payload() -> None:
    out, faulty, dec = run_positions([FaultRule("freeze", start=0.2, stop=0.4)])
    assert faulty.injected["freeze"] == 19
    assert dec.rejections["counter_repeated"] == 19


def test_freeze_fresh_passes_e2e() -> None:
    out, faulty, dec = run_positions([FaultRule("freeze_fresh", start=0.2, stop=0.4)])
    assert faulty.injected["freeze_fresh"] == 19
    assert not dec.rejections  # E2E cannot see it
    xs = [f.x for f in accepted(out)]
    assert xs[20:40] == [pytest.approx(0.020)] * 20
    assert xs[40] == pytest.approx(0.040)


def test_jump_offsets_position_with_valid_e2e() -> None:
    out, faulty, dec = run_positions([FaultRule("jump", dx=0.5, dy=-0.25, start=0.5, stop=0.6)])
    assert faulty.injected["jump"] == 10 and not dec.rejections
    frames = accepted(out)
    assert frames[50].x == pytest.approx(0.050 + 0.5) and frames[50].y == pytest.approx(0.75)
    assert frames[60].x == pytest.approx(0.060) and frames[49].x == pytest.approx(0.049)


def test_ids_filter() -> None:
    out, faulty, _ = run_positions([FaultRule("drop", p=1.0, ids=frozenset({0x123}))])
    assert not faulty.injected and len(accepted(out)) == 100


def test_babble_rate_and_no_backlog() -> None:
    out, faulty, dec = run_positions([FaultRule("babble", rate=2000.0, stop=0.5)], n=100)
    # 0.5 s at 2000/s, polled every 10 ms: at most 10 ms worth per poll is delivered
    assert 900 <= faulty.injected["babble"] <= 1001
    assert dec.rejections == {"unknown_id": faulty.injected["babble"]}
    assert len(accepted(out)) == 100
    assert frame_rate_capacity(500_000) == pytest.approx(500_000 / 124)


def test_error_passive() -> None:
    out, faulty, dec = run_positions([FaultRule("error_passive", rate=100.0)], n=20)
    assert faulty.injected["error_passive"] >= 19
    assert dec.rejections["error_frame"] == faulty.injected["error_passive"]
    assert faulty.state is not can.BusState.ACTIVE


def test_bus_off(pair: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = pair
    clock = ManualClock()
    faulty = FaultyBus(
        b,
        [FaultRule("bus_off", start=1.0, stop=2.0, direction="both")],
        clock=clock,
        own_inner=False,
    )
    try:
        msg = can.Message(arbitration_id=0x10, data=b"\x00", is_extended_id=False)
        faulty.send(msg)
        assert a.recv(0.1) is not None
        clock.t = 1.5
        assert faulty.state is can.BusState.ERROR
        with pytest.raises(can.CanOperationError) as err:
            faulty.send(msg)
        assert classify_can_error(err.value, faulty) == "bus_off"
        a.send(msg)
        first = faulty.recv(0.05)
        assert first is not None and first.is_error_frame
        assert first.arbitration_id == CAN_ERR_BUSOFF
        assert faulty.recv(0.05) is None  # nothing received during bus-off
        clock.t = 2.0
        assert faulty.state is can.BusState.ACTIVE
        faulty.send(msg)
        a.send(msg)
        assert faulty.recv(0.1) is not None
    finally:
        faulty.shutdown()


def test_tx_full_and_interface_down(pair: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = pair
    clock = ManualClock()
    faulty = FaultyBus(
        b,
        [FaultRule("tx_full", p=1.0, stop=1.0), FaultRule("interface_down", start=1.0, stop=2.0)],
        clock=clock,
        own_inner=False,
    )
    msg = can.Message(arbitration_id=0x10, data=b"\x00", is_extended_id=False)
    try:
        with pytest.raises(can.CanOperationError) as err:
            faulty.send(msg)
        assert err.value.error_code == errno.ENOBUFS
        assert classify_can_error(err.value) == "tx_full"
        clock.t = 1.0
        with pytest.raises(can.CanOperationError) as err:
            faulty.recv(0)
        assert classify_can_error(err.value) == "interface_down"
        clock.t = 2.0
        faulty.send(msg)
        assert a.recv(0.1) is not None
    finally:
        faulty.shutdown()
    assert not b._is_shutdown  # own_inner=False leaves the inner bus to its owner


def test_tx_direction_faults(pair: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = pair
    clock = ManualClock()
    faulty = FaultyBus(
        b, [FaultRule("delay", delay=0.1, direction="tx")], clock=clock, own_inner=False
    )
    try:
        faulty.send(can.Message(arbitration_id=0x10, data=b"\x07", is_extended_id=False))
        assert a.recv(0.02) is None
        clock.t = 0.1
        assert faulty.flush_pending() == 1
        got = a.recv(0.1)
        assert got is not None and got.data == b"\x07"
    finally:
        faulty.shutdown()


def test_shutdown_shuts_inner() -> None:
    inner = can.Bus(interface="virtual", channel=f"faults-own-{next(_channels)}")
    faulty = FaultyBus(inner, [])
    faulty.shutdown()
    assert inner._is_shutdown and faulty._is_shutdown


def test_babbler_bounded(pair: tuple[can.BusABC, can.BusABC]) -> None:
    a, b = pair
    babbler = Babbler(a, arbitration_id=0x000, rate=1000.0)
    for k in range(11):
        babbler.step(k * 0.01)
    assert babbler.sent == 101
    babbler.step(10.0)  # fell far behind: no catch-up burst
    assert babbler.sent == 111 and babbler.skipped > 9000
    n = 0
    while b.recv(0) is not None:
        n += 1
    assert n == babbler.sent


def test_proxy_both_directions(pair: tuple[can.BusABC, can.BusABC]) -> None:
    import threading

    left_node, left_proxy = pair
    channel = f"faults-right-{next(_channels)}"
    right_proxy = can.Bus(interface="virtual", channel=channel)
    right_node = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    result: dict[str, object] = {}

    def proxy() -> None:
        result["r"] = run_proxy(
            left_proxy,
            right_proxy,
            FaultScript((FaultRule("drop", p=1.0, ids=frozenset({0x200})),)),
            FaultScript(()),
            stop,
        )

    thread = threading.Thread(target=proxy)
    thread.start()
    try:
        for i in range(5):
            left_node.send(can.Message(arbitration_id=0x100, data=bytes([i]), is_extended_id=False))
            left_node.send(can.Message(arbitration_id=0x200, data=bytes([i]), is_extended_id=False))
            right_node.send(
                can.Message(arbitration_id=0x300, data=bytes([i]), is_extended_id=False)
            )
        got_right = [right_node.recv(1.0) for _ in range(5)]
        got_left = [left_node.recv(1.0) for _ in range(5)]
        assert [m.arbitration_id for m in got_right if m] == [0x100] * 5
        assert [m.data[0] for m in got_left if m] == list(range(5))
        assert right_node.recv(0.05) is None  # 0x200 dropped
    finally:
        stop.set()
        thread.join(5)
        right_proxy.shutdown()
        right_node.shutdown()
    proxy = result["r"]
    assert proxy.stats.forwarded == {"a->b": 5, "b->a": 5}  # type: ignore[attr-defined]
    assert proxy.injected() == {"a->b": {"drop": 5}, "b->a": {}}  # type: ignore[attr-defined]


def test_parse_flags() -> None:
    r = parse_fault_flag("drop", "0x110:0.1@2-5")
    assert (r.kind, r.ids, r.p, r.start, r.stop) == ("drop", frozenset({0x110}), 0.1, 2.0, 5.0)
    r = parse_fault_flag("delay", "*:20:5")
    assert r.ids is None and r.delay == pytest.approx(0.02) and r.jitter == pytest.approx(0.005)
    r = parse_fault_flag("burst", "272:0.02:5@1-")
    assert r.length == 5 and r.stop == math.inf and r.start == 1.0
    r = parse_fault_flag("bus_off", "@1-2")
    assert r.kind == "bus_off" and (r.start, r.stop) == (1.0, 2.0)
    r = parse_fault_flag("jump", "0x110:0.5:-0.5")
    assert (r.dx, r.dy) == (0.5, -0.5)


@pytest.mark.parametrize(
    ("kind", "text", "field"),
    [
        ("drop", "0x110:1.5", "fault.p"),
        ("drop", "zz:0.1", "fault.ids"),
        ("drop", "", "fault.drop"),
        ("burst", "0x110:0.1:2.5", "fault.length"),
        ("drop", "0x110:0.1:3", "fault.drop"),
        ("drop", "0x110:0.1@5-2", "fault.stop"),
        ("delay", "*:-3", "fault.delay"),
        ("drop", "0x110:abc", "fault.p"),
        ("nonsense", "1", "fault.kind"),
    ],
)
def test_parse_flag_errors(kind: str, text: str, field: str) -> None:
    with pytest.raises(ParameterError) as err:
        parse_fault_flag(kind, text)
    assert err.value.field == field


def test_load_script_toml_and_json(tmp_path) -> None:  # type: ignore[no-untyped-def]
    toml = tmp_path / "f.toml"
    toml.write_text(
        'seed = 7\n[[fault]]\nkind = "drop"\nids = [0x110]\np = 0.1\nstart = 2.0\nstop = 5.0\n'
        '[[fault]]\nkind = "bus_off"\nstart = 6.0\nstop = 7.0\ndirection = "both"\n'
    )
    script = load_script(toml)
    assert script.seed == 7 and len(script.rules) == 2
    assert script.rules[0].ids == frozenset({0x110}) and script.rules[1].direction == "both"
    js = tmp_path / "f.json"
    js.write_text(json.dumps({"fault": [{"kind": "bitflip", "id": "0x110", "p": 0.5}]}))
    assert load_script(js).rules[0].ids == frozenset({0x110})
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"fault": [{"kind": "drop", "p": 2}]}))
    with pytest.raises(ParameterError, match=r"^fault\[0\]\.p:"):
        load_script(bad)
    bad.write_text(json.dumps({"fault": [{"kind": "drop", "probability": 2}]}))
    with pytest.raises(ParameterError, match=r"^fault\[0\]\.probability:"):
        load_script(bad)
    bad.write_text("{not json")
    with pytest.raises(ParameterError, match=r"^faults\.script:"):
        load_script(bad)
    with pytest.raises(ParameterError, match=r"^faults\.script:"):
        load_script(tmp_path / "missing.toml")


def test_rejection_type_is_codec_rejection() -> None:
    out, _, _ = run_positions([FaultRule("bitflip", p=1.0)], n=3)
    assert len(out) == 3  # all() of nothing would pass
    assert all(isinstance(r, Rejection) and r.reason == "crc" for r in out)
