"""Opening CAN buses: the only module of hilbridge that creates a python-can bus.

Bus selection follows python-can's own conventions, in this order:

1. explicit options (``--interface``, ``--channel``, ``--bitrate``, ... from
   :func:`can.cli.add_bus_arguments`);
2. python-can's configuration: ``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE`` /
   ``CAN_CONFIG`` environment variables and the config files ``/etc/can.conf``,
   ``~/.can``, ``~/.canrc`` (``can.util.load_config``);
3. hilbridge's default (:func:`default_bus_kwargs`): SocketCAN ``vcan0`` where that
   interface exists and SocketCAN works, else python-can's in-process ``virtual``
   interface on channel ``hilbridge`` (both nodes must then run in one process).

Nodes code against :class:`can.BusABC` only; nothing else in hilbridge calls ``can.Bus``.

A bus that fails is named by :func:`classify_can_error` (``"interface_down"``, ``"bus_off"``,
``"tx_full"``, ``"send_failed"``) and reopened by :class:`ReopeningBus`, the one reopen path:
the deployed controller opens its bus with :func:`open_reopening_bus`, and the fault
scenarios wrap their faulty bus in the same class.
"""

from __future__ import annotations

import argparse
import errno
import logging
import os
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import can
import can.cli
import can.util

from hilbridge.core.safety import Backoff
from hilbridge.errors import HilbridgeError

log = logging.getLogger(__name__)

#: Channel used by the in-process ``virtual`` fallback.
VIRTUAL_CHANNEL = "hilbridge"
#: SocketCAN interface used when it exists.
VCAN_CHANNEL = "vcan0"


class BusError(HilbridgeError, can.CanInitializationError):
    """A bus cannot be opened; the message names interface and channel.

    A :class:`can.CanInitializationError` too, so code that handles python-can's errors
    handles it.
    """


_BUS_KEYS = ("interface", "channel", "bitrate", "fd", "data_bitrate", "can_filters", "timing")


def socketcan_available(channel: str = VCAN_CHANNEL) -> bool:
    """Return True when this kernel has SocketCAN and the network interface exists.

    Parameters
    ----------
    channel : str
        Network interface name, e.g. ``"vcan0"`` or ``"can0"``.
    """
    if not hasattr(socket, "AF_CAN") or not os.path.exists(f"/sys/class/net/{channel}"):
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    s.close()
    return True


def default_bus_kwargs() -> dict[str, Any]:
    """Return hilbridge's default bus: SocketCAN vcan0 if usable, else in-process virtual.

    Returns
    -------
    dict
        Keyword arguments for :func:`open_bus`.
    """
    if socketcan_available(VCAN_CHANNEL):
        return {"interface": "socketcan", "channel": VCAN_CHANNEL}
    return {"interface": "virtual", "channel": VIRTUAL_CHANNEL}


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add python-can's standard bus options (``--interface``, ``--channel``, ...).

    Options left out fall back to python-can's config file / ``CAN_*`` environment
    variables, then to :func:`default_bus_kwargs` (see :func:`bus_from_args`).
    """
    can.cli.add_bus_arguments(
        parser,
        group_title="bus arguments (default: python-can config / CAN_* env, "
        f"else socketcan {VCAN_CHANNEL} if present, else virtual {VIRTUAL_CHANNEL!r})",
    )


def bus_kwargs_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Resolve the bus keyword arguments for ``args`` without opening anything.

    Explicit options win; then python-can's config (env vars, config files); then the
    default of :func:`default_bus_kwargs`. A channel given without an interface takes
    its interface from the python-can config, else from the default.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options of a parser set up with :func:`add_bus_arguments`.

    Returns
    -------
    dict
        Keyword arguments for :func:`open_bus`.
    """
    explicit: dict[str, Any] = {}
    for key in _BUS_KEYS:
        if key in args and getattr(args, key) is not None:
            explicit[key] = getattr(args, key)
    if "bus_kwargs" in args and args.bus_kwargs:
        explicit.update(args.bus_kwargs)
    return resolve_bus_kwargs(explicit)


