"""The E2E profile 2 alive counter, exactly (found by mutation testing, issue 16).

Specification (AUTOSAR E2E profile 2, as :mod:`hilbridge.codec.e2e` documents it): a 4-bit
counter 0..15; step 1 normal, 2..max_delta_counter accepted with ``lost = step - 1``, 0
repeated, larger stale (the receiver does not move), unless it continues the previous stale
frame (resynchronised with ``lost = 0``); only an accepted frame advances the receiver.
"""

from __future__ import annotations

import pytest

from hilbridge.codec.e2e import CounterReceiver, CounterSender
from hilbridge.core.validators import ParameterError

FID = 0x110


def test_the_sender_takes_every_counter_0_to_15_and_names_what_is_wrong() -> None:
    tx = CounterSender()
    assert [tx.next(FID, c) for c in range(16)] == list(range(16))
    assert tx.next(FID) == 0  # a given counter does not advance the sender's own
    with pytest.raises(ValueError, match=r"^counter: must be in 0\.\.15, got 16$"):
        tx.next(FID, 16)
    with pytest.raises(ValueError, match=r"^counter: must be in 0\.\.15, got -1$"):
        tx.next(FID, -1)
    with pytest.raises(TypeError, match=r"^counter: must be an int, got float$"):
        tx.next(FID, 1.0)  # type: ignore[arg-type]


def test_the_receiver_answers_exactly() -> None:
    rx = CounterReceiver(max_delta_counter=7)
    assert rx.check(FID, 5) == (None, 0) and rx.last(FID) is None  # first frame: anything
    rx.accept(FID, 5)
    assert rx.last(FID) == 5
    assert rx.check(FID, 5) == ("counter_repeated", 0)
    assert rx.check(FID, 6) == (None, 0)
    assert rx.check(FID, 12) == (None, 6)  # step 7: 6 lost
    assert rx.check(FID, 13) == ("counter_stale", 8)
    assert rx.check(FID, 14) == (None, 0)  # continues the stale 13: resynchronised, loss unknown
    assert rx.last(FID) == 5  # checks alone never move the receiver


def test_an_accepted_frame_forgets_the_pending_stale_one() -> None:
    rx = CounterReceiver(max_delta_counter=7)
    rx.accept(FID, 0)
    assert rx.check(FID, 10)[0] == "counter_stale"  # a lone old frame
    assert rx.check(FID, 1) == (None, 0)
    rx.accept(FID, 1)
    # 11 follows the stale 10, but that one is forgotten: from 1 it is a step of 10
    assert rx.check(FID, 11) == ("counter_stale", 10)
    assert rx.check(0x101, 3) == (None, 0)  # another message has its own history


@pytest.mark.parametrize("n", [1, 15])
def test_max_delta_counter_is_1_to_15(n: int) -> None:
    assert CounterReceiver(n).max_delta_counter == n


@pytest.mark.parametrize("n", [0, 16])
def test_max_delta_counter_outside_1_to_15_names_the_field(n: int) -> None:
    with pytest.raises(ParameterError) as err:
        CounterReceiver(n)
    assert err.value.field == "max_delta_counter"
    assert str(err.value) == f"max_delta_counter: must be in 1..15, got {n}"
