"""Offline re-run of a recorded run: the log's position frames into the controller again.

No clock and no traffic: the frames come from the log, in log order, and the controller's
clock reads the frames' recorded timestamps. The controller is the node's own code
(:class:`hilbridge.nodes.controller.ControllerNode`: each input frame is given to
:meth:`~hilbridge.nodes.controller.ControllerNode.handle`, the frames it sends, on a
private virtual bus nobody else listens to, are taken from its endpoint's listener), so the
time base of design.md ("Controller time base": ``t`` advances by
``1 + lost`` sensor periods per accepted position frame), the safety monitor, the
plausibility checks and the codec's E2E counters are exactly those of the recorded run.

Which frames are the controller's view
--------------------------------------
The controller sends the wheel commands, its status and its heartbeat (DBC sender
``CONTROLLER``); everything else (position, drive status, robot heartbeat, foreign or
corrupt frames) is its input. A log may hold each frame once (``candump``, the robot's or
the controller's own log) or twice (a sent and a received copy): then the received copies
of the inputs (what the controller got) and the sent copies of the commands are used.

Matching
--------
Every command frame the re-run produces is queued; every recorded command frame is
compared, byte for byte, with the next queued one (first in, first out, so frames still
in flight when the next position was logged match too). A recorded command with nothing
queued means the node's timer ticked (sensor late, or the brake frames sent on exit): the
re-run ticks the timer at that frame's timestamp. A capture of the bus (``candump``) may
hold frames the controller never read: it was behind when it was told to stop, and its
exit brake commands follow them. The re-run then made ticks the log has no commands for;
it is repeated without those frames (``unread_at_exit``), and that is kept only if the
exit brake then matches exactly. Re-run with the recorded controller and
configuration, a lockstep log must give zero mismatches; with another controller or other
gains the comparison is open loop (the positions stay those of the recorded run) and the
RMS difference of speeds and angles per wheel is the useful figure.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import time
from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can

from hilbridge import transport
from hilbridge.codec import (
    COUNTER_MODULO,
    NODE_CONTROLLER,
    Codec,
    DriveUnit,
    PositionFrame,
    Rejection,
    WheelCommandFrame,
)
from hilbridge.config import Config, ConfigError, from_mapping
from hilbridge.core.params import ControllerParams
from hilbridge.core.safety import SafetyParams
from hilbridge.drives.base import Drives, open_drives
from hilbridge.drives.config import DrivesConfig
from hilbridge.errors import HilbridgeError
from hilbridge.logs import dbc_sha256
from hilbridge.nodes.controller import ControllerNode
from hilbridge.sdnotify import SystemdNotifier
from hilbridge.timing import ManualClock

__all__ = [
    "DbcMismatchError",
    "FrameDiff",
    "RerunError",
    "RerunResult",
    "RerunSetup",
    "TimingDecision",
    "check_dbc",
    "decide_timing",
    "controller_view",
    "rerun",
    "setup_from_sidecar",
    "sidecar_timing",
    "single_view",
]


class RerunError(HilbridgeError, ValueError):
    """The log cannot be re-run (no position frames, unusable sidecar, ...)."""


class DbcMismatchError(RerunError):
    """The log was recorded with another DBC than the one given."""


@dataclasses.dataclass(frozen=True)
class RerunSetup:
    """What the controller is re-run with.

    Attributes
    ----------
    params : ControllerParams
    safety : SafetyParams
    lockstep : bool
        The safety monitor's time base: sensor time (lockstep) or the frames' timestamps.
    source : str
        Where the parameters came from (``"sidecar"``, ``"defaults"``, a file name).
    drives : DrivesConfig, optional
        The recorded run's drives (``[drives]``; None: ``dbc``, our own frames, as in a
        sidecar without a configuration). The re-run controller has the protocol's backend
        and its set-point frames are compared. With ``cia402`` / ``odrive`` the re-run
        controller has that backend, fed the recorded drive frames, and its set-point
        frames are compared; the recorded start-up (SDO, NMT) is not re-run: the backend
        takes the axes as started (:meth:`hilbridge.drives.base.Drives.assume_ready`), and
        the controller's frames before the first position frame are not compared.
    """

    params: ControllerParams
    safety: SafetyParams
    lockstep: bool
    source: str
    drives: DrivesConfig | None = None


@dataclasses.dataclass(frozen=True)
class FrameDiff:
    """One command frame where the re-run differs from the log.

    Attributes
    ----------
    tick : int
        Controller tick of the re-run (0 = first), ``-1`` when the re-run produced nothing.
    t : float
        Controller (sensor) time of that tick (s).
    log_index : int
        Index of the recorded frame in the log (``-1``: produced, never recorded).
    timestamp : float
        Recorded timestamp (s).
    arbitration_id : int
    name : str
        DBC message name.
    expected, got : bytes or None
        Recorded and re-run payloads.
    expected_signals, got_signals : dict or None
        The same, decoded (speed m/s, angle rad, enable, brake, counter).
    reason : str
        Why (as far as the re-run can tell).
    """

    tick: int
    t: float
    log_index: int
    timestamp: float
    arbitration_id: int
    name: str
    expected: bytes | None
    got: bytes | None
    expected_signals: dict[str, Any] | None
    got_signals: dict[str, Any] | None
    reason: str = ""

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (payloads as hex)."""
        d = dataclasses.asdict(self)
        d["id"] = f"0x{self.arbitration_id:03X}"
        d["expected"] = self.expected.hex(" ").upper() if self.expected is not None else None
        d["got"] = self.got.hex(" ").upper() if self.got is not None else None
        return d

    def describe(self) -> str:
        """Two or three lines for a terminal."""

        def sig(s: dict[str, Any] | None) -> str:
            if s is None:
                return "-"
            return ", ".join(f"{k}={v}" for k, v in s.items())

        d = self.as_dict()
        return (
            f"first mismatch: tick {self.tick} (t = {self.t:.3f} s), log frame {self.log_index}"
            f" at {self.timestamp:.6f}, {self.name} ({d['id']})\n"
            f"  expected {d['expected']}  [{sig(self.expected_signals)}]\n"
            f"  got      {d['got']}  [{sig(self.got_signals)}]"
            + (f"\n  reason: {self.reason}" if self.reason else "")
        )