def _python_can_names_an_interface() -> bool:
    """True when ``can.rc``, python-can's environment (``CAN_*``) or config file names one."""
    sources = (can.rc, can.util.load_environment_config(), can.util.load_file_config())
    return any(source.get("interface") for source in sources)


def configured_bitrate() -> int | None:
    """The bit rate python-can's configuration gives (``CAN_BITRATE``, config file), if any."""
    for source in (can.util.load_environment_config(), can.util.load_file_config(), can.rc):
        if source.get("bitrate"):
            try:
                return int(source["bitrate"])
            except (TypeError, ValueError):
                raise BusError(
                    f"python-can's configured bitrate is not an integer: {source['bitrate']!r}"
                ) from None
    return None


def _configured_by() -> str:
    """Where python-can's configured interface comes from, for an error message."""
    env = can.util.load_environment_config()
    if env.get("interface"):
        return f"CAN_INTERFACE={env['interface']}"
    if can.rc.get("interface"):
        return f"can.rc interface={can.rc['interface']!r}"
    return "its config file: ~/.canrc, ~/.can or /etc/can.conf"


def resolve_bus_kwargs(explicit: dict[str, Any] | None = None) -> dict[str, Any]:
    """Complete ``explicit`` bus options from python-can's config, then hilbridge's default.

    Parameters
    ----------
    explicit : dict, optional
        Options given by the user (``interface``, ``channel``, ``bitrate``, ...).

    Returns
    -------
    dict
        Keyword arguments for :func:`open_bus`, always with ``interface`` set.
    """
    kwargs = dict(explicit or {})
    if kwargs.get("interface"):
        return kwargs
    configured: dict[str, Any] = {}
    # python-can raises for "no interface anywhere" as for a typo: only a named one is checked
    if _python_can_names_an_interface():
        try:
            configured = dict(can.util.load_config(config=dict(kwargs)))
        except can.CanInterfaceNotImplementedError as exc:
            # a typo in CAN_INTERFACE or a config file is an error, not a run on another bus
            raise BusError(
                f"python-can's configuration ({_configured_by()}) names an interface python-can "
                f"does not have: {exc} (fix it, or give -i/--interface)"
            ) from exc
    if configured.get("interface"):
        # python-can's config names the interface: let can.Bus read it the same way
        return kwargs
    default = default_bus_kwargs()
    if "channel" in kwargs:
        default.pop("channel")
    default.update(kwargs)
    return default


def open_bus(**kwargs: Any) -> can.BusABC:
    """Open a bus with python-can (``can.Bus(**kwargs)``), after :func:`resolve_bus_kwargs`.

    Raises
    ------
    BusError
        If the interface cannot be opened (the message names interface and channel; the
        backend's exception is the ``__cause__``).
    """
    resolved = resolve_bus_kwargs(kwargs)
    try:
        return can.Bus(**resolved)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        # python-can's own errors (e.g. "Unknown interface type") do not say which bus
        raise BusError(
            f"cannot open CAN bus {describe(resolved)}: {exc}{_hint(resolved, exc)}",
            getattr(exc, "error_code", None) if isinstance(exc, can.CanError) else None,
        ) from exc


def _os_errno(exc: BaseException | None) -> int | None:
    """The errno of ``exc`` or of the OSError it was raised from, if any."""
    while exc is not None:
        if isinstance(exc, OSError) and exc.errno is not None:
            return exc.errno
        exc = exc.__cause__ or exc.__context__
    return None


def _hint(bus: dict[str, Any], exc: BaseException) -> str:
    """What to do about a SocketCAN bus that does not open (appended to the error)."""
    if bus.get("interface") != "socketcan":
        return ""
    code = _os_errno(exc)
    if code == errno.EAFNOSUPPORT or not hasattr(socket, "AF_CAN"):
        return (
            "; this kernel has no SocketCAN (CAN_RAW): run it where the kernel has, e.g. in "
            "the vcan VM: hil/with-vcan hilbridge ... (docs/vcan.md), or use -i virtual"
        )
    if code == errno.ENODEV:
        channel = bus.get("channel", "")
        return (
            f"; no network interface {channel!r}: bring it up with "
            f"hil/can-up {channel} (a vcan* name makes a virtual one)"
        )
    return ""


