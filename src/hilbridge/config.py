"""One TOML configuration file -> the frozen, validated parameter dataclasses.

The file has one optional table per :class:`Config` field; nested dataclasses are nested
tables (``[controller.observer]``). The loader is generic: it walks the dataclasses' fields
and type hints, so any parameter added to the core is configurable without touching this
module, and :func:`default_toml` prints a commented default generated from the same
dataclasses (their defaults and field docs), so the documented default cannot drift.

Errors are :class:`ConfigError`, whose message starts with the file and the dotted field::

    robot.toml: controller.observer.l_oo: unknown key; did you mean l_o?
    robot.toml: controller.rate_hz: expected a number, got 'fast' (str)
    robot.toml: controller.observer.l_o: must be > l_a (0.2), got 0.1

The last kind is the dataclass's own :class:`~hilbridge.core.params.ParameterError`,
re-raised with the path of the table it was built from.

This module also holds the two parameter sets that are not numerics, :class:`BusParams` and
:class:`TimingParams` (the process that runs the controller applies the latter:
:func:`hilbridge.commands.controller.apply_timing`).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import difflib
import enum
import inspect
import json
import math
import os
import re
import textwrap
import tomllib
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

from hilbridge.core.drive import DriveParams, RobotParams
from hilbridge.core.model_error import ModelError
from hilbridge.core.params import ControllerParams, NoiseParams, ParameterError
from hilbridge.core.safety import SafetyParams
from hilbridge.drives.config import DrivesConfig
from hilbridge.errors import HilbridgeError

__all__ = [
    "BusParams",
    "Config",
    "ConfigError",
    "TimingParams",
    "add_config_arguments",
    "apply_overrides",
    "config_from_args",
    "default_toml",
    "from_mapping",
    "load_config",
    "parse_override",
    "to_mapping",
    "upgrade_recorded",
    "RETIRED_KEYS",
    "ADDED_KEYS",
    "RetiredKey",
]

T = TypeVar("T")


class ConfigError(HilbridgeError, ValueError):
    """A configuration that cannot be loaded.

    Parameters
    ----------
    field : str
        Dotted path of the offending key (``"controller.observer.l_o"``); ``""`` for
        file-level errors (missing file, TOML syntax).
    message : str
        What is wrong, with the value that was given.
    source : str or None
        The file it came from, when there is one.
    """

    def __init__(self, field: str, message: str, source: str | None = None) -> None:
        self.field = field
        self.message = message
        self.source = source
        parts = [p for p in (source, field) if p]
        super().__init__(": ".join([*parts, message]))


# --------------------------------------------------------------------------- own parameters


@dataclass(frozen=True)
class BusParams:
    """Which CAN bus a node opens (passed to python-can by :mod:`hilbridge.transport`).

    Attributes
    ----------
    interface : str
        python-can interface name: "socketcan" on a board, "virtual" in-process; "auto"
        lets the transport choose (python-can's config / CAN_* environment, else
        socketcan vcan0 when it exists, else virtual).
    channel : str
        Interface channel, e.g. "can0" or "vcan0"; "auto" takes the transport's choice.
    bitrate : int
        Nominal bit rate (bit/s). Must match the drives; hil/can-up sets it on the link.
    fd : bool
        Use CAN FD frames (the DBC's frames are classic CAN; off unless the drives need FD).
    data_bitrate : int
        CAN FD data-phase bit rate (bit/s); used only when fd is true.
    """

    interface: str = "auto"
    channel: str = "auto"
    bitrate: int = 500_000
    fd: bool = False
    data_bitrate: int = 2_000_000

    def __post_init__(self) -> None:
        if not self.interface.strip():
            raise ParameterError("bus.interface", "must not be empty")
        if not self.channel.strip():
            raise ParameterError("bus.channel", "must not be empty")
        # ISO 11898: classic CAN up to 1 Mbit/s; below 10 kbit/s no controller syncs
        if not 10_000 <= self.bitrate <= 1_000_000:
            raise ParameterError(
                "bus.bitrate", f"must be in [10000, 1000000] bit/s, got {self.bitrate}"
            )
        if self.fd and not self.bitrate <= self.data_bitrate <= 12_000_000:
            raise ParameterError(
                "bus.data_bitrate",
                f"must be in [bitrate ({self.bitrate}), 12000000] bit/s, got {self.data_bitrate}",
            )

    def bus_kwargs(self) -> dict[str, Any]:
        """Keyword arguments for :func:`hilbridge.transport.open_bus`.

        Returns
        -------
        dict
            ``interface``, ``channel``, ``bitrate`` (and ``fd``, ``data_bitrate`` for FD);
            "auto" entries are left out so that the transport resolves them.
        """
        kwargs: dict[str, Any] = {}
        if self.interface != "auto":
            kwargs.update(interface=self.interface, bitrate=self.bitrate)
            if self.fd:
                kwargs.update(fd=True, data_bitrate=self.data_bitrate)
        if self.channel != "auto":
            kwargs["channel"] = self.channel
        return kwargs


@dataclass(frozen=True)
class TimingParams:
    """How a node is scheduled.

    Attributes
    ----------
    mode : str
        "realtime": tick on the wall clock / on arriving frames; "lockstep": the runner
        advances both nodes one sensor period at a time (deterministic, as fast as possible);
        "auto": lockstep on python-can's in-process virtual bus, real time on any other.
    sched_fifo : int
        SCHED_FIFO priority 1..99 for the controller process; 0 leaves the default
        scheduler. Needs CAP_SYS_NICE or a unit with CPUSchedulingPolicy=fifo.
    cpu_affinity : list of int
        CPUs the process may run on (e.g. [3] on an isolated core); empty = no pinning.
    mlock : bool
        Lock all current and future memory (mlockall) so page faults cannot stall a tick;
        needs LimitMEMLOCK=infinity in the unit (or CAP_IPC_LOCK).
    """

    mode: Literal["auto", "realtime", "lockstep"] = "auto"
    sched_fifo: int = 0
    cpu_affinity: tuple[int, ...] = ()
    mlock: bool = False

    def __post_init__(self) -> None:
        if self.mode not in ("auto", "realtime", "lockstep"):
            raise ParameterError(
                "timing.mode", f"must be 'auto', 'realtime' or 'lockstep', got {self.mode!r}"
            )
        if not 0 <= self.sched_fifo <= 99:
            raise ParameterError(
                "timing.sched_fifo", f"must be 0 (off) or a priority 1..99, got {self.sched_fifo}"
            )
        for cpu in self.cpu_affinity:
            if cpu < 0:
                raise ParameterError("timing.cpu_affinity", f"CPU numbers must be >= 0, got {cpu}")
        if len(set(self.cpu_affinity)) != len(self.cpu_affinity):
            raise ParameterError("timing.cpu_affinity", f"repeats a CPU: {list(self.cpu_affinity)}")


@dataclass(frozen=True)
class Config:
    """Everything one TOML file configures; every table is optional.

    The sensor rate is stored once, as ``controller.rate_hz``: the controller runs on every
    position frame, and the nodes give the same rate to the virtual robot's sensor and the
    safety monitor.

    Attributes
    ----------
    controller : ControllerParams
        Controller: control law, rate, geometry, observer, gains, prefilter, limits, path.
    safety : SafetyParams
        Controller safety monitor: sensor timeouts, plausibility tests, recovery.
    drive : DriveParams
        Drive units of the virtual robot (speed lag, limits, command watchdog).
    robot : RobotParams
        Virtual robot: initial pose, integration substeps, sensor rate.
    noise : NoiseParams
        Measurement noise added by the virtual robot's localisation sensor.
    model_error : ModelError
        What the virtual robot (and the offline sim of ``hilbridge sweep``) does that the
        controller's model does not: per-wheel drive, radius and steering errors, slip,
        sensor latency and rate error. All zero by default.
    bus : BusParams
        CAN bus the nodes open.
    timing : TimingParams
        Scheduling: real time or lockstep, SCHED_FIFO, CPU affinity, mlock.
    drives : DrivesConfig
        Drive protocol (our DBC frames, CiA 402 or ODrive), node IDs, scaling and limits of
        both axes of each wheel, heartbeat and watchdog times (docs/drives.md).
    """

    controller: ControllerParams = field(default_factory=ControllerParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    drive: DriveParams = field(default_factory=DriveParams)
    robot: RobotParams = field(default_factory=RobotParams)
    noise: NoiseParams = field(default_factory=NoiseParams)
    model_error: ModelError = field(default_factory=ModelError)
    bus: BusParams = field(default_factory=BusParams)
    timing: TimingParams = field(default_factory=TimingParams)
    drives: DrivesConfig = field(default_factory=DrivesConfig)


# --------------------------------------------------------------------------- generic loader


def _describe(value: object) -> str:
    return f"{value!r} ({type(value).__name__})"


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _merge_path(prefix: str, inner: str) -> str:
    """Prefix a dataclass's own error field with the table path, without doubling it.

    ``("controller.observer", "l_o")`` and ``("controller.observer", "observer.l_o")``
    both give ``"controller.observer.l_o"``.
    """
    if not prefix:
        return inner
    if not inner:
        return prefix
    outer_parts, inner_parts = prefix.split("."), inner.split(".")
    for k in range(min(len(outer_parts), len(inner_parts) - 1), 0, -1):
        if outer_parts[-k:] == inner_parts[:k]:
            return ".".join(outer_parts + inner_parts[k:])
    return ".".join(outer_parts + inner_parts)


def _hints(cls: type) -> dict[str, Any]:
    """Resolved type hints of a dataclass.

    When a hint cannot be resolved (a name imported only under TYPE_CHECKING), the field's
    type is taken from its default if that is a plain scalar, else it is not checked here.
    """
    try:
        return typing.get_type_hints(cls)
    except Exception:
        hints: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            default = f.default
            if isinstance(f.type, type):
                hints[f.name] = f.type
            elif type(default) in (bool, int, float, str):
                hints[f.name] = type(default)
            else:
                hints[f.name] = Any
        return hints


def _init_fields(cls: type) -> list[dataclasses.Field[Any]]:
    return [f for f in dataclasses.fields(cls) if f.init]


def _convert(tp: Any, value: object, path: str) -> Any:
    """Check a TOML value against a type hint and convert it (arrays -> tuples, ...)."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)

    if tp is Any or tp is object:
        return value
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(path, f"expected a table, got {_describe(value)}")
        return _build(tp, value, path)
    if origin is Literal:
        if value not in args or type(value) not in {type(a) for a in args}:
            choices = ", ".join(repr(a) for a in args)
            raise ConfigError(path, f"must be one of {choices}, got {_describe(value)}")
        return value
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        if value is None and len(options) < len(args):
            return None
        errors = []
        for option in options:
            try:
                return _convert(option, value, path)
            except ConfigError as exc:
                errors.append(exc.message)
        raise ConfigError(path, " or ".join(dict.fromkeys(errors)))
    if origin in (tuple, list, Sequence, typing.Sequence) or tp in (tuple, list):
        if isinstance(value, str) or not isinstance(value, list | tuple):
            raise ConfigError(path, f"expected an array, got {_describe(value)}")
        if origin is tuple and args and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                raise ConfigError(path, f"expected an array of {len(args)} items, got {len(value)}")
            pairs = enumerate(zip(args, value, strict=True))
            items = [_convert(a, v, f"{path}[{i}]") for i, (a, v) in pairs]
        else:
            item_tp = args[0] if args else Any
            items = [_convert(item_tp, v, f"{path}[{i}]") for i, v in enumerate(value)]
        return list(items) if origin is list or tp is list else tuple(items)
    if origin in (dict, Mapping, typing.Mapping) or tp is dict:
        if not isinstance(value, Mapping):
            raise ConfigError(path, f"expected a table, got {_describe(value)}")
        val_tp = args[1] if len(args) == 2 else Any
        return {str(k): _convert(val_tp, v, _join(path, str(k))) for k, v in value.items()}
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        if isinstance(value, tp):
            return value
        if isinstance(value, str) and value.upper() in tp.__members__:
            return tp.__members__[value.upper()]
        if isinstance(value, str) and value in tp.__members__:
            return tp.__members__[value]
        try:
            return tp(value)
        except ValueError:
            choices = ", ".join(repr(m.name.lower()) for m in tp)
            raise ConfigError(path, f"must be one of {choices}, got {_describe(value)}") from None
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, f"expected true or false, got {_describe(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(path, f"expected an integer, got {_describe(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(path, f"expected a number, got {_describe(value)}")
        if isinstance(value, float) and math.isnan(value):
            raise ConfigError(path, "expected a number, got nan")
        try:
            return float(value)
        except OverflowError:  # an integer beyond the float range
            raise ConfigError(
                path, f"out of range, got an integer of {len(str(value))} digits"
            ) from None
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, f"expected a string, got {_describe(value)}")
        return value
    if isinstance(tp, type) and issubclass(tp, Path):
        if not isinstance(value, str | os.PathLike):
            raise ConfigError(path, f"expected a path string, got {_describe(value)}")
        return tp(value)
    if isinstance(tp, type):
        if not isinstance(value, tp):
            raise ConfigError(path, f"expected {tp.__name__}, got {_describe(value)}")
        return value
    return value  # an exotic hint (TypeVar, Callable, ...): let the dataclass check it


@dataclass(frozen=True)
class RetiredKey:
    """A key that is no longer a setting (:data:`RETIRED_KEYS`).

    Attributes
    ----------
    now : str
        What gives its value now, e.g. ``"1 / controller.rate_hz"``.
    derive : callable
        That value, computed from a :class:`Config`.
    """

    now: str
    derive: Callable[[Config], float]


#: Keys that are no longer settings (dotted, from the top of the file), with what gives
#: their value now. A configuration file or ``--set`` with one is refused; a log's sidecar
#: recorded before a key retired has it dropped by :func:`upgrade_recorded`, with a note.
RETIRED_KEYS: dict[str, RetiredKey] = {
    # retired when the rate was stored once (sidecars of hilbridge-runlog/1 up to 302f049)
    "robot.sensor_rate_hz": RetiredKey("controller.rate_hz", lambda c: c.controller.rate_hz),
    "safety.sensor_period": RetiredKey(
        "1 / controller.rate_hz", lambda c: 1.0 / c.controller.rate_hz
    ),
}


#: Settings added since the first sidecars whose default is not what a recording without
#: them did, with the value that is (dotted, from the top). :func:`upgrade_recorded` puts it
#: in a recorded table that lacks the key, with a note, so that a re-run does what the run did.
ADDED_KEYS: dict[str, object] = {
    # the reference stood still during stops from issue 15 on; before, it ran on
    "controller.trajectory.on_stop": "catch_up",
    # CiA 402 traction in counts/s from issue 12's velocity-unit change on; before, rpm
    "drives.cia402_speed_unit": "rpm",
}


def upgrade_recorded(
    table: Mapping[str, object], prefix: str = "config"
) -> tuple[dict[str, Any], tuple[str, ...]]:
    """A configuration table recorded by an older hilbridge, made loadable.

    A log's sidecar records the whole configuration (``run.config``, :func:`to_mapping`);
    a key retired since (:data:`RETIRED_KEYS`) would make it fail to load. Each one is
    dropped with a note that gives its recorded value and the value this hilbridge derives
    instead, and says so when the two disagree (a recording from an inconsistent
    configuration: what it did then is not what a re-run does now). Nothing else changes;
    :func:`from_mapping` reports any other problem of the table. A setting added since whose
    default is not what the recording did (:data:`ADDED_KEYS`) is put in with that value,
    also with a note.

    Parameters
    ----------
    table : Mapping
        The recorded :class:`Config` table (not modified).
    prefix : str
        Dotted path of ``table`` in the notes (the sidecar's ``"config"``).

    Returns
    -------
    table : dict
        A copy without the retired keys.
    notes : tuple of str
        One per key added or dropped (empty when the table was already current).
    """
    upgraded: dict[str, Any] = _copy_tables(table)
    added: list[str] = []
    for key, then in ADDED_KEYS.items():
        *parents, name = key.split(".")
        sub: Any = upgraded
        for part in parents:
            sub = sub.get(part) if isinstance(sub, dict) else None
        if isinstance(sub, dict) and name not in sub:  # the table is there, the key is not
            sub[name] = then
            added.append(
                f"{_join(prefix, key)} = {then!r} added: recorded before the setting "
                "existed, and that is what the run did"
            )
    dropped: list[tuple[str, object]] = []
    for key in RETIRED_KEYS:
        section, name = key.split(".")
        sub = upgraded.get(section)
        if isinstance(sub, dict) and name in sub:
            dropped.append((key, sub.pop(name)))
    if not dropped:
        return upgraded, tuple(added)
    try:
        current: Config | None = from_mapping(Config, upgraded, prefix)
    except ConfigError:
        current = None  # the caller's loader reports it
    notes = []
    for key, value in dropped:
        retired = RETIRED_KEYS[key]
        where = _join(prefix, key)
        if current is None:
            notes.append(f"{where} = {value!r} dropped: no longer a setting ({retired.now})")
            continue
        derived = retired.derive(current)
        same = (
            isinstance(value, int | float)
            and not isinstance(value, bool)
            and math.isclose(value, derived, rel_tol=1e-6)
        )
        if same:
            notes.append(
                f"{where} = {value!r} dropped: no longer a setting, {retired.now} "
                f"= {derived:g} gives the same"
            )
        else:
            notes.append(
                f"{where} = {value!r} dropped: no longer a setting, and it DISAGREES with "
                f"{retired.now} = {derived:g}, which is used instead"
            )
    return upgraded, (*added, *notes)


def _copy_tables(table: Mapping[str, object]) -> dict[str, Any]:
    """A copy of nested tables (the values other than tables are shared)."""
    return {k: _copy_tables(v) if isinstance(v, Mapping) else v for k, v in table.items()}


def _build(cls: type[T], table: Mapping[str, object], prefix: str) -> T:
    fields = {f.name: f for f in _init_fields(cls)}
    for key in table:
        retired = RETIRED_KEYS.get(_join(prefix, str(key)))
        if retired is not None:
            raise ConfigError(
                _join(prefix, str(key)),
                f"not a setting: its value is {retired.now} now",
            )
        if key not in fields:
            close = difflib.get_close_matches(str(key), fields, n=1, cutoff=0.6)
            hint = f"did you mean {close[0]}?" if close else f"known: {', '.join(fields)}"
            raise ConfigError(_join(prefix, str(key)), f"unknown key; {hint}")
    hints = _hints(cls)
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        path = _join(prefix, name)
        if name in table:
            kwargs[name] = _convert(hints.get(name, Any), table[name], path)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(path, "required key missing")
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except ParameterError as exc:
        inner = str(getattr(exc, "field", "") or "")
        message = str(exc)
        if inner and message.startswith(inner + ":"):
            message = message[len(inner) + 1 :].strip()
        raise ConfigError(_merge_path(prefix, inner), message) from exc
    except (ValueError, TypeError) as exc:
        raise ConfigError(prefix or cls.__name__, str(exc)) from exc


def from_mapping(cls: type[T], table: Mapping[str, object], prefix: str = "") -> T:
    """Build and validate dataclass ``cls`` from a (TOML) table.

    Parameters
    ----------
    cls : type
        A dataclass; nested dataclass fields take nested tables.
    table : Mapping
        Keys are field names; missing keys take the field's default.
    prefix : str
        Dotted path of ``table`` itself, for error messages.

    Raises
    ------
    ConfigError
        Unknown key (with a suggestion), wrong type, or the dataclass's own validation
        error, each naming the dotted field.
    """
    if not isinstance(table, Mapping):
        raise ConfigError(prefix, f"expected a table, got {_describe(table)}")
    return _build(cls, table, prefix)


def load_config(path: str | os.PathLike[str] | None) -> Config:
    """Read and validate one TOML configuration file.

    Parameters
    ----------
    path : str, PathLike or None
        The file; ``None`` gives the defaults (:class:`Config` ``()``).

    Raises
    ------
    ConfigError
        The file cannot be read, is not valid TOML (line and column given), or a value is
        wrong (the dotted field is named).
    """
    if path is None:
        return Config()
    source = os.fspath(path)
    try:
        data = Path(source).read_bytes()
    except FileNotFoundError:
        raise ConfigError("", "no such file", source) from None
    except IsADirectoryError:
        raise ConfigError("", "is a directory, not a TOML file", source) from None
    except OSError as exc:
        raise ConfigError("", f"cannot read: {exc.strerror or exc}", source) from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ConfigError("", f"not UTF-8 text (byte {exc.start}, line {line})", source) from None
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # the message already ends with "(at line L, column C)"
        raise ConfigError("", f"TOML syntax error: {exc}", source) from None
    except ValueError as exc:  # tomllib lets int() errors through (over 4300 digits)
        raise ConfigError("", f"invalid TOML value: {exc}", source) from None
    try:
        return from_mapping(Config, table)
    except ConfigError as exc:
        raise ConfigError(exc.field, exc.message, source) from exc


# --------------------------------------------------------------------------- overrides


def to_mapping(obj: object) -> dict[str, Any]:
    """A dataclass as a nested table of TOML-compatible values (the inverse of loading)."""
    if not (dataclasses.is_dataclass(obj) and not isinstance(obj, type)):
        raise TypeError(f"expected a dataclass instance, got {type(obj).__name__}")
    return {f.name: _plain(getattr(obj, f.name)) for f in _init_fields(type(obj))}


def _plain(value: object) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_mapping(value)
    if isinstance(value, enum.Enum):
        return value.name.lower()
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def parse_override(text: str) -> tuple[str, object]:
    """Parse ``"section.key=VALUE"`` (VALUE in TOML syntax; a bare word is a string).

    >>> parse_override("controller.rate_hz=50")
    ('controller.rate_hz', 50)
    >>> parse_override("bus.channel=can0")
    ('bus.channel', 'can0')
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(key, f"expected KEY=VALUE, got {text!r}")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except ValueError:  # TOMLDecodeError, or an int() error from tomllib
        value = raw  # a bare word such as can0 or socketcan
    return key, value


def apply_overrides(config: Config, /, **dotted: object) -> Config:
    """A copy of ``config`` with dotted keys replaced, re-validated as a whole.

    Keys are dotted paths, passed with ``**``; a value of None means "not given" (an
    argparse default) and is skipped::

        cfg = apply_overrides(cfg, **{"bus.channel": args.channel, "controller.rate_hz": 50})

    Raises
    ------
    ConfigError
        Unknown path or invalid value, naming the dotted field.
    """
    table = to_mapping(config)
    changed = False
    for key, value in dotted.items():
        if value is None:
            continue
        parts = key.split(".")
        node: Any = table
        for i, part in enumerate(parts[:-1]):
            child = node.get(part) if isinstance(node, dict) else None
            if not isinstance(child, dict):
                # let the loader report the unknown key with its suggestion
                child = node.setdefault(part, {}) if isinstance(node, dict) else None
                if child is None or not isinstance(child, dict):
                    raise ConfigError(".".join(parts[: i + 1]), "is not a table")
            node = child
        node[parts[-1]] = _plain(value)
        changed = True
    if not changed:
        return config
    return from_mapping(Config, table)


def add_config_arguments(parser: argparse.ArgumentParser) -> Any:
    """Add ``--config FILE`` and repeatable ``--set KEY=VALUE`` to a command's parser.

    Returns the argument group ("configuration") they are in.
    """
    group = parser.add_argument_group("configuration")
    group.add_argument(
        "--config",
        metavar="FILE",
        default=None,
        help="TOML configuration file (see `hilbridge config --default`)",
    )
    group.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        dest="config_set",
        help="override one setting, e.g. --set controller.rate_hz=50 (repeatable)",
    )
    return group


def config_from_args(args: argparse.Namespace, **dotted: object) -> Config:
    """The config of ``--config`` with ``--set`` overrides, then ``dotted`` (flags) on top."""
    config = load_config(getattr(args, "config", None))
    sets = dict(parse_override(s) for s in getattr(args, "config_set", None) or ())
    source = getattr(args, "config", None)
    try:
        return apply_overrides(config, **sets, **dotted)
    except ConfigError as exc:
        where = f"{source} + overrides" if source else "overrides"
        raise ConfigError(exc.field, exc.message, where) from exc


# --------------------------------------------------------------------------- default file


_FIELD_SECTIONS = ("Parameters", "Attributes", "Fields", "Other Parameters")


def _numpydoc_fields(doc: str | None) -> dict[str, str]:
    """Field descriptions from numpydoc ``Parameters``/``Attributes`` sections."""
    if not doc:
        return {}
    lines = inspect.cleandoc(doc).splitlines()
    out: dict[str, list[str]] = {}
    current: list[str] = []
    in_section = False
    i = 0
    while i < len(lines):
        line = lines[i]
        nxt = lines[i + 1].strip() if i + 1 < len(lines) else ""
        if line.strip() and not line[0].isspace() and re.fullmatch(r"-{3,}", nxt):
            in_section = line.strip() in _FIELD_SECTIONS
            i += 2
            continue
        if in_section and line.strip():
            if not line[0].isspace():
                # "name : type", or "k1, k2 : float" documenting several fields at once
                current = []
                for part in line.split(":", 1)[0].split(","):
                    # "kp (1/s^2)": the name is the first word
                    match = re.match(r"\s*(\w+)", part)
                    if match and match.group(1) not in out:
                        out[match.group(1)] = current
            else:
                current.append(line.strip())
        i += 1
    return {k: " ".join(v) for k, v in out.items() if v}


def _source_fields(cls: type) -> dict[str, str]:
    """Field docs written in the class body: ``#:`` or trailing ``#`` comments, docstrings."""
    try:
        lines, _ = inspect.getsourcelines(cls)
    except (OSError, TypeError):
        return {}
    src = textwrap.dedent("".join(lines))
    try:
        tree = ast.parse(src)
    except SyntaxError:
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    text = src.splitlines()
    out: dict[str, str] = {}
    for i, node in enumerate(body):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        name = node.target.id
        nxt = body[i + 1] if i + 1 < len(body) else None
        if (
            isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            out[name] = " ".join(inspect.cleandoc(nxt.value.value).split())
            continue
        end = text[(node.end_lineno or node.lineno) - 1]
        if "#" in end:
            comment = end.split("#", 1)[1].strip()
            if comment and not comment.startswith(("type:", "noqa")):
                out[name] = comment
                continue
        above: list[str] = []
        j = node.lineno - 2
        while j >= 0 and text[j].strip().startswith("#:"):
            above.insert(0, text[j].strip()[2:].strip())
            j -= 1
        if above:
            out[name] = " ".join(above)
    return out


def _field_docs(cls: type) -> dict[str, str]:
    docs = _numpydoc_fields(cls.__doc__)
    docs.update({k: v for k, v in _source_fields(cls).items() if k not in docs})
    for f in dataclasses.fields(cls):
        meta = f.metadata.get("doc") or f.metadata.get("help")
        if meta:
            docs[f.name] = str(meta)
    return docs


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest repr round-trips exactly
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"no TOML form for {value!r}")


def _type_note(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return "one of " + ", ".join(json.dumps(a) for a in typing.get_args(tp))
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return "one of " + ", ".join(json.dumps(m.name.lower()) for m in tp)
    return ""


def _plain_text(text: str) -> str:
    """Docstring markup -> comment text: ``x`` -> `x`, :class:`~a.B` -> B."""
    text = re.sub(r":\w+:`~[\w.]*?(\w+)`", r"\1", text)
    text = re.sub(r":\w+:`([^`]+)`", r"\1", text)
    return text.replace("``", "`")


def _wrap_comment(text: str) -> list[str]:
    return [f"# {line}" for line in textwrap.wrap(_plain_text(text), 94)]


def _emit(obj: object, path: str, out: list[str], section_doc: str = "") -> None:
    cls = type(obj)
    docs = _field_docs(cls)
    hints = _hints(cls)
    scalars: list[dataclasses.Field[Any]] = []
    tables: list[dataclasses.Field[Any]] = []
    for f in _init_fields(cls):
        value = getattr(obj, f.name)
        is_table = dataclasses.is_dataclass(value) and not isinstance(value, type)
        (tables if is_table else scalars).append(f)
    if path:
        out.append("")
        out.append(f"[{path}]")
        # the parent's field doc, else the first paragraph of the class docstring
        summary = section_doc or (inspect.getdoc(cls) or "").split("\n\n", 1)[0]
        if summary:
            out.extend(_wrap_comment(" ".join(summary.split())))
    previous = ""
    for f in scalars:
        value = getattr(obj, f.name)
        note = _type_note(hints.get(f.name, Any))
        doc = docs.get(f.name, "")
        if doc and doc == previous:
            doc = ""  # "l_o, l_a, l_n : float" documents a group once
        else:
            previous = doc
        text = " ".join(p for p in (doc, f"({note})" if note else "") if p)
        out.extend(_wrap_comment(text))
        if value is None:
            out.append(f"# {f.name} =   (unset by default)")
        else:
            out.append(f"{f.name} = {_toml_value(_plain(value))}")
    for f in tables:
        _emit(getattr(obj, f.name), _join(path, f.name), out, docs.get(f.name, ""))


def default_toml(config: Config | None = None) -> str:
    """The commented TOML form of ``config`` (default: the defaults).

    Generated from the dataclasses' fields, values and field docs, so that loading the
    output gives back exactly ``config``.
    """
    config = Config() if config is None else config
    out = [
        "# hilbridge configuration (TOML). Every table and key is optional; a missing key",
        "# takes the default shown here. Check a file with `hilbridge config --check FILE`.",
        "# Units are SI: m, s, rad, m/s, rad/s; bit rates in bit/s.",
    ]
    _emit(config, "", out)
    return "\n".join(out) + "\n"