@dataclasses.dataclass(frozen=True)
class TimingDecision:
    """How a capture was timed, and why the re-run thinks so.

    Attributes
    ----------
    mode : {"lockstep", "realtime"}
    source : {"sidecar", "option", "auto"}
    rate_hz : float or None
        The sensor rate seen in a real-time capture when it is not the configured one (the
        re-run then uses it), else None.
    evidence : str
        One line for a person.
    """

    mode: str
    source: str
    rate_hz: float | None
    evidence: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return dataclasses.asdict(self)


@dataclasses.dataclass
class RerunResult:
    """Outcome of :func:`rerun`.

    Attributes
    ----------
    ticks : int
        Controller ticks re-run (position frames acted on, plus timer ticks).
    commands : int
        Recorded command frames compared.
    mismatches : int
        Compared frames whose payload differs, plus recorded frames the re-run did not
        produce and produced frames the log does not hold (except the last tick's, which a
        log may end before).
    first_mismatch : FrameDiff or None
    rms : dict
        Per wheel ``{"speed": m/s, "angle": rad}``: RMS of (re-run - recorded) over the
        compared frames, from the decoded values.
    positions, position_rejected, timer_ticks, late_frames : int
        Position frames fed, those the codec rejected, timer ticks inferred, position
        frames too late to act on.
    elapsed_s, ticks_per_s : float
        Wall time of the re-run loop and its rate.
    trailing : int
        Commands of the last tick(s) that the log ended before recording.
    exit_brake : bool
        The log ends with the brake commands the node sends when it stops.
    unread_at_exit : int
        Input frames the recorded controller had not read when it stopped: its exit brake
        commands came without a tick for them (a receive backlog: a node that was behind,
        on a loaded machine, when it was told to stop). Taken as such only when the re-run
        without them matches better (see :func:`rerun`); they are then not re-run.
    recorded : int
        Command frames in the log (compared or not produced by the re-run).
    matched : int
        Of those, the ones the re-run produced bit for bit.
    bit_exact : float
        ``matched / recorded`` (1 when the log has no command).
    mismatch_list : list of FrameDiff
        The mismatches, each with its reason (the first ``MAX_LISTED``).
    reasons : dict
        Mismatches counted by reason.
    reconstructed : list of dict
        Real time: the timer decisions reconstructed from the capture (see :func:`rerun`),
        each with the log index and time of the frame or tick and the reason.
    timing : TimingDecision or None
        How the capture was timed (set by the caller that decided it).
    """

    ticks: int = 0
    commands: int = 0
    mismatches: int = 0
    first_mismatch: FrameDiff | None = None
    rms: dict[str, dict[str, float]] = dataclasses.field(default_factory=dict)
    positions: int = 0
    position_rejected: int = 0
    timer_ticks: int = 0
    late_frames: int = 0
    elapsed_s: float = 0.0
    ticks_per_s: float = 0.0
    trailing: int = 0
    exit_brake: bool = False
    unread_at_exit: int = 0
    recorded: int = 0
    matched: int = 0
    bit_exact: float = 1.0
    mismatch_list: list[FrameDiff] = dataclasses.field(default_factory=list)
    reasons: dict[str, int] = dataclasses.field(default_factory=dict)
    reconstructed: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    timing: TimingDecision | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        d = dataclasses.asdict(self)
        d["first_mismatch"] = self.first_mismatch.as_dict() if self.first_mismatch else None
        d["mismatch_list"] = [m.as_dict() for m in self.mismatch_list]
        d["timing"] = self.timing.as_dict() if self.timing is not None else None
        return d


# --------------------------------------------------------------------------- setup


