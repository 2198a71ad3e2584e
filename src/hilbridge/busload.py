"""Worst-case CAN bus load of the hilbridge message set (pure computation, no CAN, no I/O).

Frame length with worst-case bit stuffing, classic CAN, from Davis, Burns, Bril, Lukkien
(2007), "Controller Area Network (CAN) schedulability analysis: refuted, revisited and
revised", Real-Time Systems 35(3), eq. (15):

    C = g + 8 s + 13 + floor((g + 8 s - 1) / 4)   bits

with ``s`` the payload bytes and ``g = 34`` for an 11-bit identifier (``54`` for 29 bits):
``g`` is the number of bits subject to stuffing besides the payload (SOF, ID, control, CRC),
13 the bits that are not (CRC delimiter, ACK, EOF and the 3-bit interframe space). For a
standard 8-byte frame this gives the familiar 135 bits.

The input is a sequence of :class:`hilbridge.codec.MessageInfo` (or anything with the same
attributes), which :meth:`hilbridge.codec.Codec.message_info` builds from the DBC.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass
from typing import Any, Protocol

__all__ = [
    "BusLoad",
    "MessageLoad",
    "MessageTiming",
    "bus_load",
    "frame_bits_worst_case",
    "message_period",
]

#: Rate at which the DBC's ``GenMsgCycleTime`` values are given (Hz).
REFERENCE_RATE_HZ = 100.0


class MessageTiming(Protocol):
    """What the bus-load computation needs of a message description."""

    @property
    def name(self) -> str: ...
    @property
    def frame_id(self) -> int: ...
    @property
    def dlc(self) -> int: ...
    @property
    def cycle_time_ms(self) -> int: ...
    @property
    def tick_divider(self) -> int: ...
    @property
    def extended(self) -> bool: ...


def frame_bits_worst_case(dlc: int, extended: bool = False) -> int:
    """Worst-case length of a classic CAN data frame, bit stuffing included (Davis 2007, (15)).

    Parameters
    ----------
    dlc : int
        Payload length, 0..8 bytes.
    extended : bool
        29-bit identifier (else 11-bit).

    Returns
    -------
    int
        Bits on the wire, interframe space included.
    """
    if not 0 <= dlc <= 8:
        raise ValueError(f"dlc: must be 0..8 for classic CAN, got {dlc}")
    g = 54 if extended else 34
    return g + 8 * dlc + 13 + (g + 8 * dlc - 1) // 4


def message_period(msg: MessageTiming, rate_hz: float = REFERENCE_RATE_HZ) -> float | None:
    """Transmission period (s) of ``msg`` with the controller/sensor at ``rate_hz``.

    A message with ``tick_divider = N > 0`` is sent every N ticks (period ``N / rate_hz``);
    one with ``tick_divider = 0`` has the fixed period ``cycle_time_ms``. None: not cyclic.
    """
    if not (rate_hz > 0 and rate_hz < float("inf")):
        raise ValueError(f"rate_hz: must be a positive finite number, got {rate_hz}")
    if msg.tick_divider > 0:
        return msg.tick_divider / rate_hz
    if msg.cycle_time_ms > 0:
        return msg.cycle_time_ms / 1000.0
    return None


@dataclass(frozen=True)
class MessageLoad:
    """One row of the budget: ``bits`` per frame, ``period`` (s), ``bits_per_s``, ``load``."""

    name: str
    frame_id: int
    dlc: int
    period: float | None
    bits: int
    bits_per_s: float
    load: float


@dataclass(frozen=True)
class BusLoad:
    """Total worst-case load (fraction of the bit rate) and the per-message rows."""

    bitrate: int
    rate_hz: float
    load: float
    bits_per_s: float
    messages: tuple[MessageLoad, ...]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form: ``load``, ``bits_per_s``, ``bitrate``, ``rate_hz``, ``messages``."""
        return {
            "bitrate": self.bitrate,
            "rate_hz": self.rate_hz,
            "load": self.load,
            "bits_per_s": self.bits_per_s,
            "messages": [asdict(m) for m in self.messages],
        }


def bus_load(
    messages: Iterable[MessageTiming],
    bitrate: int = 500_000,
    rate_hz: float = REFERENCE_RATE_HZ,
) -> BusLoad:
    """Worst-case bus load of cyclic ``messages`` at ``bitrate`` (bit/s), ticks at ``rate_hz``.

    Non-cyclic messages (no period) are listed with zero load.

    Raises
    ------
    ValueError
        ``bitrate`` or ``rate_hz`` is not positive, or a message is not classic CAN (the
        message is named).
    """
    if not bitrate > 0:
        raise ValueError(f"bitrate: must be > 0, got {bitrate}")
    rows = []
    total = 0.0
    for m in sorted(messages, key=lambda m: m.frame_id):
        try:
            bits = frame_bits_worst_case(m.dlc, m.extended)
        except ValueError as exc:
            raise ValueError(f"{m.name} (ID 0x{m.frame_id:X}): {exc}") from None
        period = message_period(m, rate_hz)
        bps = bits / period if period else 0.0
        total += bps
        rows.append(MessageLoad(m.name, m.frame_id, m.dlc, period, bits, bps, bps / bitrate))
    return BusLoad(bitrate, float(rate_hz), total / bitrate, total, tuple(rows))


def format_table(result: BusLoad) -> str:
    """Plain-text table of a :class:`BusLoad`: columns as wide as their widest value.

    A total load above 100 % ends with a line saying the bus cannot carry it.
    """
    header = ("ID", "message", "DLC", "period ms", "bits", "bit/s", "load %")
    rows = [
        (
            f"0x{r.frame_id:03X}",
            r.name,
            str(r.dlc),
            f"{r.period * 1000:.3g}" if r.period else "-",
            str(r.bits),
            f"{r.bits_per_s:.0f}",
            f"{100 * r.load:.2f}",
        )
        for r in result.messages
    ]
    rows.append(("", "total", "", "", "", f"{result.bits_per_s:.0f}", f"{100 * result.load:.2f}"))
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]

    def line(row: tuple[str, ...]) -> str:
        cells = [
            cell.ljust(w) if i == 1 else cell.rjust(w)
            for i, (cell, w) in enumerate(zip(row, widths, strict=True))
        ]
        return "  ".join(cells).rstrip()

    lines = [line(header), *(line(row) for row in rows)]
    lines.append(
        f"worst-case load {100 * result.load:.1f} % of {result.bitrate} bit/s "
        f"(ticks at {result.rate_hz:g} Hz, worst-case bit stuffing, Davis et al. 2007)"
    )
    if result.load > 1.0:
        lines.append(
            f"overloaded: the messages need {result.bits_per_s:.0f} bit/s, "
            f"{result.load:.1f} times what a {result.bitrate} bit/s bus carries"
        )
    return "\n".join(lines)
