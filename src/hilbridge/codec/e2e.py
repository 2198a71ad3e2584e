"""AUTOSAR E2E profile 2: the CRC-8H2F in byte 0 and the 4-bit alive counter in byte 1.

A protected message carries in byte 0 the CRC-8H2F (polynomial 0x2F) of bytes 1..DLC-1
followed by its data ID, and an alive counter in the low nibble of byte 1
(:func:`cantools.autosar.end_to_end.compute_profile2_crc`). The data ID of a message is the
DBC attribute ``HilE2EDataID`` (``HilE2EProfile = "P02"`` marks it protected), since the DBC
format carries no AUTOSAR E2E properties cantools could read itself.

cantools' CRC goes through ``crccheck``, pure Python (about 6 us a frame). When the compiled
``fastcrc`` package is installed, :func:`profile2_crc` computes the same CRC-8H2F with it
(about 0.1 us) after checking that it agrees with cantools on a set of payloads.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from cantools.autosar.end_to_end import compute_profile2_crc

from hilbridge.core.params import ParameterError

_fast_crc8: Callable[[bytes], int] | None
try:  # optional compiled CRC-8H2F (same polynomial/init/xorout as crccheck.Crc8Autosar)
    from fastcrc.crc8 import autosar as _fast_crc8
except ImportError:  # pragma: no cover - depends on the environment
    _fast_crc8 = None

__all__ = [
    "COUNTER_MODULO",
    "DEFAULT_MAX_DELTA_COUNTER",
    "CounterReceiver",
    "CounterSender",
    "cantools_crc",
    "fast_crc",
    "profile2_crcs",
    "protect",
]

#: E2E profile 2 alive counter: 4 bits.
COUNTER_MODULO = 16
#: Largest accepted counter step (1 = no frame lost). A larger step is "counter_stale": with a
#: 4-bit counter a step of 8..15 is more likely an old (delayed/replayed) frame than 7+ lost
#: ones, and by then the controller's safety monitor has stopped the robot anyway.
DEFAULT_MAX_DELTA_COUNTER = 7

Crc = Callable[[bytes], int]


def cantools_crc(data_id: int) -> Crc:
    """Profile 2 CRC of a payload through cantools (``crccheck``, pure Python)."""

    def crc(payload: bytes) -> int:
        value = compute_profile2_crc(payload, data_id)
        assert value is not None  # protected payloads have >= 2 bytes
        return value

    return crc


def fast_crc(data_id: int) -> Crc | None:
    """The same CRC with ``fastcrc`` if installed and it agrees with cantools, else None."""
    if _fast_crc8 is None:
        return None
    fast = _fast_crc8
    suffix = bytes((data_id,))

    def crc(payload: bytes) -> int:
        # profile 2: CRC over bytes 1..n-1, then the data ID byte
        return int(fast(payload[1:] + suffix))

    reference = cantools_crc(data_id)
    probes = [bytes(8), b"\xff" * 8, bytes(range(8)), b"\x00\x12\x34\x56\x78\x9a", b"\x00\x0f"]
    probes += [bytes((k * 37 + j * 11) & 0xFF for j in range(8)) for k in range(16)]
    if all(crc(p) == reference(p) for p in probes):
        return crc
    return None  # pragma: no cover - a fastcrc that disagrees is not used


def profile2_crcs(data_ids: Iterable[int]) -> tuple[dict[int, Crc], str]:
    """The profile 2 CRC function of each data ID, all from one backend, and its name.

    ``"fastcrc"`` when it is installed and agrees with cantools for every data ID, else
    ``"cantools"``. A CRC function takes the whole payload and returns the CRC byte 0 must
    carry (it ignores byte 0 itself).
    """
    ids = set(data_ids)
    fast = {i: fast_crc(i) for i in ids}
    if all(f is not None for f in fast.values()):
        return {i: f for i, f in fast.items() if f is not None}, "fastcrc"
    return {i: cantools_crc(i) for i in ids}, "cantools"


def protect(raw: bytes, crc: Crc) -> bytearray:
    """``raw`` (packed with CRC 0 and its counter) with the CRC written into byte 0."""
    payload = bytearray(raw)
    payload[0] = crc(raw)
    return payload


class CounterSender:
    """The alive counter of each protected message a node sends (+1 mod 16 per frame)."""

    def __init__(self) -> None:
        self._next: dict[int, int] = {}
        #: The next counter of each frame ID (read and advanced in place by the codec's
        #: wheel-command fast path; cleared, never replaced, by :meth:`reset`).
        self.counters = self._next

    def next(self, frame_id: int, counter: int | None = None) -> int:
        """The counter of the next frame of ``frame_id``: its own (advanced), or ``counter``.

        ``counter`` 0..15 sends that value instead, without advancing the sender's own
        (re-encoding a frame as its sender would have sent it).

        Raises
        ------
        TypeError, ValueError
            ``counter`` is not an int in 0..15 (a programming error).
        """
        if counter is None:
            c = self._next.get(frame_id, 0)
            self._next[frame_id] = (c + 1) % COUNTER_MODULO
            return c
        if isinstance(counter, bool) or not isinstance(counter, int):
            raise TypeError(f"counter: must be an int, got {type(counter).__name__}")
        if not 0 <= counter < COUNTER_MODULO:
            raise ValueError(f"counter: must be in 0..{COUNTER_MODULO - 1}, got {counter}")
        return counter

    def reset(self) -> None:
        """Start every message's counter at 0 again."""
        self._next.clear()