def setup_from_sidecar(sidecar: dict[str, Any] | None) -> RerunSetup:
    """The controller and safety parameters of the recorded run, from its sidecar.

    The sidecar's ``run.config`` is a :class:`hilbridge.config.Config` table (as
    :func:`hilbridge.config.to_mapping` writes it); ``run.lockstep`` (bool) or
    ``run.mode`` / ``config.timing.mode`` (``"lockstep"``) give the time base. Without a
    sidecar (a ``candump`` log) the defaults are used and the time base is real time.

    Raises
    ------
    RerunError
        The sidecar's configuration does not load (the message names the field).
    """
    if sidecar is None:
        return RerunSetup(ControllerParams(), SafetyParams(), lockstep=False, source="defaults")
    run = _sidecar_table(sidecar, "run")
    table = run.get("config")
    try:
        config = from_mapping(Config, table, "config") if table is not None else Config()
    except ConfigError as exc:
        raise RerunError(f"the sidecar's configuration does not load: {exc}") from exc
    lockstep: Any = run.get("lockstep")
    if lockstep is None:
        mode = run.get("mode") or config.timing.mode  # "auto" only in a config table
        lockstep = mode == "lockstep"
    return RerunSetup(
        config.controller,
        config.safety,
        lockstep=bool(lockstep),
        source="sidecar" if table is not None else "defaults",
        drives=config.drives,
    )


def sidecar_timing(sidecar: dict[str, Any] | None) -> str | None:
    """``"lockstep"`` / ``"realtime"`` as the sidecar records the run, None if it does not.

    Raises
    ------
    RerunError
        The sidecar's ``run`` is not a table.
    """
    if sidecar is None:
        return None
    run = _sidecar_table(sidecar, "run")
    lockstep = run.get("lockstep")
    if lockstep is not None:
        return "lockstep" if lockstep else "realtime"
    mode = run.get("mode")
    if mode is None:
        table = run.get("config")
        timing = table.get("timing") if isinstance(table, dict) else None
        mode = timing.get("mode") if isinstance(timing, dict) else None
    if mode in ("lockstep", "realtime"):
        return str(mode)
    return None


def check_dbc(sidecar: dict[str, Any] | None, codec: Codec) -> None:
    """Refuse a log whose sidecar records another DBC than the codec's.

    Raises
    ------
    DbcMismatchError
    RerunError
        The sidecar's ``dbc`` entry is not a table with a string ``sha256``.
    """
    dbc = _sidecar_table(sidecar or {}, "dbc")
    recorded = dbc.get("sha256")
    if not recorded:
        return
    if not isinstance(recorded, str):
        raise RerunError(f"the sidecar's dbc.sha256 is not a string: {recorded!r}")
    current = dbc_sha256(codec.dbc_path)
    if recorded != current:
        raise DbcMismatchError(
            f"the log was recorded with another DBC ({dbc.get('path')}, sha256 "
            f"{recorded[:12]}...) than {codec.dbc_path} (sha256 {current[:12]}...); "
            "pass that DBC with --dbc"
        )


def _sidecar_table(sidecar: dict[str, Any], key: str) -> dict[str, Any]:
    """``sidecar[key]`` as a dict (``{}`` when absent or null); RerunError otherwise."""
    value = sidecar.get(key) or {}
    if not isinstance(value, dict):
        raise RerunError(f"the sidecar's {key!r} is not a table: {value!r:.60}")
    return value


# --------------------------------------------------------------------------- view


def _controller_ids(
    codec: Codec, drives: Drives | None = None
) -> tuple[frozenset[int], frozenset[int]]:
    """(command ids, every id the controller sends); the backend's (default: ``dbc``'s)."""
    sent = {codec.controller_status_id, codec.heartbeat_ids[NODE_CONTROLLER]}
    if drives is None:
        commands = frozenset(codec.command_ids.values())
    else:
        commands = frozenset(drives.setpoint_ids())
        sent |= drives.sent_ids()
    return commands, frozenset(sent | commands)


def controller_view(
    messages: Sequence[can.Message], codec: Codec, drives: Drives | None = None
) -> list[tuple[int, can.Message, bool]]:
    """The frames of the controller's view, in log order, as ``(index, msg, is_command)``.

    Inputs (frames the controller receives) and the controller's command frames, each once
    (:func:`single_view`); its status and heartbeat frames are left out. The commands are
    the backend's set-point frames (``drives``; default: ``dbc``'s, the codec's
    ``WheelCmd``); with a backend that has a start-up (:attr:`Drives.startup`), the frames
    before the first position frame (the drives' start-up) are left out too.
    """
    commands, sent = _controller_ids(codec, drives)
    view: list[tuple[int, can.Message, bool]] = []
    started = drives is None or not drives.startup
    for i, m in single_view(messages, codec, sent):
        fid = m.arbitration_id
        if fid == codec.position_id:
            started = True
        if m.is_error_frame or fid not in sent:
            if started:
                view.append((i, m, False))
        elif fid in commands and started:
            view.append((i, m, True))
    return view


#: How far apart (frames) the sent and the received copy of one frame may be in a log.
TWIN_WINDOW = 64