def bus_from_args(args: argparse.Namespace) -> can.BusABC:
    """Open the bus described by parsed options (see :func:`bus_kwargs_from_args`)."""
    return open_bus(**bus_kwargs_from_args(args))


def describe(kwargs: dict[str, Any]) -> str:
    """Return a short human-readable name of a bus, e.g. ``"socketcan:vcan0"``."""
    interface = kwargs.get("interface") or "(python-can config)"
    channel = kwargs.get("channel")
    return f"{interface}:{channel}" if channel is not None else str(interface)


def is_in_process(kwargs: dict[str, Any]) -> bool:
    """True for python-can's ``virtual`` interface (nodes must share one process)."""
    interface = kwargs.get("interface")
    if not interface:
        try:
            interface = can.util.load_config(config=dict(kwargs)).get("interface")
        except can.CanInterfaceNotImplementedError:
            return False
    return interface == "virtual"


def open_reopening_bus(**kwargs: Any) -> ReopeningBus:
    """:func:`open_bus`, wrapped in a :class:`ReopeningBus` that reopens it the same way.

    Raises
    ------
    BusError
        The bus cannot be opened at all (the first open is not retried).
    """
    return ReopeningBus(lambda: open_bus(**kwargs))


# --------------------------------------------------------------------------- faults


def classify_can_error(exc: BaseException, bus: can.BusABC | None = None) -> str:
    """Name a transport fault for :meth:`hilbridge.core.safety.SafetyMonitor.on_transport_fault`.

    Returns ``"tx_full"`` (ENOBUFS: TX queue full), ``"interface_down"`` (ENETDOWN, ENODEV,
    ENXIO: the interface went away), ``"bus_off"`` (the bus reports BusState.ERROR or the
    error says bus-off), else ``"send_failed"``.
    """
    code = getattr(exc, "error_code", None)
    if code is None:
        code = getattr(exc, "errno", None)
    if code is None and isinstance(exc.__cause__, OSError):
        code = exc.__cause__.errno
    if code == errno.ENOBUFS:
        return "tx_full"
    if code in (errno.ENETDOWN, errno.ENODEV, errno.ENXIO):
        return "interface_down"
    state = None
    if bus is not None:
        try:
            state = bus.state
        except Exception:  # noqa: BLE001 - a backend without state support
            state = None
    if state == can.BusState.ERROR or "bus-off" in str(exc).lower():
        return "bus_off"
    return "send_failed"


