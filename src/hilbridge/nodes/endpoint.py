"""Endpoint: a node's bus plus its codec; every frame in and out of a node goes through it.

The endpoint encodes and sends typed frames, receives and decodes messages, calls its
listeners (e.g. a :class:`hilbridge.logs.RunLog`) with every message sent and received, and
counts what happened. It never raises into a control loop for a bad frame or a failed send:
a send that fails (``can.CanOperationError``, e.g. ENOBUFS on a full TX queue) is counted and
reported to ``on_fault``; a broken receive (interface gone) is reported the same way and
returns ``None``. Only ``shutdown`` of the bus is left to the owner of the bus.
"""

from __future__ import annotations

import logging
import time
from collections import Counter
from collections.abc import Callable, Iterable

import can

from hilbridge.codec import Codec, Encoded, Frame, Rejection
from hilbridge.timing import RateLimitedLog
from hilbridge.transport import classify_can_error

__all__ = ["Endpoint", "Listener", "send_every"]

Listener = Callable[[can.Message], None]


FaultHandler = Callable[[str, BaseException], None]

log = logging.getLogger(__name__)


def send_every(codec: Codec, name: str, period: float, default: int) -> int:
    """Ticks of ``period`` s between two sends of the DBC message ``name`` (at least 1).

    ``HilTickDivider`` where the DBC sets one (statuses: every 2nd tick), else
    ``GenMsgCycleTime`` in ticks (heartbeats: 100 ms); ``default`` if the DBC gives neither.
    """
    from hilbridge.busload import message_period

    for info in codec.message_info():
        if info.name == name:
            p = message_period(info, 1.0 / period)
            if p is not None:
                return max(1, round(p / period))
    return max(1, default)