def single_view(
    messages: Sequence[can.Message], codec: Codec, sent: frozenset[int] | None = None
) -> list[tuple[int, can.Message]]:
    """Every frame once, in log order, as ``(index, msg)``.

    A log written on both ends holds each frame twice: sent by one node, received by the
    other, a few frames apart, with the same ID and payload (the E2E counter makes payloads
    differ from one frame to the next). Of such twins the controller's copy is kept: the
    sent one for what the controller sends, the received one for everything else. A frame
    without a twin is kept whatever its direction.
    """
    if sent is None:
        _, sent = _controller_ids(codec)
    # (id, payload, flags) -> positions of not yet paired frames, per direction
    pending: dict[tuple[Any, ...], dict[bool, deque[int]]] = {}
    order: deque[tuple[int, tuple[Any, ...], bool]] = deque()  # to forget old frames
    drop = bytearray(len(messages))
    for i, m in enumerate(messages):
        while order and i - order[0][0] > TWIN_WINDOW:
            j, old_key, old_rx = order.popleft()
            old = pending.get(old_key)
            if old is not None:
                if old[old_rx] and old[old_rx][0] == j:
                    old[old_rx].popleft()
                if not old[True] and not old[False]:
                    del pending[old_key]
        key = (m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_error_frame)
        slots = pending.get(key)
        if slots is None:
            slots = pending[key] = {True: deque(), False: deque()}
        other = slots[not m.is_rx]
        if other:
            j = other.popleft()
            keep_rx = not (m.arbitration_id in sent and not m.is_error_frame)
            # drop the copy that is not the controller's
            drop[j if messages[j].is_rx != keep_rx else i] = 1
        else:
            slots[m.is_rx].append(i)
            order.append((i, key, m.is_rx))
    return [(i, m) for i, m in enumerate(messages) if not drop[i]]


# --------------------------------------------------------------------------- the engine


_RUN_IDS = itertools.count()


def _signals(codec: Codec, msg_id: int, data: bytes | None) -> dict[str, Any] | None:
    """Decode one command payload on its own (counter history reset), for reports."""
    if data is None:
        return None
    codec.reset_counters()
    frame = codec.decode(can.Message(arbitration_id=msg_id, data=data, is_extended_id=False))
    if isinstance(frame, Rejection):
        return {"rejected": frame.reason, "detail": frame.detail}
    if isinstance(frame, WheelCommandFrame):
        return {
            "speed": frame.speed,
            "angle": frame.angle,
            "enable": frame.enable,
            "brake": frame.brake,
            "counter": frame.counter,
        }
    return dataclasses.asdict(frame)


#: Real time: how many decisions the re-run may reconstruct from the capture (each one found
#: by re-running up to the first mismatch with the alternative).
MAX_RECONSTRUCTIONS = 50
#: How many decision points before a mismatch are tried (nearest first).
_CANDIDATES = 6
#: Mismatches listed in full in :attr:`RerunResult.mismatch_list`.
MAX_LISTED = 200


