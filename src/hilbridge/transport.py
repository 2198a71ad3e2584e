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
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
from typing import Any

import can
import can.cli
import can.util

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
            # a typo in CAN_INTERFACE or a config file must not pass unseen
            log.warning("ignoring python-can's configuration (%s); using hilbridge's default", exc)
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
            f"cannot open CAN bus {describe(resolved)}: {exc}",
            getattr(exc, "error_code", None) if isinstance(exc, can.CanError) else None,
        ) from exc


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