class ReopeningBus(can.BusABC):
    """A bus that survives its interface going down: closes it and reopens it with backoff.

    The one reopen path of hilbridge: the controller command opens its bus with
    :func:`open_reopening_bus`, and the fault scenarios wrap their faulty bus in it. A send or
    receive that fails with "interface down" or "bus-off" (:func:`classify_can_error`)
    closes the inner bus, re-raises once (so the node reports the transport fault and its
    safety monitor stops the robot), and from then on every call tries to reopen when the
    next :class:`~hilbridge.core.safety.Backoff` delay has passed. While the bus is down,
    ``send`` raises ``CanOperationError`` (ENETDOWN) and ``recv`` waits out its timeout
    (never busy-loops) and returns None. Other errors (TX queue full) pass through.

    Parameters
    ----------
    factory : callable
        Opens the inner bus (the transport's ``open_bus``); may raise ``can.CanError`` or
        ``OSError`` while the interface is still down.
    backoff : Backoff, optional
        Reopen delays (default ``Backoff()``: 50 ms doubling to 2 s).
    clock : callable
        Monotonic time (s) for the backoff schedule.

    Attributes
    ----------
    reopen_attempts, reopens : int
        Attempts made / successful reopens.
    down_reason : str or None
        Why the bus is down (None while it is up).
    """

    def __init__(
        self,
        factory: Callable[[], can.BusABC],
        backoff: Backoff | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        **kwargs: object,
    ) -> None:
        self.factory = factory
        self.backoff = backoff if backoff is not None else Backoff()
        self.clock = clock
        self.reopen_attempts = 0
        self.reopens = 0
        self.down_reason: str | None = None
        self._attempt = 0
        self._next_try = 0.0
        self._lock = threading.RLock()
        self.inner: can.BusABC | None = factory()
        # the inner bus's, so that code asking "is this SocketCAN?" gets its answer
        self.channel_info = getattr(self.inner, "channel_info", "?")
        super().__init__(channel=getattr(self.inner, "channel", None), **kwargs)  # type: ignore[arg-type]

    @property
    def last_send_dropped(self) -> bool:
        """The inner bus dropped the last frame sent (a :class:`FaultyBus` inside)."""
        return bool(getattr(self.inner, "last_send_dropped", False))

    @property
    def is_up(self) -> bool:
        """True while an inner bus is open."""
        return self.inner is not None

    def _went_down(self, reason: str) -> None:
        with self._lock:
            inner, self.inner = self.inner, None
            self.down_reason = reason
            self._attempt = 0
            self._next_try = self.clock() + self.backoff.delay(0)
        if inner is not None:
            try:
                inner.shutdown()
            except Exception:  # noqa: BLE001 - a broken interface may fail to close too
                log.debug("closing a failed bus raised", exc_info=True)

    def _try_reopen(self) -> bool:
        with self._lock:
            if self.inner is not None:
                return True
            if self.clock() < self._next_try:
                return False
            self.reopen_attempts += 1
            try:
                self.inner = self.factory()
            except (can.CanError, OSError) as exc:
                self._attempt += 1
                self._next_try = self.clock() + self.backoff.delay(self._attempt)
                log.debug("reopen attempt %d failed: %s", self.reopen_attempts, exc)
                return False
            self.reopens += 1
            self.down_reason = None
            if self._filters:
                self.inner.set_filters(self._filters)  # the new socket has none
            log.warning("bus reopened after %d attempt(s)", self._attempt + 1)
            return True

    def _fatal(self, exc: BaseException) -> str | None:
        reason = classify_can_error(exc, self.inner)
        return reason if reason in ("interface_down", "bus_off") else None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send, or raise CanOperationError (ENETDOWN) while down and not yet reopened."""
        if not self._try_reopen():
            raise can.CanOperationError(
                f"bus down ({self.down_reason}), reopening", error_code=errno.ENETDOWN
            )
        inner = self.inner
        assert inner is not None
        try:
            inner.send(msg, timeout)
        except can.CanError as exc:
            reason = self._fatal(exc)
            if reason is not None:
                self._went_down(reason)
            raise

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._try_reopen():
            wait = max(0.0, self._next_try - self.clock())
            time.sleep(min(wait, timeout) if timeout is not None else wait)
            if not self._try_reopen():
                return None, False
        inner = self.inner
        assert inner is not None
        try:
            msg = inner.recv(timeout)
        except can.CanError as exc:
            self._went_down(self._fatal(exc) or "interface_down")
            raise
        return msg, True  # the inner bus applied the filters

    def _apply_filters(self, filters: can.typechecking.CanFilters | None) -> None:
        inner = self.inner
        if inner is not None:
            inner.set_filters(filters)

    @property
    def state(self) -> can.BusState:
        """ERROR while down, else the inner bus's state."""
        inner = self.inner
        return can.BusState.ERROR if inner is None else inner.state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        if self.inner is not None:
            self.inner.state = new_state

    def shutdown(self) -> None:
        """Shut down the inner bus (if open) and this wrapper."""
        if self._is_shutdown:
            return
        with self._lock:
            inner, self.inner = self.inner, None
        try:
            if inner is not None:
                inner.shutdown()
        finally:
            super().shutdown()