def decide_timing(
    messages: Sequence[can.Message], period: float, codec: Codec | None = None
) -> TimingDecision:
    """Decide from a capture alone whether it was recorded in lockstep or in real time.

    Real time: the sensor publishes on a clock, so its frames come a period apart (or whole
    multiples, for missed deadlines), and the bus is idle most of the time between the
    controller's answer and the next frame (at least 60 % of it, median). Lockstep: each frame
    follows the answer to the last as fast as the machine goes (or faster than any sensor).
    A real-time capture whose median spacing is not the configured period gives the rate.

    Parameters
    ----------
    messages : sequence of can.Message
        The capture.
    period : float
        The configured sensor period (s).
    codec : Codec, optional
        For the frame IDs (default: a new one on the default DBC).
    """
    codec = codec if codec is not None else Codec()
    view = controller_view(messages, codec)
    view.sort(key=lambda item: item[1].timestamp)
    pos_id = codec.position_id
    pos: list[float] = []
    last_cmd: list[float] = []  # timestamp of the last command after each position frame
    for _, m, is_cmd in view:
        if not is_cmd and m.arbitration_id == pos_id:
            pos.append(m.timestamp)
            last_cmd.append(math.nan)
        elif is_cmd and pos:
            last_cmd[-1] = m.timestamp
    if len(pos) < 10:
        return TimingDecision("realtime", "auto", None, f"only {len(pos)} position frames")
    spacing = [b - a for a, b in zip(pos, pos[1:], strict=False)]
    good = sorted(d for d in spacing if d > 0)
    if not good:
        return TimingDecision("lockstep", "auto", None, "positions without time between them")
    med = good[len(good) // 2]
    # deviation from the nearest whole number of median spacings, relative to it
    dev = sorted(abs(d / med - max(1, round(d / med))) for d in spacing)
    jitter = dev[len(dev) // 2]
    idle = sorted(
        (b - c) / (b - a)
        for a, b, c in zip(pos, pos[1:], last_cmd, strict=False)
        if b > a and math.isfinite(c) and a <= c <= b
    )
    idle_m = idle[len(idle) // 2] if idle else math.nan
    what = (
        f"positions every {med * 1e3:.2f} ms (median; {100 * jitter:.1f} % off a whole number "
        f"of that), the bus idle {100 * idle_m:.0f} % of the time after the answers"
    )
    if med < 0.5 * period:
        return TimingDecision(
            "lockstep", "auto", None, f"{what}: faster than the {period * 1e3:g} ms sensor"
        )
    # (a loaded machine's real-time run misses deadlines and publishes late: the spacing's
    # jitter is only evidence; idling on the bus is what a lockstep run never does)
    if idle_m >= 0.6 or (not math.isfinite(idle_m) and jitter <= 0.05):
        rate = None
        seen = sensor_rate(messages, codec)
        if seen is None:
            seen = 1.0 / med
        if abs(seen * period - 1.0) > 0.05:
            rate = seen
            what += f"; a {rate:g} Hz sensor, not the configured {1.0 / period:g} Hz"
        return TimingDecision("realtime", "auto", rate, f"{what}: a sensor on a clock")
    return TimingDecision("lockstep", "auto", None, f"{what}: paced by the machine")


def sensor_rate(messages: Sequence[can.Message], codec: Codec | None = None) -> float | None:
    """The localisation sensor's rate (Hz) seen in a real-time capture.

    Each two consecutive position frames give one period: their time apart over their E2E
    counter step (a frame the sensor could not send used up its counter), so the deadlines
    a loaded machine missed do not lengthen it, as they do the frames' spacing; the median
    of those, rounded to a whole number of Hz within 2 %. None with fewer than 10 pairs.

    Parameters
    ----------
    messages : sequence of can.Message
        The capture.
    codec : Codec, optional
        For the position ID and the counters (default: a new one on the default DBC); the
        counters are read with a codec of its own on the same DBC.
    """
    pos_id = (codec if codec is not None else Codec()).position_id
    reader = Codec(codec.dbc_path if codec is not None else None)  # (its counters reset)
    periods: list[float] = []
    last: tuple[float, int] | None = None
    for m in sorted(
        (m for m in messages if m.arbitration_id == pos_id and not m.is_error_frame),
        key=lambda m: m.timestamp,
    ):
        item = reader.decode(m)
        if not isinstance(item, PositionFrame):
            continue
        if last is not None:
            step = (item.counter - last[1]) % COUNTER_MODULO
            dt = m.timestamp - last[0]
            if step and dt > 0.0:
                periods.append(dt / step)
        last = (m.timestamp, item.counter)
    if len(periods) < 10:
        return None
    periods.sort()
    hz = 1.0 / periods[len(periods) // 2]
    return float(round(hz)) if abs(hz - round(hz)) <= 0.02 * hz else hz


def rerun(
    messages: Sequence[can.Message],
    setup: RerunSetup,
    *,
    dbc_path: str | Path | None = None,
    sidecar: dict[str, Any] | None = None,
    tick_times: list[float] | None = None,
    reconstruct: bool = True,
) -> RerunResult:
    """Re-run the controller on a log's frames and compare its commands with the log's.

    Parameters
    ----------
    messages : sequence of can.Message
        The whole log, in file order (:func:`hilbridge.logs.read_log`).
    setup : RerunSetup
        Controller, safety parameters and time base (:func:`setup_from_sidecar`).
    dbc_path : str or Path, optional
        DBC to decode and encode with (default: the codec's default).
    sidecar : dict, optional
        The log's sidecar: its DBC hash is checked against ``dbc_path``'s.
    tick_times : list, optional
        If given, the wall time (s) of every input frame that made a tick is appended
        (benchmarks).
    reconstruct : bool
        Real time: where the re-run's commands differ from the log's, try the other timer
        decision at the decision points just before (a frame handled before or after the
        tick whose deadline it arrived near; a tick one deadline earlier or later than its
        commands' timestamps suggest), keeping each one that makes the log's commands
        match (:attr:`RerunResult.reconstructed`).

    Returns
    -------
    RerunResult

    Raises
    ------
    DbcMismatchError
        The sidecar records another DBC.
    RerunError
        The log holds no position frame this DBC accepts.
    """
    codec = Codec(dbc_path)
    check_dbc(sidecar, codec)
    decoder = Codec(codec.dbc_path)  # decodes payloads for the report, counters reset each time
    ids_of = open_drives(
        setup.drives if setup.drives is not None else DrivesConfig(), lambda msg: None, codec
    )
    ids_of.close()
    view = controller_view(messages, codec, ids_of)
    if not setup.lockstep:
        # real time: the bus order is the timestamps' (a node's own log holds what it
        # received in the order it read it)
        view.sort(key=lambda item: item[1].timestamp)
    pos_id = codec.position_id
    n_pos = sum(1 for _, m, is_cmd in view if not is_cmd and m.arbitration_id == pos_id)
    if n_pos == 0:
        ids = sorted({m.arbitration_id for m in messages})
        shown = ", ".join(f"0x{i:X}" for i in ids[:12]) + (" ..." if len(ids) > 12 else "")
        raise RerunError(
            f"no position frames (ID 0x{pos_id:03X}) in {len(messages)} frames"
            + (f" (IDs seen: {shown}); recorded with another DBC?" if ids else "")
        )

    def run(hints: dict[int, str], stop_early: bool, times: list[float] | None) -> _Run:
        return _run_once(setup, codec.dbc_path, view, decoder, hints, stop_early, times)

    hints: dict[int, str] = {}
    found: list[dict[str, Any]] = []
    if reconstruct and not setup.lockstep:
        trial = run(hints, True, None)
        for _ in range(MAX_RECONSTRUCTIONS):
            if trial.first_bad is None:
                break
            better = None
            for pos in reversed(trial.decisions_before(trial.first_bad, _CANDIDATES)):
                for alt in trial.alternatives(pos):
                    candidate = run({**hints, pos: alt}, True, None)
                    if candidate.first_bad is None or candidate.first_bad > trial.first_bad:
                        better = (pos, alt, candidate)
                        break
                if better is not None:
                    break
            if better is None:
                break  # not a timer decision: the remaining mismatches stay
            pos, alt, trial = better
            hints[pos] = alt
            found.append(trial.describe_hint(pos, alt))
    final = run(hints, False, tick_times)
    if final.unread_from is not None:
        # the re-run made ticks the log has no commands for, after the node's last command
        # group: if that group is its exit brake, the node stopped with frames unread
        # (a receive backlog); again without them, kept if the exit brake then matches
        # exactly and the whole comparison is better
        times: list[float] | None = [] if tick_times is not None else None
        without = _run_once(
            setup, codec.dbc_path, view, decoder, hints, False, times, final.unread_from
        )
        r = without.result
        if without.exit_mismatches == 0 and r.mismatches < final.result.mismatches:
            final = without
            if tick_times is not None and times is not None:
                tick_times[:] = times
    res = final.result
    res.reconstructed = found
    return res


class _Run:
    """One pass of the re-run loop: its result and what a reconstruction needs to know."""

    def __init__(self, view: list[tuple[int, can.Message, bool]]) -> None:
        self.view = view
        self.result = RerunResult()
        self.first_bad: int | None = None  # view position of the first mismatching frame
        # view positions where a timer decision was made: input frames (handled before or
        # after a tick) and recorded timer groups; with what the node saw there
        self.points: list[int] = []
        self.kind: dict[int, str] = {}  # "input" | "timer"
        self.context: dict[int, tuple[float, float, float]] = {}  # (event, deadline, period)
        #: view position of the first input the re-run made a tick for that the log has no
        #: commands for, after the log's last command group (None: no such tick)
        self.unread_from: int | None = None
        #: mismatches from the exit brake group on (None: no exit brake found)
        self.exit_mismatches: int | None = None

    def decisions_before(self, pos: int, n: int) -> list[int]:
        """The last ``n`` decision points at or before view position ``pos``."""
        import bisect

        i = bisect.bisect_right(self.points, pos)
        return self.points[max(0, i - n) : i]

    def alternatives(self, pos: int) -> tuple[str, ...]:
        if self.kind.get(pos) == "timer":
            return ("skip:0", "skip:1", "skip:2", "skip:3")
        return ("frame_first", "tick:0", "tick:1", "tick:2", "ticks:0,1")

    def describe_hint(self, pos: int, alt: str) -> dict[str, Any]:
        event, deadline, period = self.context.get(pos, (math.nan, math.nan, math.nan))
        d_ms = (event - deadline) * 1e3
        where = "before" if d_ms < 0 else "after"
        if alt == "frame_first":
            why = (
                f"position frame arrived {abs(d_ms):.2f} ms {where} the timer deadline; "
                "the capture shows it handled before the tick"
            )
        elif alt.startswith("tick"):
            ticks = alt.split(":")[1].replace(",", " and ")
            why = (
                f"position frame arrived {abs(d_ms):.2f} ms {where} the timer deadline; "
                f"the capture shows the tick of deadline +{ticks} first"
            )
        else:
            why = (
                f"timer tick's commands sent {d_ms:.2f} ms after its deadline (the node "
                f"was late): the tick of deadline +{alt.split(':')[1]}"
            )
        index, msg, _ = self.view[pos]
        return {
            "log_index": index,
            "timestamp": msg.timestamp,
            "decision": alt,
            "reason": why,
        }


def _run_once(
    setup: RerunSetup,
    dbc_path: Path,
    view: list[tuple[int, can.Message, bool]],
    decoder: Codec,
    hints: dict[int, str],
    stop_early: bool,
    tick_times: list[float] | None,
    skip_from: int | None = None,
) -> _Run:
    """One pass over the view on a new node (see :func:`rerun`); inputs from view position
    ``skip_from`` on are not fed (the recorded node never read them)."""
    codec = Codec(dbc_path)
    clock = ManualClock()  # the recorded timestamp of the frame being handled
    sent: list[can.Message] = []  # what the node sent since the last collect()
    # the node sends on a bus of its own (nobody else on the channel: a send costs little);
    # its frames are taken from the endpoint's listener, its input is handed to handle()
    bus = transport.open_bus(
        interface="virtual", channel=f"hilbridge-rerun-{os.getpid()}-{next(_RUN_IDS)}"
    )
    try:
        node = ControllerNode(
            bus,
            setup.params,
            setup.safety,
            codec=codec,
            listeners=[sent.append],
            lockstep=setup.lockstep,
            notifier=SystemdNotifier(None),  # offline: never tell systemd anything
            clock=clock,
            budget=math.inf,  # wall-clock latency means nothing offline: no overrun warnings
            drives=setup.drives,
        )
        try:
            node.assume_drives_ready()
            return _rerun(
                node, view, clock, sent, decoder, tick_times, hints, stop_early, skip_from
            )
        finally:
            node.drives.close()
    finally:
        bus.shutdown()


def _rerun(
    node: ControllerNode,
    view: list[tuple[int, can.Message, bool]],
    clock: ManualClock,
    sent: list[can.Message],
    decoder: Codec,
    tick_times: list[float] | None = None,
    hints: dict[int, str] | None = None,
    stop_early: bool = False,
    skip_from: int | None = None,
) -> _Run:
    """The re-run loop of :func:`rerun` on a ready node."""
    hints = hints or {}
    run = _Run(view)
    codec = node.codec
    pos_id = codec.position_id
    period = node.period
    setpoints = node.drives.setpoint_ids()
    names = {fid: name for fid, (_, name) in setpoints.items()}
    unit_of = {fid: DriveUnit(w) for fid, (w, _) in setpoints.items()}
    commands, _ = _controller_ids(codec, node.drives)
    # produced, not yet matched: (tick, t, message, origin view position)
    queue: deque[tuple[int, float, can.Message, int]] = deque()
    res = run.result
    # per wheel: sum of squared speed and angle differences, frames compared
    sq: dict[DriveUnit, list[float]] = {u: [0.0, 0.0, 0.0] for u in DriveUnit}
    last_tick_t = math.nan
    origin = -1  # view position of the event being handled
    diverged_at: int | None = None  # tick of the first mismatch (later ones follow from it)

    def collect() -> None:
        nonlocal last_tick_t
        if not sent:
            return
        t = node.last_out.t if node.last_out is not None else 0.0
        tick = res.ticks
        produced = [m for m in sent if m.arbitration_id in commands]
        sent.clear()
        if produced:
            res.ticks += 1
            last_tick_t = t
            for m in produced:
                queue.append((tick, t, m, origin))

    def mismatch(
        p: int,
        tick: int,
        t: float,
        index: int,
        ts: float,
        fid: int,
        exp: bytes | None,
        got: bytes | None,
        why: str,
    ) -> None:
        nonlocal diverged_at
        res.mismatches += 1
        if run.first_bad is None and p >= 0:
            run.first_bad = p
        if diverged_at is not None and why != "trailing":
            why = f"follows the difference at tick {diverged_at} (the state diverged there)"
        elif why not in ("trailing",):
            diverged_at = tick
        res.reasons[why] = res.reasons.get(why, 0) + 1
        if len(res.mismatch_list) < MAX_LISTED or res.first_mismatch is None:
            diff = FrameDiff(
                tick,
                t,
                index,
                ts,
                fid,
                names.get(fid, f"0x{fid:X}"),
                exp,
                got,
                _signals(decoder, fid, exp),
                _signals(decoder, fid, got),
                why,
            )
            if res.first_mismatch is None:
                res.first_mismatch = diff
            if len(res.mismatch_list) < MAX_LISTED:
                res.mismatch_list.append(diff)

    def near_deadline() -> str:
        """Why the first difference may be: the last frame's distance to its timer deadline."""
        event, d = last_event
        if node.lockstep or not math.isfinite(d):
            return "the log's command differs"
        return (
            f"the log's command differs; the position frame before it arrived "
            f"{(event - d) * 1e3:+.2f} ms from the timer deadline"
        )

    wall0 = time.perf_counter()
    # the node's exit (ControllerNode.run with brake_on_exit): one last group of brake
    # commands after everything it received; a command group found there is that, not a tick
    n_units = len(commands)
    last_input = max((p for p, (_, _, is_cmd) in enumerate(view) if not is_cmd), default=-1)
    n_commands_left = sum(1 for _, _, is_cmd in view if is_cmd)
    last_event = (math.nan, math.nan)  # (event time, deadline) of the last position frame
    exit_origin: int | None = None  # see below: the origin of a tick the last group met
    mismatches_before_exit = 0
    at_exit_brake: int | None = None  # mismatches before the exit brake group
    for p, (index, msg, is_cmd) in enumerate(view):
        if stop_early and run.first_bad is not None:
            break
        ts = msg.timestamp
        if not is_cmd and skip_from is not None and p >= skip_from:
            res.unread_at_exit += 1  # the node had not read it when it stopped
            continue
        if not is_cmd:
            clock.t = ts
            origin = p
            if msg.arbitration_id == pos_id:
                res.positions += 1
                last_event = (ts, node._deadline if node._deadline is not None else math.nan)
                d = node._deadline
                if not node.lockstep and d is not None and ts >= d - 0.25 * period:
                    # near or after its timer deadline: a decision a capture may show
                    run.points.append(p)
                    run.kind[p] = "input"
                    run.context[p] = (ts, d, period)
            hint = hints.get(p)
            timer_first: bool | None = None  # by event time, as the node's poll() does
            if hint is not None:
                timer_first = False  # the hint says which ticks come first (if any)
                if hint.startswith("ticks:"):  # consecutive deadlines: D, D + period, ...
                    for _ in hint.split(":")[1].split(","):
                        node.on_timer(skip=0)
                        collect()
                elif hint.startswith("tick:"):
                    node.on_timer(skip=int(hint.split(":")[1]))
                    collect()
            if tick_times is None:
                node.handle(msg, timer_first=timer_first)
            else:
                t_in = time.perf_counter()
                node.handle(msg, timer_first=timer_first)
                if sent:
                    tick_times.append(time.perf_counter() - t_in)
            collect()
            continue
        if exit_origin is None and p > last_input and n_commands_left <= n_units and queue:
            # the log's last command group (after every input) meets ticks of the re-run's:
            # the first of them, if the group is an exit brake and not that tick's
            exit_origin = queue[0][3]
            mismatches_before_exit = res.mismatches
        if not queue:
            clock.t = ts
            origin = p
            if p > last_input and n_commands_left <= n_units and node.k is not None:
                node.exit_commands()  # what the node sends when its loop ends
                res.exit_brake = True
                at_exit_brake = res.mismatches
            else:
                # a command nobody asked for: the node's timer ticked (sensor late)
                if not node.lockstep and node._deadline is not None:
                    run.points.append(p)
                    run.kind[p] = "timer"
                    run.context[p] = (ts, node._deadline, period)
                hint = hints.get(p)
                if node.lockstep:
                    node.on_timer()
                elif hint is not None:
                    node.on_timer(skip=int(hint.split(":")[1]))
                else:
                    node.on_timer(at=ts)
                res.timer_ticks += 1
            collect()
        n_commands_left -= 1
        res.recorded += 1
        expected = bytes(msg.data)
        if not queue:
            mismatch(
                p,
                -1,
                math.nan,
                index,
                ts,
                msg.arbitration_id,
                expected,
                None,
                "in the log, not produced by the re-run",
            )
            continue
        tick, t, produced, _ = queue.popleft()
        res.commands += 1
        got = bytes(produced.data)
        same_id = produced.arbitration_id == msg.arbitration_id
        if same_id:
            sq[unit_of[msg.arbitration_id]][2] += 1
        if same_id and got == expected:
            res.matched += 1
        else:
            mismatch(p, tick, t, index, ts, msg.arbitration_id, expected, got, near_deadline())
            if same_id:
                _accumulate(
                    sq[unit_of[msg.arbitration_id]], decoder, msg.arbitration_id, expected, got
                )
    res.elapsed_s = time.perf_counter() - wall0
    if stop_early and run.first_bad is not None:
        return run
    # the log may end before the last tick's commands were recorded
    res.trailing = sum(1 for tick, t, _, _ in queue if t == last_tick_t)
    for tick, t, produced, _ in queue:
        if t != last_tick_t:
            mismatch(
                -1,
                tick,
                t,
                -1,
                math.nan,
                produced.arbitration_id,
                None,
                bytes(produced.data),
                "produced by the re-run, not in the log",
            )
    if at_exit_brake is not None:
        run.exit_mismatches = res.mismatches - at_exit_brake
    if exit_origin is not None and res.mismatches > mismatches_before_exit:
        run.unread_from = exit_origin  # (rerun() tries the pass without the frames from it)
    res.position_rejected = node.position_rejected
    res.late_frames = node.late_frames
    res.ticks_per_s = res.ticks / res.elapsed_s if res.elapsed_s > 0 else math.inf
    res.bit_exact = res.matched / res.recorded if res.recorded else 1.0
    res.rms = {
        u.name: {
            "speed": math.sqrt(sq[u][0] / sq[u][2]) if sq[u][2] else math.nan,
            "angle": math.sqrt(sq[u][1] / sq[u][2]) if sq[u][2] else math.nan,
        }
        for u in DriveUnit
    }
    return run


def _accumulate(
    sums: list[float],
    decoder: Codec,
    fid: int,
    expected: bytes,
    got: bytes,
) -> None:
    """Add one differing pair to the per-wheel sums of squared speed/angle differences."""
    a = _signals(decoder, fid, expected)
    b = _signals(decoder, fid, got)
    if a is None or b is None or "speed" not in a or "speed" not in b:
        return
    sums[0] += (b["speed"] - a["speed"]) ** 2
    sums[1] += (b["angle"] - a["angle"]) ** 2
