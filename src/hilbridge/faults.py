"""Fault injection: a python-can bus wrapper that drops, delays, corrupts... frames.

:class:`FaultyBus` wraps any :class:`can.BusABC` and applies a seeded, scriptable list of
:class:`FaultRule` to the frames it receives (``direction="rx"``, the default) and/or sends
(``"tx"``). Each rule names the IDs it applies to and an active window in seconds since the
wrapper was created (on its ``clock``: :func:`time.monotonic` in real time, the simulated
time in lockstep). Every rule has its own random stream derived from the script's seed, so a
run is reproducible and adding a rule does not change what the others do.

Fault kinds (what is injected; what catches it):

============== ============================================= ================================
kind           effect                                        caught by
============== ============================================= ================================
drop           drop with probability ``p``                   E2E counter step (``lost``)
burst          with probability ``p`` drop ``length`` frames  E2E counter step / staleness
delay          hold ``delay + U(0, jitter)`` s               staleness (late frames)
duplicate      deliver twice (probability ``p``)             ``counter_repeated``
reorder        swap with the next frame (probability ``p``)  ``counter_stale``/``repeated``
bitflip        flip ``length`` random bits (probability p)   E2E CRC (``crc``)
freeze         repeat the first payload seen in the window   ``counter_repeated``
freeze_fresh   keep the first position, fresh counter + CRC  plausibility (``frozen``)
jump           add (``dx``, ``dy``) m, fresh counter + CRC   plausibility (``jump``)
babble         inject ID ``ids`` at ``rate`` frames/s        codec (unknown_id/crc)
bus_off        send raises CanOperationError, one error      transport faults -> SAFE_STOP
               frame (CAN_ERR_BUSOFF), nothing received
error_passive  state PASSIVE, error frames at ``rate``/s     codec (``error_frame``)
tx_full        send raises ENOBUFS (probability ``p``)       transport fault count
interface_down send and recv raise CanOperationError         transport faults -> SAFE_STOP
============== ============================================= ================================

``freeze_fresh`` and ``jump`` re-encode position frames through :class:`hilbridge.codec.Codec`
(the only module that knows the DBC and E2E layout), keeping the sender's counter.

The proxy (:func:`run_proxy`, ``hilbridge faults``) forwards between two buses in both
directions through a :class:`FaultyBus` on each side.
"""

from __future__ import annotations

import errno
import heapq
import json
import logging
import math
import random
import threading
import time
import tomllib
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import can

from hilbridge.core.params import ParameterError
from hilbridge.transport import classify_can_error

__all__ = [
    "BUS_FRAME_BITS",
    "KINDS",
    "Babbler",
    "FaultRule",
    "FaultScript",
    "FaultyBus",
    "frame_rate_capacity",
    "load_script",
    "parse_fault_flag",
    "Proxy",
    "ProxyStats",
    "run_proxy",
]

log = logging.getLogger(__name__)

Clock = Callable[[], float]
InjectHook = Callable[[str, can.Message], None]

#: Per-frame kinds (applied to matching frames) and bus-level kinds (a state of the bus).
FRAME_KINDS = (
    "drop",
    "burst",
    "delay",
    "duplicate",
    "reorder",
    "bitflip",
    "freeze",
    "freeze_fresh",
    "jump",
)
BUS_KINDS = ("babble", "bus_off", "error_passive", "tx_full", "interface_down")
KINDS = FRAME_KINDS + BUS_KINDS

#: Bits on the wire of a classic 11-bit frame with 8 data bytes, including a typical share of
#: stuff bits and the 3-bit interframe space (44 + 64 + 3 fixed, ~13 stuff).
BUS_FRAME_BITS = 124

# SocketCAN error frame classes (linux/can/error.h): what a real controller reports
CAN_ERR_CRTL = 0x004
CAN_ERR_BUSOFF = 0x040
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20

#: Held frames (delay/reorder/duplicate) beyond this are dropped and counted as "overflow".
MAX_PENDING = 10_000


def frame_rate_capacity(bitrate: int = 500_000) -> float:
    """Frames per second a fully loaded bus carries (8-byte standard frames)."""
    return bitrate / BUS_FRAME_BITS