class CounterReceiver:
    """The receiver's counter-step check, per message.

    A step of 1 is normal; 2..``max_delta_counter`` is accepted with ``lost = step - 1``; 0 is
    ``counter_repeated``; a larger step is ``counter_stale`` and does not move the receiver
    (a lone delayed or replayed frame is harmless), unless the frame continues the sequence of
    the previous stale frame (sender restart, long outage): then the receiver resynchronises
    and accepts it with ``lost = 0`` (the true loss is unknown).

    Parameters
    ----------
    max_delta_counter : int
        Largest accepted step, 1..15 (:data:`DEFAULT_MAX_DELTA_COUNTER`).
    """

    def __init__(self, max_delta_counter: int = DEFAULT_MAX_DELTA_COUNTER) -> None:
        if not 1 <= max_delta_counter < COUNTER_MODULO:
            raise ParameterError(
                "max_delta_counter", f"must be in 1..{COUNTER_MODULO - 1}, got {max_delta_counter}"
            )
        self.max_delta_counter = max_delta_counter
        self._last: dict[int, int] = {}
        self._pending: dict[int, int] = {}  # counter of the last "counter_stale" frame
        #: The last accepted counter of each frame ID (read by the codec's position fast
        #: path; cleared, never replaced, by :meth:`reset`).
        self.counters = self._last

    def check(self, frame_id: int, counter: int) -> tuple[str | None, int]:
        """Judge the counter of a frame whose CRC is right; the receiver does not move yet.

        Returns
        -------
        tuple
            ``(None, lost)`` when acceptable, else ``(reason, step)`` with reason
            ``"counter_repeated"`` or ``"counter_stale"``.
        """
        last = self._last.get(frame_id)
        if last is None:
            return None, 0
        step = (counter - last) % COUNTER_MODULO
        if step == 0:
            return "counter_repeated", 0
        if step <= self.max_delta_counter:
            return None, step - 1
        pending = self._pending.get(frame_id)
        if pending is not None and (counter - pending) % COUNTER_MODULO == 1:
            return None, 0  # resynchronised: the sender restarted, or a long outage
        self._pending[frame_id] = counter
        return "counter_stale", step

    def accept(self, frame_id: int, counter: int) -> None:
        """Advance the receiver: only an accepted frame does, so a rejected one counts as lost."""
        self._last[frame_id] = counter
        self._pending.pop(frame_id, None)

    def last(self, frame_id: int) -> int | None:
        """The counter of the last accepted frame of ``frame_id``, None before the first."""
        return self._last.get(frame_id)

    def reset(self) -> None:
        """Forget every message's history."""
        self._last.clear()
        self._pending.clear()