class Endpoint:
    """A node's connection to the bus.

    Parameters
    ----------
    bus : can.BusABC
        Any python-can bus (the endpoint does not own it: the caller shuts it down).
    codec : Codec
        This node's codec (its E2E counters are per node).
    listeners : iterable of callables
        Called with every :class:`can.Message` sent (``is_rx=False``) and received.
    name : str
        Node name used in log lines.
    on_fault : callable, optional
        Called as ``on_fault(reason, exc)`` on a transport fault, ``reason`` from
        :func:`classify_can_error`: ``"tx_full"`` / ``"send_failed"`` (send),
        ``"interface_down"`` / ``"bus_off"`` (send or receive).

    Attributes
    ----------
    frames_tx, frames_rx : int
        Messages sent successfully / received (accepted or not).
    tx_dropped : int
        Messages a fault-injecting bus dropped on send (a bus with a ``last_send_dropped``
        attribute, e.g. :class:`hilbridge.faults.FaultyBus`): neither counted in
        ``frames_tx`` nor given to the listeners (a log shows what was on the wire).
    tx_errors : collections.Counter[str]
        Failed sends by reason.
    saturated : collections.Counter[str]
        Signals the codec saturated on encode, by signal name.
    listener_errors : int
        Exceptions raised by listeners (swallowed: logging must not stop a node).
    down : bool
        The last receive failed; the node decides how to recover (back off, reopen).
    send_failed : bool
        The last send failed.
    """

    def __init__(
        self,
        bus: can.BusABC,
        codec: Codec,
        listeners: Iterable[Listener] = (),
        name: str = "node",
        on_fault: FaultHandler | None = None,
    ) -> None:
        self._lossy = False
        self.bus = bus
        self.codec = codec
        self.listeners = list(listeners)
        self.name = name
        self.on_fault = on_fault
        self.frames_tx = 0
        self.frames_rx = 0
        self.tx_errors: Counter[str] = Counter()
        self.rx_errors: Counter[str] = Counter()
        self.saturated: Counter[str] = Counter()
        self.listener_errors = 0
        #: the last receive failed (interface down, bus off, bus shut down)
        self.down = False
        #: the last send failed (the bus refused it)
        self.send_failed = False
        #: frames a fault-injecting bus dropped on send (``bus.last_send_dropped``)
        self.tx_dropped = 0
        self._warn = RateLimitedLog(log)

    def apply_receive_filters(
        self, node: str, enable: bool | None = None, extra_ids: Iterable[int] = ()
    ) -> bool:
        """Set the bus's receive filters to the IDs ``node`` consumes (:meth:`Codec.can_filters`).

        Parameters
        ----------
        node : str
            ``"controller"`` or ``"robot"``.
        enable : bool, optional
            None (default): only on SocketCAN, where the kernel then drops the other frames
            (a flood on a foreign ID never wakes the node); on other buses python-can would
            filter in Python, which only hides frames from the node's logs and counters.
        extra_ids : iterable of int
            Exact standard IDs passed too (a drive backend's frames).

        Returns
        -------
        bool
            Whether filters were set.
        """
        if enable is None:
            enable = str(getattr(self.bus, "channel_info", "")).startswith("socketcan")
        if not enable:
            return False
        filters = self.codec.can_filters(node)
        blocks = {(f["can_id"], f["can_mask"]) for f in filters}
        for can_id in sorted(set(extra_ids)):
            if not any(can_id & mask == block for block, mask in blocks):
                filters.append({"can_id": can_id, "can_mask": 0x7FF, "extended": False})
        self.bus.set_filters(filters)  # type: ignore[arg-type]
        return True

    @property
    def bus(self) -> can.BusABC:
        """The bus (may be replaced after a reopen)."""
        return self._bus

    @bus.setter
    def bus(self, bus: can.BusABC) -> None:
        self._bus = bus
        # a bus that can drop frames on send (fault injection) says so per send
        self._lossy = hasattr(bus, "last_send_dropped")

    # -- counters -----------------------------------------------------------------------
    @property
    def rejected(self) -> int:
        """Received frames the codec rejected (all reasons)."""
        return sum(self.codec.rejections.values())

    @property
    def rejections(self) -> Counter[str]:
        """Codec rejections by reason."""
        return self.codec.rejections

    # -- I/O ----------------------------------------------------------------------------
    def _notify(self, msg: can.Message) -> None:
        for listener in self.listeners:
            try:
                listener(msg)
            except Exception as exc:  # noqa: BLE001 - a failing logger must not stop a node
                self.listener_errors += 1
                self._warn.warning("listener", "%s: listener failed: %s", self.name, exc)

    def send(self, frame: Frame) -> Encoded | None:
        """Encode and send ``frame``; return the encoding, or None if the send failed."""
        encoded = self.codec.encode(frame)
        if encoded.saturated:
            self.saturated.update(encoded.saturated)
        return encoded if self.send_message(encoded.message) else None

    def send_message(self, msg: can.Message) -> bool:
        """Send a raw message (already encoded); return False if the bus refused it.

        A message without a timestamp is stamped (``time.time()``) before it is sent: a bus
        that keeps the sender's timestamps (python-can ``virtual`` with
        ``preserve_timestamps``) then gives the receiver the very time a log records.
        """
        if not msg.timestamp:
            msg.timestamp = time.time()
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            # ENOBUFS: "tx_full"; ENETDOWN/ENODEV: "interface_down"; bus-off; "send_failed"
            reason = classify_can_error(exc, self.bus)
            self.send_failed = True
            self._fault(reason, exc)
            self.tx_errors[reason] += 1
            return False
        self.send_failed = False
        if self._lossy and self.bus.last_send_dropped:  # type: ignore[attr-defined]
            # a fault-injecting bus dropped it: not on the wire, so not sent nor logged
            self.tx_dropped += 1
            return True
        self.frames_tx += 1
        if self.listeners:
            msg.is_rx = False
            self._notify(msg)
        return True

    def recv(self, timeout: float | None) -> Frame | Rejection | None:
        """Receive one message (waiting at most ``timeout`` s) and decode it.

        Returns
        -------
        Frame, Rejection or None
            The decoded frame, the codec's rejection, or None on timeout / receive fault.
        """
        msg = self.recv_message(timeout)
        if msg is None:
            return None
        return self.codec.decode(msg)

    def recv_message(self, timeout: float | None) -> can.Message | None:
        """Receive one raw message (listeners are called), or None on timeout / fault."""
        try:
            msg = self.bus.recv(timeout)
        except can.CanError as exc:
            reason = classify_can_error(exc, self.bus)
            if reason in ("tx_full", "send_failed"):
                reason = "interface_down"  # a receive that fails: the interface is gone
            self.rx_errors[reason] += 1
            self.down = True
            self._fault(reason, exc)
            return None
        self.down = False
        if msg is None:
            return None
        self.frames_rx += 1
        if self.listeners:
            self._notify(msg)
        return msg

    def _fault(self, reason: str, exc: BaseException) -> None:
        self._warn.warning(reason, "%s: %s: %s", self.name, reason, exc)
        if self.on_fault is not None:
            self.on_fault(reason, exc)

    def counters(self) -> dict[str, object]:
        """Counters for a JSON summary."""
        return {
            "frames_tx": self.frames_tx,
            "tx_dropped": self.tx_dropped,
            "frames_rx": self.frames_rx,
            "rejected": self.rejected,
            "rejections": dict(self.codec.rejections),
            "skipped": self.codec.skipped,
            "lost_frames": self.codec.lost_frames,
            "tx_errors": dict(self.tx_errors),
            "rx_errors": dict(self.rx_errors),
            "saturated": dict(self.saturated),
            "listener_errors": self.listener_errors,
        }