@dataclass(frozen=True)
class FaultRule:
    """One fault.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    ids : frozenset of int or None
        Arbitration IDs the rule applies to (None: every ID). ``babble`` sends the first
        (smallest) ID, default 0x000 (highest priority).
    p : float
        Probability per frame (drop, duplicate, reorder, bitflip, tx_full) or of a burst
        starting (burst), 0..1.
    length : int
        Frames per burst (burst) or bits flipped per frame (bitflip).
    delay, jitter : float
        Added latency (s) and the width of its uniform random part (s).
    dx, dy : float
        Position offset of a jump (m).
    rate : float
        Babble / error frame rate (frames/s); 0 = a fully loaded bus at ``bitrate``.
    bitrate : int
        Bus bitrate used for ``rate = 0`` (bit/s).
    start, stop : float
        Active window (s since the wrapper was created); ``stop`` may be ``inf``.
    direction : str
        ``"rx"``, ``"tx"`` or ``"both"``.
    """

    kind: str
    ids: frozenset[int] | None = None
    p: float = 1.0
    length: int = 1
    delay: float = 0.0
    jitter: float = 0.0
    dx: float = 0.0
    dy: float = 0.0
    rate: float = 0.0
    bitrate: int = 500_000
    start: float = 0.0
    stop: float = math.inf
    direction: str = "rx"

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ParameterError(
                "fault.kind", f"must be one of {', '.join(KINDS)}, got {self.kind!r}"
            )
        if self.ids is not None:
            ids = frozenset(int(i) for i in self.ids)
            if any(not 0 <= i < 2**29 for i in ids):
                raise ParameterError(
                    "fault.ids", f"IDs must be in 0..0x1FFFFFFF, got {sorted(ids)}"
                )
            object.__setattr__(self, "ids", ids)
        if not (math.isfinite(self.p) and 0.0 <= self.p <= 1.0):
            raise ParameterError("fault.p", f"must be in [0, 1], got {self.p}")
        if not (isinstance(self.length, int) and self.length >= 1):
            raise ParameterError("fault.length", f"must be an integer >= 1, got {self.length!r}")
        if self.kind == "bitflip" and self.length > 64:
            raise ParameterError("fault.length", f"at most 64 bits per frame, got {self.length}")
        for name in ("delay", "jitter", "rate"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ParameterError(f"fault.{name}", f"must be finite and >= 0, got {value}")
        for name in ("dx", "dy"):
            if not math.isfinite(getattr(self, name)):
                raise ParameterError(f"fault.{name}", f"must be finite, got {getattr(self, name)}")
        if not (isinstance(self.bitrate, int) and 1_000 <= self.bitrate <= 8_000_000):
            raise ParameterError("fault.bitrate", f"must be 1000..8000000, got {self.bitrate!r}")
        if not (math.isfinite(self.start) and self.start >= 0):
            raise ParameterError("fault.start", f"must be finite and >= 0, got {self.start}")
        if math.isnan(self.stop) or self.stop <= self.start:
            raise ParameterError("fault.stop", f"must be > start ({self.start}), got {self.stop}")
        if self.direction not in ("rx", "tx", "both"):
            raise ParameterError(
                "fault.direction", f"must be rx, tx or both, got {self.direction!r}"
            )

    def active(self, t: float) -> bool:
        """True while ``start <= t < stop`` (t in s since the wrapper was created)."""
        return self.start <= t < self.stop

    def matches(self, arbitration_id: int) -> bool:
        """True if the rule applies to frames with this ID."""
        return self.ids is None or arbitration_id in self.ids

    def applies(self, direction: str) -> bool:
        """True if the rule acts on ``direction`` (``"rx"`` or ``"tx"``).

        Bus-level kinds are states of the bus and ignore ``direction``: ``tx_full`` acts on
        send, ``babble``/``error_passive`` on receive, ``bus_off``/``interface_down`` on both.
        """
        return self.kind in BUS_KINDS or self.direction in (direction, "both")

    @property
    def frame_rate(self) -> float:
        """Babble / error frame rate (frames/s), resolving ``rate = 0`` to a full bus."""
        return self.rate if self.rate > 0 else frame_rate_capacity(self.bitrate)


@dataclass(frozen=True)
class FaultScript:
    """A seeded list of rules."""

    rules: tuple[FaultRule, ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "rules", tuple(self.rules))
        if not isinstance(self.seed, int):
            raise ParameterError("faults.seed", f"must be an integer, got {self.seed!r}")


# --------------------------------------------------------------------------- parsing


_RULE_FIELDS = {f.name for f in fields(FaultRule)}
_NUMERIC_FIELDS = {f.name for f in fields(FaultRule) if f.type in ("float", "int")}


def _rule_from_mapping(item: dict[str, Any], where: str) -> FaultRule:
    unknown = set(item) - _RULE_FIELDS - {"id"}
    if unknown:
        raise ParameterError(f"{where}.{sorted(unknown)[0]}", "unknown key")
    kwargs = dict(item)
    if "id" in kwargs:
        kwargs["ids"] = [kwargs.pop("id")]
    if "ids" in kwargs and kwargs["ids"] is not None:
        raw = kwargs["ids"]
        raw = [raw] if isinstance(raw, (int, str)) else raw
        try:
            kwargs["ids"] = frozenset(int(i, 0) if isinstance(i, str) else int(i) for i in raw)
        except (TypeError, ValueError):
            raise ParameterError(f"{where}.ids", f"not a list of IDs: {raw!r}") from None
    if "stop" in kwargs and kwargs["stop"] in (None, "inf"):
        kwargs["stop"] = math.inf
    for name in sorted(_NUMERIC_FIELDS & kwargs.keys()):
        value = kwargs[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"{where}.{name}", f"expected a number, got {value!r}")
    try:
        return FaultRule(**kwargs)
    except ParameterError as exc:
        raise ParameterError(f"{where}.{exc.field.split('.', 1)[-1]}", exc.message) from None
    except TypeError as exc:
        raise ParameterError(where, f"bad value: {exc}") from None


def script_from_mapping(data: dict[str, Any]) -> FaultScript:
    """Build a script from ``{"seed": 1, "fault": [{"kind": "drop", "ids": [256], ...}]}``."""
    if not isinstance(data, dict):
        raise ParameterError("faults", "script must be a table/object")
    unknown = set(data) - {"seed", "fault"}
    if unknown:
        raise ParameterError(f"faults.{sorted(unknown)[0]}", "unknown key")
    items = data.get("fault", [])
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise ParameterError("faults.fault", "must be a list of tables")
    rules = tuple(_rule_from_mapping(item, f"fault[{n}]") for n, item in enumerate(items))
    return FaultScript(rules=rules, seed=data.get("seed", 0))


def load_script(path: str | Path) -> FaultScript:
    """Load a fault script from TOML (``.toml``) or JSON (anything else).

    Example (TOML)::

        seed = 7
        [[fault]]
        kind = "drop"
        ids = [0x110]
        p = 0.1
        start = 2.0
        stop = 5.0
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError("faults.script", f"cannot read {path}: {exc}") from None
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise ParameterError("faults.script", f"{path}: {exc}") from None
    return script_from_mapping(data)


def _parse_window(text: str) -> tuple[str, float, float]:
    body, _, window = text.partition("@")
    if not window:
        return body, 0.0, math.inf
    lo, sep, hi = window.partition("-")
    try:
        start = float(lo) if lo else 0.0
        stop = float(hi) if sep and hi else math.inf
    except ValueError:
        raise ParameterError("fault.window", f"expected @START-STOP (s), got @{window}") from None
    return body, start, stop


#: ``--KIND`` flag grammar: positional fields after the ID (``*`` = every ID).
FLAG_FIELDS: dict[str, tuple[str, ...]] = {
    "drop": ("p",),
    "burst": ("p", "length"),
    "delay": ("delay_ms", "jitter_ms"),
    "duplicate": ("p",),
    "reorder": ("p",),
    "bitflip": ("p", "length"),
    "freeze": (),
    "freeze_fresh": (),
    "jump": ("dx", "dy"),
    "babble": ("rate",),
    "error_passive": ("rate",),
    "tx_full": ("p",),
    "bus_off": (),
    "interface_down": (),
}
_NO_ID = ("tx_full", "bus_off", "interface_down", "error_passive")


def parse_fault_flag(kind: str, text: str, direction: str = "rx") -> FaultRule:
    """Parse a CLI flag value into a rule.

    Grammar: ``ID[:F1[:F2]][@START-STOP]`` with the fields of :data:`FLAG_FIELDS` (delays in
    ms). ``ID`` is hex with ``0x`` or decimal, ``*`` for every ID. Bus-level kinds without an
    ID (``tx_full``, ``bus_off``, ``interface_down``, ``error_passive``) take only the fields.
    Examples: ``--drop 0x110:0.1``, ``--burst 0x110:0.02:5@1-4``, ``--delay '*:20:5'``,
    ``--bus-off @2-3``, ``--tx-full 0.5``.
    """
    if kind not in FLAG_FIELDS:
        raise ParameterError("fault.kind", f"unknown fault {kind!r}")
    body, start, stop = _parse_window(text.strip())
    parts = body.split(":") if body else []
    kwargs: dict[str, Any] = {"kind": kind, "start": start, "stop": stop, "direction": direction}
    if kind not in _NO_ID:
        if not parts:
            raise ParameterError(f"fault.{kind}", f"needs an ID: {text!r}")
        ident = parts.pop(0)
        if ident != "*":
            try:
                kwargs["ids"] = frozenset({int(ident, 0)})
            except ValueError:
                raise ParameterError("fault.ids", f"not an ID: {ident!r}") from None
    names = FLAG_FIELDS[kind]
    if len(parts) > len(names):
        raise ParameterError(f"fault.{kind}", f"too many fields in {text!r} (want {names})")
    for name, value in zip(names, parts, strict=False):
        try:
            number = float(value)
        except ValueError:
            raise ParameterError(f"fault.{name}", f"not a number: {value!r}") from None
        if name == "length":
            if number != int(number):
                raise ParameterError("fault.length", f"must be an integer, got {value}")
            kwargs["length"] = int(number)
        elif name.endswith("_ms"):
            kwargs[name[:-3]] = number / 1e3
        else:
            kwargs[name] = number
    return FaultRule(**kwargs)


# --------------------------------------------------------------------------- the wrapper


def _copy(msg: can.Message, data: bytes | bytearray | None = None) -> can.Message:
    return can.Message(
        timestamp=msg.timestamp,
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        channel=msg.channel,
        dlc=msg.dlc,
        data=bytes(msg.data) if data is None else bytes(data),
        is_fd=msg.is_fd,
        is_rx=msg.is_rx,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
        check=False,
    )


@dataclass
class _RuleState:
    rule: FaultRule
    rng: random.Random
    burst_left: int = 0
    frozen: dict[int, can.Message] = field(default_factory=dict)
    frozen_frame: dict[int, Any] = field(default_factory=dict)  # freeze_fresh: decoded value
    emitted: int = 0  # babble / error frames emitted so far
    entered: bool = False  # bus_off: error frame delivered


class FaultyBus(can.BusABC):
    """A bus that applies a :class:`FaultScript` to the frames of an inner bus.

    Parameters
    ----------
    inner : can.BusABC
        The real bus; shut down with the wrapper when ``own_inner`` is True.
    script : FaultScript
        Rules and seed.
    clock : callable
        Time (s) for the rule windows and delays; default :func:`time.monotonic`. Pass the
        simulated time in lockstep runs (delays then count in simulated time).
    codec : hilbridge.codec.Codec, optional
        Needed for ``freeze_fresh`` and ``jump`` (created on demand if omitted).
    on_inject : callable, optional
        Called as ``on_inject(kind, msg)`` for each injected fault (``msg`` as delivered,
        or as it was when dropped).
    own_inner : bool
        Shut the inner bus down with the wrapper.
    t0 : float, optional
        Clock reading the rule windows count from (default: now), e.g. to keep one
        schedule across reopened buses.

    Attributes
    ----------
    injected : collections.Counter[str]
        Faults injected, by kind (``"overflow"``: held frames dropped beyond
        :data:`MAX_PENDING`). Frame rules apply in script order and each application
        counts, so a frame flipped by one rule and then dropped by the next counts twice;
        put drops first to count only delivered corruptions.
    """

    def __init__(
        self,
        inner: can.BusABC,
        script: FaultScript | Iterable[FaultRule] = (),
        *,
        clock: Clock = time.monotonic,
        codec: Any = None,
        on_inject: InjectHook | None = None,
        own_inner: bool = True,
        t0: float | None = None,
        **kwargs: object,
    ) -> None:
        self.inner = inner
        self.script = script if isinstance(script, FaultScript) else FaultScript(tuple(script))
        self.clock = clock
        self.on_inject = on_inject
        self.own_inner = own_inner
        self.injected: Counter[str] = Counter()
        self.t0 = clock() if t0 is None else t0
        self._lock = threading.RLock()
        self._states = [
            _RuleState(rule, random.Random(f"hilbridge-faults:{self.script.seed}:{n}"))
            for n, rule in enumerate(self.script.rules)
        ]
        self._pending: dict[str, list[tuple[float, int, can.Message]]] = {"rx": [], "tx": []}
        # reordered frames: (release time, frame); out after the next frame, or at that time
        self._held: dict[str, list[tuple[float, can.Message]]] = {"rx": [], "tx": []}
        self._seq = 0
        self._codec = codec
        self._rx_codec: Any = None
        self._dropped = False
        #: the last send() dropped its frame (drop / burst rule); read by the node's endpoint
        self.last_send_dropped = False
        self.channel_info = f"faulty({getattr(inner, 'channel_info', inner)})"
        if any(s.rule.kind in ("freeze_fresh", "jump") for s in self._states):
            self._make_codecs()
        super().__init__(channel=getattr(inner, "channel", None), **kwargs)  # type: ignore[arg-type]

    # -- time and rules -----------------------------------------------------------------
    def elapsed(self) -> float:
        """Seconds since the wrapper was created, on its clock."""
        return self.clock() - self.t0

    def _active(self, direction: str, kinds: Sequence[str]) -> list[_RuleState]:
        t = self.elapsed()
        return [
            s
            for s in self._states
            if s.rule.kind in kinds and s.rule.applies(direction) and s.rule.active(t)
        ]

    def _count(self, kind: str, msg: can.Message) -> None:
        self.injected[kind] += 1
        if self.on_inject is not None:
            self.on_inject(kind, msg)

    @property
    def pending(self) -> int:
        """Frames currently held (delayed, reordered, duplicated)."""
        return sum(len(q) for q in self._pending.values()) + sum(
            len(h) for h in self._held.values()
        )

    # -- the per-frame pipeline ---------------------------------------------------------
    def _push(self, direction: str, due: float, msg: can.Message) -> None:
        if self.pending >= MAX_PENDING:
            self._count("overflow", msg)
            return
        self._seq += 1
        heapq.heappush(self._pending[direction], (due, self._seq, msg))

    def _pop_due(self, direction: str) -> can.Message | None:
        if self._held[direction]:
            self._release_held(direction, only_due=True)
        queue = self._pending[direction]
        if queue and queue[0][0] <= self.clock():
            return heapq.heappop(queue)[2]
        return None

    def _next_due(self, direction: str) -> float | None:
        queue = self._pending[direction]
        return queue[0][0] if queue else None

    def _apply(self, direction: str, msg: can.Message) -> can.Message | None:
        """Apply the active frame rules in script order; None if the frame is withheld."""
        if msg.is_error_frame:
            return msg
        now = self.clock()
        for s in self._active(direction, FRAME_KINDS):
            rule = s.rule
            if not rule.matches(msg.arbitration_id):
                continue
            kind = rule.kind
            if kind == "drop":
                if s.rng.random() < rule.p:
                    self._count(kind, msg)
                    self._dropped = True
                    return None
            elif kind == "burst":
                if s.burst_left == 0 and s.rng.random() < rule.p:
                    s.burst_left = rule.length
                if s.burst_left > 0:
                    s.burst_left -= 1
                    self._count(kind, msg)
                    self._dropped = True
                    return None
            elif kind == "bitflip":
                if s.rng.random() < rule.p and len(msg.data) > 0:
                    data = bytearray(msg.data)
                    nbits = len(data) * 8
                    for bit in s.rng.sample(range(nbits), min(rule.length, nbits)):
                        data[bit // 8] ^= 1 << (bit % 8)
                    msg = _copy(msg, data)
                    self._count(kind, msg)
            elif kind == "duplicate":
                if s.rng.random() < rule.p:
                    self._count(kind, msg)
                    self._push(direction, now, _copy(msg))
            elif kind == "reorder":
                if s.rng.random() < rule.p:
                    self._count(kind, msg)
                    # no next frame within max(delay, 0.1 s): let it out anyway (not a drop)
                    self._held[direction].append((now + max(rule.delay, 0.1), msg))
                    return None
            elif kind == "delay":
                extra = rule.delay + (s.rng.uniform(0.0, rule.jitter) if rule.jitter else 0.0)
                if extra > 0:
                    self._count(kind, msg)
                    self._push(direction, now + extra, msg)
                    return None
            elif kind == "freeze":
                first = s.frozen.get(msg.arbitration_id)
                if first is None:  # the payload that stays frozen
                    s.frozen[msg.arbitration_id] = _copy(msg)
                elif bytes(first.data) != bytes(msg.data):
                    msg = _copy(msg, first.data)
                    self._count(kind, msg)
            elif kind in ("freeze_fresh", "jump"):
                msg = self._reencode(s, msg)
        return msg

    def _release_held(self, direction: str, only_due: bool = False) -> None:
        """Frames held back by ``reorder`` go out right after the next frame (or when due)."""
        held = self._held[direction]
        if held:
            now = self.clock()
            keep = []
            for release_at, m in held:
                if only_due and release_at > now:
                    keep.append((release_at, m))
                else:
                    self._push(direction, now, m)
            held[:] = keep

    # -- codec-based re-encoding (freeze_fresh, jump) ------------------------------------
    def _make_codecs(self) -> None:
        from hilbridge.codec import Codec

        if self._codec is None:
            self._codec = Codec()
        self._rx_codec = Codec(self._codec.dbc_path)

    def _reencode(self, s: _RuleState, msg: can.Message) -> can.Message:
        from hilbridge.codec import PositionFrame

        if self._rx_codec is None:
            self._make_codecs()
        assert self._rx_codec is not None
        if msg.arbitration_id != self._rx_codec.position_id:
            return msg  # only position frames carry values worth faking
        self._rx_codec.reset_counters()  # stateless read: every frame is a "first" frame
        frame = self._rx_codec.decode(msg)
        if not isinstance(frame, PositionFrame):
            return msg  # already broken (e.g. a bit flip upstream): leave it as it is
        if s.rule.kind == "jump":
            fake = replace(frame, x=frame.x + s.rule.dx, y=frame.y + s.rule.dy)
        else:
            ref = s.frozen_frame.get(msg.arbitration_id)
            if ref is None:
                s.frozen_frame[msg.arbitration_id] = frame  # the value that stays frozen
                return msg
            fake = replace(frame, x=ref.x, y=ref.y, quality=ref.quality)
        out = self._encode_with_counter(msg.arbitration_id, fake, frame.counter)
        out.timestamp = msg.timestamp
        out.channel = msg.channel
        out.is_rx = msg.is_rx
        self._count(s.rule.kind, out)
        return out

    def _encode_with_counter(self, fid: int, frame: Any, counter: int) -> can.Message:
        """Encode ``frame`` with the E2E counter ``counter`` (the original sender's)."""
        assert self._rx_codec is not None
        return self._rx_codec.encode(frame, counter=counter).message

    # -- bus-level faults ---------------------------------------------------------------
    def _bus_fault(self, direction: str) -> _RuleState | None:
        """The active bus_off / interface_down rule, if any (they block the bus)."""
        for s in self._active(direction, ("interface_down", "bus_off")):
            return s
        return None

    def _injected_frame(self) -> can.Message | None:
        """A due babble or error frame (no backlog beyond 10 ms worth: a flood, not a queue)."""
        t = self.elapsed()
        for s in self._active("rx", ("babble", "error_passive")):
            rule = s.rule
            rate = rule.frame_rate
            due = int((t - rule.start) * rate) + 1
            s.emitted = max(s.emitted, due - max(1, int(rate * 0.01)))
            if s.emitted >= due:
                continue
            s.emitted += 1
            if rule.kind == "babble":
                fid = min(rule.ids) if rule.ids else 0x000
                msg = can.Message(
                    arbitration_id=fid,
                    is_extended_id=fid > 0x7FF,
                    data=bytes(s.rng.getrandbits(8) for _ in range(8)),
                    timestamp=time.time(),
                )
            else:
                data = bytearray(8)
                data[1] = CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE
                msg = can.Message(
                    arbitration_id=CAN_ERR_CRTL,
                    is_error_frame=True,
                    data=bytes(data),
                    timestamp=time.time(),
                )
            self._count(rule.kind, msg)
            return msg
        return None

    @property
    def state(self) -> can.BusState:
        """ERROR during bus_off, PASSIVE during error_passive, else the inner bus's state."""
        with self._lock:
            if self._active("tx", ("bus_off",)) or self._active("rx", ("bus_off",)):
                return can.BusState.ERROR
            if self._active("rx", ("error_passive",)) or self._active("tx", ("error_passive",)):
                return can.BusState.PASSIVE
        return self.inner.state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        self.inner.state = new_state

    # -- BusABC -------------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send through the faults (tx rules, bus_off, tx_full, interface_down)."""
        with self._lock:
            blocked = self._bus_fault("tx")
            if blocked is not None:
                kind = blocked.rule.kind
                self._count(kind, msg)
                if kind == "interface_down":
                    raise can.CanOperationError(
                        "interface down: [Errno 100] Network is down", error_code=errno.ENETDOWN
                    )
                raise can.CanOperationError("bus-off: transmit not possible")
            for s in self._active("tx", ("tx_full",)):
                if s.rule.matches(msg.arbitration_id) and s.rng.random() < s.rule.p:
                    self._count("tx_full", msg)
                    raise can.CanOperationError(
                        "Failed to transmit: [Errno 105] No buffer space available",
                        error_code=errno.ENOBUFS,
                    )
            self._dropped = False
            out = self._apply("tx", msg)
            # the sender's endpoint asks, so that its log does not show a frame never sent
            self.last_send_dropped = self._dropped
            to_send = [out] if out is not None else []
            if out is not None:
                self._release_held("tx")
            while (due := self._pop_due("tx")) is not None:
                to_send.append(due)
        for m in to_send:
            self.inner.send(m, timeout)

    def flush_pending(self) -> int:
        """Send delayed TX frames that are due; return how many were sent."""
        with self._lock:
            due_msgs = []
            while (due := self._pop_due("tx")) is not None:
                due_msgs.append(due)
        for m in due_msgs:
            self.inner.send(m)
        return len(due_msgs)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + max(0.0, timeout)
        if self._pending["tx"]:
            self.flush_pending()
        withheld = 0
        while True:
            with self._lock:
                blocked = self._bus_fault("rx")
                if blocked is not None and blocked.rule.kind == "interface_down":
                    self._count("interface_down", can.Message())
                    raise can.CanOperationError(
                        "interface down: [Errno 100] Network is down", error_code=errno.ENETDOWN
                    )
                if blocked is not None and not blocked.entered:
                    blocked.entered = True
                    err = can.Message(
                        arbitration_id=CAN_ERR_BUSOFF,
                        is_error_frame=True,
                        data=bytes(8),
                        timestamp=time.time(),
                    )
                    self._count("bus_off", err)
                    return err, True
                injected = self._injected_frame() if blocked is None else None
                if injected is not None:
                    return injected, False
                due = self._pop_due("rx")
                if due is not None:
                    return due, False
                next_due = self._next_due("rx")
                injecting = self._active("rx", ("babble", "error_passive"))
                inject_every = (
                    min(1.0 / s.rule.frame_rate for s in injecting) if injecting else None
                )
            # wait for the inner bus, but not past the next held frame's due time (real
            # clock only: with a simulated clock the caller polls with timeout=0)
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            if next_due is not None and self.clock is time.monotonic:
                until = max(0.0, next_due - time.monotonic())
                wait = until if wait is None else min(wait, until)
            elif next_due is not None:
                wait = 0.0 if wait is None else min(wait, 0.001)
            if inject_every is not None:  # wake for the next babble / error frame
                wait = inject_every if wait is None else min(wait, inject_every)
            msg = self.inner.recv(wait)
            if msg is not None:
                with self._lock:
                    out = None if blocked is not None else self._apply("rx", msg)
                    if out is not None:
                        self._release_held("rx")
                        return out, False
                # withheld (dropped, delayed, bus-off): look at the next queued frame now,
                # so that a poll with timeout=0 does not miss frames behind a dropped one
                withheld += 1
                if withheld < 1000 or deadline is None or time.monotonic() < deadline:
                    continue
            if deadline is not None and time.monotonic() >= deadline:
                return None, False

    def shutdown(self) -> None:
        """Shut down (and the inner bus too when ``own_inner``); held frames are discarded."""
        if self._is_shutdown:
            return
        with self._lock:
            for queue in self._pending.values():
                queue.clear()
            for held in self._held.values():
                held.clear()
        try:
            if self.own_inner:
                self.inner.shutdown()
        finally:
            super().shutdown()


# --------------------------------------------------------------------------- resilience


# --------------------------------------------------------------------------- babbler


class Babbler:
    """A babbling node: sends ``arbitration_id`` at ``rate`` frames/s on a bus.

    Used by the babble benchmark. ``step(now)`` sends the frames due by ``now`` (s, any
    clock); ``run`` loops in a thread. Failed sends (a full queue) are counted, never raised.
    Frames received on the babbler's own bus are discarded (``drained``): a node that never
    reads would otherwise grow its receive queue without bound on the virtual bus.
    """

    def __init__(
        self,
        bus: can.BusABC,
        arbitration_id: int = 0x000,
        rate: float = 0.0,
        bitrate: int = 500_000,
        seed: int = 0,
    ) -> None:
        self.bus = bus
        self.arbitration_id = arbitration_id
        self.rate = rate if rate > 0 else frame_rate_capacity(bitrate)
        self.rng = random.Random(f"hilbridge-babble:{seed}")
        self.sent = 0
        self.failed = 0
        self.skipped = 0
        self.drained = 0
        self._t0: float | None = None

    def step(self, now: float) -> int:
        """Send the frames due at ``now`` (at most 10 ms worth); return how many were sent."""
        try:
            while self.bus.recv(0) is not None:
                self.drained += 1
        except can.CanError:
            pass
        if self._t0 is None:
            self._t0 = now
        due = int((now - self._t0) * self.rate) + 1
        budget = max(1, int(self.rate * 0.01))
        done = self.sent + self.failed + self.skipped
        n = min(due - done, budget)
        if due - done > budget:
            self.skipped += due - done - budget  # fell behind: no catch-up bursts
        sent = 0
        for _ in range(max(0, n)):
            msg = can.Message(
                arbitration_id=self.arbitration_id,
                is_extended_id=self.arbitration_id > 0x7FF,
                data=bytes(self.rng.getrandbits(8) for _ in range(8)),
            )
            try:
                self.bus.send(msg, timeout=0)
                self.sent += 1
                sent += 1
            except can.CanError:
                self.failed += 1
        return sent

    def run(self, stop: threading.Event, clock: Clock = time.monotonic) -> None:
        """Babble until ``stop`` is set (1 ms steps)."""
        while not stop.is_set():
            self.step(clock())
            stop.wait(0.001)


# --------------------------------------------------------------------------- proxy


@dataclass
class ProxyStats:
    """Frames forwarded per direction and forwarding errors."""

    forwarded: Counter[str] = field(default_factory=Counter)
    errors: Counter[str] = field(default_factory=Counter)


@dataclass
class Proxy:
    """What :func:`run_proxy` leaves behind: counters and the wrappers of each path."""

    stats: ProxyStats
    a_to_b: FaultyBus  # receives from a (the a->b script)
    b_to_a: FaultyBus  # receives from b (the b->a script)
    out_b: FaultyBus  # sends to b (the a->b script's tx_full rules)
    out_a: FaultyBus  # sends to a (the b->a script's tx_full rules)
    interrupted: bool = False  # stopped by Ctrl-C

    def injected(self) -> dict[str, dict[str, int]]:
        """Faults injected per path and kind."""
        return {
            "a->b": dict(self.a_to_b.injected + self.out_b.injected),
            "b->a": dict(self.b_to_a.injected + self.out_a.injected),
        }


def _split_path_script(script: FaultScript) -> tuple[FaultScript, FaultScript]:
    """A path's rules: all but tx_full act on receive from the source; tx_full on send."""
    rx = tuple(replace(r, direction="rx") for r in script.rules if r.kind != "tx_full")
    tx = tuple(r for r in script.rules if r.kind == "tx_full")
    return FaultScript(rx, script.seed), FaultScript(tx, script.seed + 1)


def run_proxy(
    bus_a: can.BusABC,
    bus_b: can.BusABC,
    script_ab: FaultScript,
    script_ba: FaultScript,
    stop: threading.Event,
    duration: float | None = None,
    codec: Any = None,
) -> Proxy:
    """Forward frames a -> b and b -> a (one thread each) with each path's faults applied.

    A path's script acts on the frames of that path: every rule on receive from the source
    bus (its ``direction`` is ignored), except ``tx_full``, which fails the forwarding send.
    The caller owns (and shuts down) ``bus_a`` and ``bus_b``. Returns when ``stop`` is set
    or after ``duration`` s, or on Ctrl-C (``Proxy.interrupted``). Send errors
    are counted and rate-limited in the log (one line per reason and second); they never
    stop the proxy.
    """
    stats = ProxyStats()
    rx_ab, tx_ab = _split_path_script(script_ab)
    rx_ba, tx_ba = _split_path_script(script_ba)
    proxy = Proxy(
        stats,
        FaultyBus(bus_a, rx_ab, codec=codec, own_inner=False),
        FaultyBus(bus_b, rx_ba, codec=codec, own_inner=False),
        FaultyBus(bus_b, tx_ab, own_inner=False),
        FaultyBus(bus_a, tx_ba, own_inner=False),
    )
    last_log: dict[str, float] = {}

    def forward(name: str, src: FaultyBus, dst: FaultyBus) -> None:
        while not stop.is_set():
            try:
                msg = src.recv(0.05)
            except can.CanError as exc:
                stats.errors[f"{name}:recv:{classify_can_error(exc)}"] += 1
                stop.wait(0.05)
                continue
            if msg is None:
                continue
            try:
                dst.send(msg)
                stats.forwarded[name] += 1
            except can.CanError as exc:
                reason = f"{name}:send:{classify_can_error(exc, dst)}"
                stats.errors[reason] += 1
                now = time.monotonic()
                if now - last_log.get(reason, -math.inf) >= 1.0:  # rate-limited log
                    last_log[reason] = now
                    log.warning("%s (%d so far): %s", reason, stats.errors[reason], exc)

    threads = [
        threading.Thread(target=forward, args=("a->b", proxy.a_to_b, proxy.out_b), daemon=True),
        threading.Thread(target=forward, args=("b->a", proxy.b_to_a, proxy.out_a), daemon=True),
    ]
    for t in threads:
        t.start()
    try:
        stop.wait(duration)
    except KeyboardInterrupt:
        proxy.interrupted = True
    finally:
        stop.set()
        for t in threads:
            t.join(timeout=1.0)
        for wrapper in (proxy.a_to_b, proxy.b_to_a, proxy.out_b, proxy.out_a):
            wrapper.shutdown()
    return proxy
