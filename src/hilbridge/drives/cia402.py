"""CiA 402 drives over the ``canopen`` library: the controller's adapter and the emulated twin.

Both sides share one definition, ``dbc/hilbridge-cia402.eds`` (a generic one-axis CiA 402
drive written for this project), as canopen's ``RemoteNode`` and ``LocalNode`` do.

Frames in and out through the node's one endpoint: :class:`EndpointNetwork` is a
``canopen.Network`` that never connects (no ``network.connect()``, no canopen Notifier
thread): it sends through the endpoint's ``send`` and is fed received frames with
``network.notify(...)`` from :meth:`Cia402Drives.handle`.

Start-up per axis (:class:`~hilbridge.drives.cia402_states.Startup`, tick-driven): NMT reset
communication; boot-up; then one SDO configuration job (identity 0x1018 and supported modes
0x6502 checked; producer heartbeat 0x1017, consumer heartbeat 0x1016 = the controller's node
ID << 16 | time, 0x6007 = 3 (quick stop on lost communication), 0x605A quick-stop option,
0x6083/0x6084/0x6085 ramps, 0x6060 mode, 0x607D software limits, 0x6098 homing method;
RPDO1 = controlword + target, TPDO1 = statusword + actual value). The job is the only
blocking part: canopen's SDO client waits for each response, so it runs in one worker
thread while the node's loop keeps receiving (and feeding ``notify``) and ticking; each
transfer has ``sdo_timeout`` and ``sdo_retries``, and a failure is one error naming the
node, the object and the abort code. Then NMT start and the controlword sequence 0x06,
0x07, 0x0F (fault reset first: a rising edge of bit 7), the statusword checked at each step.

Cyclic synchronous modes (``drives.cyclic``: csv 9 for traction, csp 8 for steering): the
PDOs are synchronous (transmission type 1): the controller sends SYNC (0x080, no data) after
each tick's RPDOs, and every ``master_heartbeat_ms`` while it commands nothing; a drive
applies the last RPDO at each SYNC and answers with its TPDO (CiA 301). Profile modes (pv 3,
pp 1) use event-driven PDOs (type 0xFF) with the TPDO event timer 0x1800:05 =
``drive_heartbeat_ms``.

Object facts: CiA 301 (0x1016 sub-index layout: node ID in bits 16-23, time in ms in bits
0-15; 0x1017 UNSIGNED16 ms), CiA 402 (0x6007 abort connection option 3 = quick stop;
0x605A 6 = quick-stop ramp and stay in QUICK STOP ACTIVE; 0x6060 modes 1 pp, 3 pv, 6 homing,
8 csp, 9 csv; 0x6502 bits 0 pp, 2 pv, 5 hm, 7 csp, 8 csv; 0x6098 method 35 = homing on the
current position), as tabulated in canopen's ``canopen/profiles/p402.py``.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import struct
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import canopen
from canopen.objectdictionary.datatypes import INTEGER_TYPES as _INTEGER_TYPES
from canopen.sdo import SdoAbortedError, SdoCommunicationError

from hilbridge.core.drive import DriveUnitModel
from hilbridge.drives.base import AxisFeedback, Drives, DriveTwin, Send, Traffic, _axis_name
from hilbridge.drives.cia402_states import (
    CW,
    NMT_START,
    SW_BIT12,
    SW_TARGET_REACHED,
    DeviceStateMachine,
    Phase,
    Startup,
    State402,
    decode_statusword,
)
from hilbridge.drives.config import UNITS, AxisConfig, DrivesConfig
from hilbridge.idplan import IdUse, canopen_network_ids, canopen_node_ids

__all__ = ["Cia402Drives", "Cia402Twin", "EndpointNetwork", "default_eds_path"]

log = logging.getLogger(__name__)

MODE_PP, MODE_PV, MODE_HOMING, MODE_CSP, MODE_CSV = 1, 3, 6, 8, 9
_MODE_BIT = {MODE_PP: 0x001, MODE_PV: 0x004, MODE_HOMING: 0x020, MODE_CSP: 0x080, MODE_CSV: 0x100}
EMCY_HEARTBEAT = 0x8130  # CiA 301: life guard error or heartbeat error
NMT_STATE = {"operational": 0x05, "pre-operational": 0x7F, "stopped": 0x04}


def default_eds_path() -> Path:
    """``$HILBRIDGE_EDS``, else the packaged EDS, else ``<repo>/dbc/hilbridge-cia402.eds``."""
    env = os.environ.get("HILBRIDGE_EDS")
    if env:
        return Path(env)
    here = Path(__file__).resolve().parents[1]
    packaged = here / "data" / "hilbridge-cia402.eds"
    if packaged.exists():
        return packaged
    return here.parents[1] / "dbc" / "hilbridge-cia402.eds"


class _NoTask:
    def stop(self) -> None: ...
    def update(self, data: bytes) -> None: ...


class EndpointNetwork(canopen.Network):
    """A canopen ``Network`` whose frames go out through ``send`` and come in by ``notify``.

    It never opens or reads a bus itself and starts no thread; periodic tasks (canopen's
    own heartbeat producer, ``PdoMap.start``) are refused quietly: the owner sends
    periodic frames from its tick.
    """

    def __init__(self, send: Send) -> None:
        super().__init__(None)
        self._send_frame = send
        self._lock = threading.Lock()

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        msg = can.Message(
            arbitration_id=can_id,
            data=bytes(data),
            is_extended_id=can_id > 0x7FF,
            is_remote_frame=remote,
        )
        with self._lock:  # the SDO worker and the loop both send
            self._send_frame(msg)

    def send_periodic(self, can_id: int, data: bytes, period: float, remote: bool = False) -> Any:
        return _NoTask()


def _sdo_error(node: int, action: str, index: int, sub: int, exc: BaseException) -> str:
    if isinstance(exc, SdoAbortedError):
        return f"node {node}: SDO abort 0x{exc.code:08X} {action} 0x{index:04X}:{sub:02X}"
    return f"node {node}: {exc} {action} 0x{index:04X}:{sub:02X}"


class _JobError(Exception):
    pass


_TARGET = {"traction": "Target velocity", "steering": "Target position"}
_PDO_LOGGERS = (logging.getLogger("canopen.variable"), logging.getLogger("canopen.pdo.base"))


def _canopen_debug() -> bool:
    """canopen logs each PDO variable write at DEBUG: then its own path writes (and logs)."""
    variable, pdo = _PDO_LOGGERS
    return variable.isEnabledFor(logging.DEBUG) or pdo.isEnabledFor(logging.DEBUG)


class _RpdoLayout:
    """Where RPDO1's controlword and target sit in the PDO's bytes, read off its mapping.

    ``struct`` packs both at ``offset`` when the map holds them byte-aligned and next to
    each other, at their object's own size and integer type; else it is None and every
    write takes canopen's path. :meth:`pack_into`: the values canopen would pack without a
    warning (the object's LowLimit/HighLimit) or an error (the type's range); anything else
    takes canopen's path too, so its warning or error stays what it was. ``map``/``count``:
    the map the layout was read off (a remap builds a new one).
    """

    __slots__ = ("map", "count", "struct", "offset", "cw_first", "cw_lim", "t_lim")

    def __init__(self) -> None:
        self.map: Any = None
        self.count = -1
        self.struct: struct.Struct | None = None
        self.offset = 0
        self.cw_first = True
        self.cw_lim = self.t_lim = (0, -1)

    @classmethod
    def of(cls, pdo: Any, target: str) -> _RpdoLayout:
        lay = cls()
        lay.map, lay.count = pdo.map, len(pdo.map)
        try:  # the variables pdo[name] finds: canopen's own lookup
            cw, t = pdo["Controlword"], pdo[target]
        except KeyError:
            return lay
        parts = []
        for var in (cw, t):
            od = var.od
            fmt = od.STRUCT_TYPES.get(od.data_type)
            if (
                od.data_type not in _INTEGER_TYPES
                or not isinstance(fmt, struct.Struct)
                or var.offset is None
                or var.offset % 8
                or var.length != 8 * fmt.size
            ):
                return lay
            code = fmt.format.lstrip("<")
            bits = 8 * fmt.size
            lo, hi = (
                (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if code.islower() else (0, 2**bits - 1)
            )
            if od.min is not None:
                lo = max(lo, math.ceil(od.min))
            if od.max is not None:
                hi = min(hi, math.floor(od.max))
            parts.append((var.offset, var.length, code, (lo, hi)))
        (cw_off, cw_len, cw_code, lay.cw_lim), (t_off, t_len, t_code, lay.t_lim) = parts
        if t_off == cw_off + cw_len:  # controlword, then target (the mapping _map_pdos writes)
            lay.struct, lay.offset = struct.Struct(f"<{cw_code}{t_code}"), cw_off // 8
        elif cw_off == t_off + t_len:
            lay.struct, lay.offset = struct.Struct(f"<{t_code}{cw_code}"), t_off // 8
            lay.cw_first = False
        return lay

    def pack_into(self, data: bytearray, cw: int, target: float) -> bool:
        """Controlword and ``int(target)`` into ``data`` as canopen would put them; False
        (nothing written) for what canopen must judge: no layout, a value it would warn
        about or refuse, a buffer shorter than the map."""
        if self.struct is None:
            return False
        (cw_lo, cw_hi), (t_lo, t_hi) = self.cw_lim, self.t_lim
        try:
            t = int(target)
            if not (cw_lo <= cw <= cw_hi and t_lo <= t <= t_hi):
                return False
            self.struct.pack_into(data, self.offset, *((cw, t) if self.cw_first else (t, cw)))
        except (TypeError, ValueError, OverflowError, struct.error):
            return False
        return True


@dataclass
class _Axis:
    unit: str
    kind: str
    cfg: AxisConfig
    name: str
    node: canopen.RemoteNode
    startup: Startup
    last_hb: float = math.nan
    running: bool = False  # READY reached in this start-up
    stopped: bool = False  # quick stop commanded by us
    failed: bool = False
    statusword: int = 0
    actual: float = math.nan  # raw
    last_target: float = math.nan
    job: Future[None] | None = None
    rpdo: Any = None  # node.rpdo[1]
    layout: _RpdoLayout | None = None  # RPDO1's byte layout, from the map it was read off
    events: list[tuple[str, Any]] = field(default_factory=list)


class Cia402Drives(Drives):
    """The controller's CiA 402 adapter: eight axes, one CANopen node each."""

    name = "cia402"

    def __init__(self, config: DrivesConfig, send: Send, eds: str | Path | None = None) -> None:
        super().__init__(config, send)
        self.eds = str(eds if eds is not None else default_eds_path())
        self.network = EndpointNetwork(send)
        self.axes: list[_Axis] = []
        for unit, kind, a in config.axes():
            node = canopen.RemoteNode(a.node_id, self.eds)
            node.sdo.RESPONSE_TIMEOUT = config.sdo_timeout
            node.sdo.MAX_RETRIES = 1 + config.sdo_retries
            self.network.add_node(node)
            name = _axis_name(unit, kind, a.node_id)
            homing = kind == "steering" and config.homing_method != 0
            st = Startup(name, replace_homing(config, homing))
            ax = _Axis(unit, kind, a, name, node, st)
            ax.rpdo = node.rpdo[1]
            node.nmt.add_heartbeat_callback(self._on_heartbeat_cb(ax))
            node.emcy.add_callback(self._on_emcy_cb(ax))
            node.tpdo.read(from_od=True)
            node.rpdo.read(from_od=True)
            node.tpdo[1].add_callback(self._on_tpdo_cb(ax))
            self.axes.append(ax)
        self._ids = frozenset(
            i
            for ax in self.axes
            for i in (
                0x080 + ax.cfg.node_id,
                0x180 + ax.cfg.node_id,
                0x580 + ax.cfg.node_id,
                0x700 + ax.cfg.node_id,
            )
        )
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cia402-sdo")
        #: the RPDOs' struct fast path (False: canopen's PDO variables, e.g. to compare costs)
        self.fast_setpoints = True
        self._last_hb_sent = -math.inf
        self._last_sync = -math.inf
        self._sync_due = False  # cyclic: RPDOs sent that wait for a SYNC
        self._now = 0.0

    # -- callbacks (run inside notify, on the loop's thread) ---------------------------
    def _on_heartbeat_cb(self, ax: _Axis) -> Callable[[int], None]:
        def cb(state: int) -> None:
            ax.last_hb = self._now
            if state == 0:
                if ax.running and not ax.failed:
                    self._axis_fault(ax, "power_cycle", "boot-up while running: state lost")
                ax.startup.on_bootup(self._now)

        return cb

    def _on_emcy_cb(self, ax: _Axis) -> Callable[[Any], None]:
        def cb(entry: Any) -> None:
            if entry.code & 0xFF00:
                self._axis_fault(
                    ax, "emcy", f"EMCY 0x{entry.code:04X} register 0x{entry.register:02X}"
                )

        return cb

    def _on_tpdo_cb(self, ax: _Axis) -> Callable[[Any], None]:
        def cb(pdo_map: Any) -> None:
            sw = int(pdo_map["Statusword"].raw)
            ax.statusword = sw
            var = "Velocity actual value" if ax.kind == "traction" else "Position actual value"
            with contextlib.suppress(KeyError):
                ax.actual = float(pdo_map[var].raw)
            ax.startup.on_statusword(self._now, sw)
            if ax.running and not ax.failed:
                state = decode_statusword(sw)
                if sw & 0x0008:
                    self._axis_fault(ax, "fault_bit", f"statusword 0x{sw:04X} (FAULT)")
                elif state is not State402.OPERATION_ENABLED and not (
                    ax.stopped and state is State402.QUICK_STOP_ACTIVE
                ):
                    name = state.value if state else "?"
                    self._axis_fault(ax, "left_enabled", f"statusword 0x{sw:04X} ({name})")

        return cb

    def _axis_fault(self, ax: _Axis, kind: str, detail: str) -> None:
        ax.failed = True
        self._fault(self._now, ax.name, kind, detail)

    # -- Drives ------------------------------------------------------------------------
    def receive_ids(self) -> frozenset[int]:
        return self._ids

    def handle(self, msg: can.Message, now: float) -> bool:
        if msg.arbitration_id not in self._ids or msg.is_extended_id or msg.is_error_frame:
            return False
        self._now = now
        self.network.notify(msg.arbitration_id, msg.data, now)
        return True

    @property
    def configuring(self) -> bool:
        """An SDO job is running (a lockstep caller may hold its clock meanwhile)."""
        return any(ax.job is not None and not ax.job.done() for ax in self.axes)

    def tick(self, now: float) -> None:
        self._now = now
        cfg = self.config
        period = cfg.master_heartbeat_ms / 1000.0
        if not self._last_hb_sent <= now < self._last_hb_sent + period:
            # the controller's own heartbeat: what each drive's 0x1016 consumer watches (a
            # clock that steps back, e.g. lockstep time restarting at the first position
            # frame, sends at once rather than after the gap)
            self._last_hb_sent = now
            self.network.send_message(0x700 + cfg.master_node_id, bytes([NMT_STATE["operational"]]))
        for ax in self.axes:
            self._tick_axis(ax, now)
        if cfg.cyclic and (self._sync_due or not self._last_sync <= now < self._last_sync + period):
            self._sync(now)  # start-up steps; feedback while nothing is commanded

    def _sync(self, now: float) -> None:
        """SYNC (0x080, no data): synchronous RPDOs take effect, synchronous TPDOs answer."""
        self._sync_due = False
        self._last_sync = now
        self.network.send_message(0x080, b"")

    def _tick_axis(self, ax: _Axis, now: float) -> None:
        st = ax.startup
        if ax.job is not None and ax.job.done():
            exc = ax.job.exception()
            ax.job = None
            st.on_job_done(now, exc is None, str(exc) if exc else "")
            if exc is None:
                ax.node.tpdo[1].subscribe()
        if ax.failed:
            return
        was = st.phase
        out = st.step(now)
        if out.nmt is not None:
            ax.node.nmt.send_command(out.nmt)
            # cyclic: the first statusword comes with the first SYNC after NMT start (with
            # the clock held in lockstep, the periodic SYNC would never come)
            self._sync_due = self._sync_due or (self.config.cyclic and out.nmt == NMT_START)
        if out.start_job:
            ax.job = self._pool.submit(self._configure, ax)
        if st.phase is Phase.FAILED and was is not Phase.FAILED:
            self._axis_fault(ax, "startup", st.error or "start-up failed")
            return
        if st.phase is Phase.READY and not ax.running:
            ax.running = True
        if (
            ax.running
            and math.isfinite(ax.last_hb)
            and now - ax.last_hb > self.config.heartbeat_loss
        ):
            self._axis_fault(ax, "heartbeat", f"none for {(now - ax.last_hb) * 1e3:.0f} ms")
            return
        # the start-up sends a controlword only when it is news to the drive (Startup._emit)
        if out.controlword is not None and st.phase is not Phase.READY:
            self._send_rpdo(ax, out.controlword, self._hold_target(ax))

    def _hold_target(self, ax: _Axis) -> int:
        if ax.kind == "traction" or not math.isfinite(ax.actual):
            return 0
        return int(ax.actual)

    def _send_rpdo(self, ax: _Axis, cw: int, target: float) -> None:
        rpdo = ax.rpdo
        if self.fast_setpoints and not _canopen_debug():
            lay = ax.layout
            if lay is None or lay.map is not rpdo.map or lay.count != len(rpdo.map):
                lay = ax.layout = _RpdoLayout.of(rpdo, _TARGET[ax.kind])  # mapped anew
            # = _send_rpdo_generic, the bytes packed at once from the mapping's layout: up
            # to 12 RPDOs per tick (tests/drives/test_cia402_fast.py)
            if lay.pack_into(rpdo.data, cw, target):
                rpdo.update()
                rpdo.transmit()  # the same endpoint: canopen's network.send_message
                self._sync_due = self._sync_due or self.config.cyclic
                return
        self._send_rpdo_generic(rpdo, ax.kind, cw, target)
        self._sync_due = self._sync_due or self.config.cyclic

    @staticmethod
    def _send_rpdo_generic(rpdo: Any, kind: str, cw: int, target: float) -> None:
        """canopen's PDO variables (``raw``: encode, range warning, bytes into the map)."""
        rpdo["Controlword"].raw = cw
        rpdo[_TARGET[kind]].raw = int(target)
        rpdo.transmit()

    def _mode(self, ax: _Axis) -> int:
        if ax.kind == "traction":
            return MODE_CSV if self.config.cyclic else MODE_PV
        if ax.startup.params.homing:
            return MODE_HOMING
        return MODE_CSP if self.config.cyclic else MODE_PP

    # -- the SDO job (worker thread; blocking canopen SDO, bounded) ----------------------
    def _configure(self, ax: _Axis) -> None:
        cfg = self.config
        node = ax.node
        n = ax.cfg.node_id

        def read(index: int, sub: int = 0) -> int:
            try:
                return _upload(node, index, sub)
            except (SdoAbortedError, SdoCommunicationError) as exc:
                raise _JobError(_sdo_error(n, "reading", index, sub, exc)) from None

        def write(index: int, sub: int, value: int) -> None:
            try:
                compound = _is_compound(node, index)
                obj = node.sdo[index][sub] if compound else node.sdo[index]
                obj.raw = value
            except (SdoAbortedError, SdoCommunicationError) as exc:
                raise _JobError(_sdo_error(n, "writing", index, sub, exc)) from None

        vendor, product = read(0x1018, 1), read(0x1018, 2)
        if cfg.vendor_id and vendor != cfg.vendor_id:
            raise _JobError(f"node {n}: vendor ID 0x{vendor:08X}, expected 0x{cfg.vendor_id:08X}")
        if cfg.product_code and product != cfg.product_code:
            raise _JobError(
                f"node {n}: product code 0x{product:08X}, expected 0x{cfg.product_code:08X}"
            )
        modes = read(0x6502, 0)
        mode = self._mode(ax)
        needed = [mode] + ([MODE_PP] if mode == MODE_HOMING else [])
        for m in needed:
            if not modes & _MODE_BIT[m]:
                raise _JobError(f"node {n}: mode {m} not in supported modes 0x6502 = 0x{modes:08X}")
        write(0x1017, 0, cfg.drive_heartbeat_ms)
        write(0x1016, 1, (cfg.master_node_id << 16) | cfg.consumer_ms)
        write(0x6007, 0, 3)  # lost communication -> quick stop
        write(0x605A, 0, 6)  # quick-stop ramp, stay in QUICK STOP ACTIVE
        accel, decel, quick = cfg.ramps(ax.cfg, ax.kind)  # the axis' units, from wheel units
        write(0x6083, 0, accel)
        write(0x6084, 0, decel)
        write(0x6085, 0, quick)
        if ax.kind == "steering":
            s = ax.cfg.scaling
            lo, hi = sorted((s.angle_to_raw(s.angle_min).raw, s.angle_to_raw(s.angle_max).raw))
            write(0x607D, 1, int(lo))
            write(0x607D, 2, int(hi))
            if ax.startup.params.homing:
                write(0x6098, 0, cfg.homing_method)
        write(0x6060, 0, mode)
        try:
            self._map_pdos(ax)
            node.rpdo[1].save()
            node.tpdo[1].save()
        except (SdoAbortedError, SdoCommunicationError) as exc:
            raise _JobError(f"node {n}: PDO mapping: {exc}") from None

    def _map_pdos(self, ax: _Axis) -> None:
        """RPDO1 = controlword + target, TPDO1 = statusword + actual value (local maps)."""
        n, cyclic = ax.cfg.node_id, self.config.cyclic
        target = "Target velocity" if ax.kind == "traction" else "Target position"
        actual = "Velocity actual value" if ax.kind == "traction" else "Position actual value"
        for pdo, first, second, base in (
            (ax.node.rpdo[1], "Controlword", target, 0x200),
            (ax.node.tpdo[1], "Statusword", actual, 0x180),
        ):
            pdo.clear()
            pdo.add_variable(first)
            pdo.add_variable(second)
            pdo.cob_id = base + n
            pdo.trans_type = 1 if cyclic else 0xFF
            pdo.enabled = True
        # event-driven TPDO (type 0xFF): also sent by the drive's event timer 0x1800:05, so
        # feedback keeps coming while no set-point is answered (start-up, SAFE_STOP, a dead
        # controller)
        ax.node.tpdo[1].event_timer = 0 if cyclic else self.config.drive_heartbeat_ms

    # -- set-points --------------------------------------------------------------------
    def command(
        self, now: float, wheels: Sequence[tuple[float, float]], brake: bool = False
    ) -> None:
        self._now = now
        for i in range(len(UNITS)):
            speed, angle = wheels[i]
            for ax in self.axes[2 * i : 2 * i + 2]:
                if not ax.running or ax.failed:
                    continue
                s = ax.cfg.scaling
                if ax.stopped:
                    self._send_rpdo(ax, CW.QUICK_STOP, self._hold_target(ax))
                elif ax.kind == "traction":
                    self._send_rpdo(ax, CW.ENABLE_OPERATION, s.speed_to_raw(speed).raw)
                else:
                    target = s.angle_to_raw(angle).raw
                    if self.config.cyclic:  # csp: every RPDO's target is the set-point
                        self._send_rpdo(ax, CW.ENABLE_OPERATION, target)
                        continue
                    # pp: a drive takes a new set-point on the rising edge of bit 4 (with
                    # bit 5, change set immediately); a pulse low-high per changed target
                    # gives one per tick, where a bit 4 handshake would give one per two
                    base = CW.ENABLE_OPERATION | CW.CHANGE_SET_IMMEDIATELY
                    if target != ax.last_target:
                        self._send_rpdo(ax, base, target)
                        ax.last_target = target
                    self._send_rpdo(ax, base | CW.NEW_SET_POINT, target)
        if self._sync_due:
            self._sync(now)  # cyclic: the tick's set-points take effect together

    def quick_stop(self, now: float) -> None:
        self._now = now
        for ax in self.axes:
            ax.stopped = True
            if ax.running and not ax.failed:
                self._send_rpdo(ax, CW.QUICK_STOP, self._hold_target(ax))
        if self._sync_due:
            self._sync(now)

    @property
    def ready(self) -> bool:
        return all(ax.running and not ax.failed and not ax.stopped for ax in self.axes)

    def feedback(self) -> list[AxisFeedback]:
        out = []
        for ax in self.axes:
            s = ax.cfg.scaling
            v = s.raw_to_speed(ax.actual) if ax.kind == "traction" else s.raw_to_angle(ax.actual)
            state = decode_statusword(ax.statusword)
            out.append(
                AxisFeedback(
                    ax.name, ax.running and not ax.failed, v, state.value if state else "?"
                )
            )
        return out

    def recover(self, now: float) -> None:
        for ax in self.axes:
            if ax.failed or ax.stopped or not ax.running:
                ax.failed = ax.stopped = ax.running = False
                ax.last_hb = math.nan
                ax.startup.restart()

    def setpoint_ids(self) -> dict[int, tuple[int, str]]:
        return {
            0x200 + ax.cfg.node_id: (i // 2, f"RPDO1 node {ax.cfg.node_id}")
            for i, ax in enumerate(self.axes)
        }

    def sent_ids(self) -> frozenset[int]:
        ids = {0x000, 0x080, 0x700 + self.config.master_node_id}
        for ax in self.axes:
            ids |= {0x200 + ax.cfg.node_id, 0x600 + ax.cfg.node_id}
        return frozenset(ids)

    def assume_ready(self, now: float) -> None:
        for ax in self.axes:
            self._map_pdos(ax)  # the mapping the job writes, without the SDO transfers
            ax.node.tpdo[1].subscribe()
            ax.startup.phase = Phase.READY
            ax.running, ax.failed, ax.stopped = True, False, False
            ax.last_hb = now
            ax.statusword = 0x0237

    def id_uses(self) -> list[IdUse]:
        out = canopen_network_ids()
        out += canopen_node_ids(self.config.master_node_id, "controller")
        for ax in self.axes:
            out += canopen_node_ids(ax.cfg.node_id, f"{ax.unit} {ax.kind}")
        return out

    def traffic(self, rate_hz: float) -> list[Traffic]:
        cfg = self.config
        out = [
            Traffic(
                "NMT heartbeat controller",
                0x700 + cfg.master_node_id,
                1,
                cycle_time_ms=cfg.master_heartbeat_ms,
            )
        ]
        if cfg.cyclic:
            out.append(Traffic("SYNC", 0x080, 0, tick_divider=1))
        for ax in self.axes:
            n = ax.cfg.node_id
            if ax.kind == "steering" and not cfg.cyclic:  # pp: bit 4 low, then high
                out.append(Traffic(f"RPDO1 node {n} (bit 4 low)", 0x200 + n, 6, tick_divider=1))
            out += [
                Traffic(f"RPDO1 node {n}", 0x200 + n, 6, tick_divider=1),
                Traffic(f"TPDO1 node {n}", 0x180 + n, 6, tick_divider=1),
                Traffic(f"heartbeat node {n}", 0x700 + n, 1, cycle_time_ms=cfg.drive_heartbeat_ms),
            ]
        return out

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)


def _is_compound(node: Any, index: int) -> bool:
    return not isinstance(node.object_dictionary[index], canopen.objectdictionary.ODVariable)


def _upload(node: Any, index: int, sub: int) -> int:
    obj = node.sdo[index] if not _is_compound(node, index) else node.sdo[index][sub]
    return int(obj.raw)


def _synchronous(pdo: Any) -> bool:
    """CiA 301 transmission types 0..240: the PDO waits for SYNC (0xFE/0xFF: event-driven)."""
    return pdo.trans_type is not None and int(pdo.trans_type) <= 240


def replace_homing(config: DrivesConfig, homing: bool) -> Any:
    from dataclasses import replace

    return replace(config.startup, homing=homing)


# ---------------------------------------------------------------------------- the twin


@dataclass
class _TwinAxis:
    unit: str
    kind: str
    cfg: AxisConfig
    node: canopen.LocalNode
    dev: DeviceStateMachine
    nmt: str = "initialising"
    next_hb: float = 0.0
    silent: bool = False
    sdo_delay: float = 0.0  # s; math.inf: no reply at all
    pending: list[tuple[float, bytes]] = field(default_factory=list)
    target: float = 0.0  # raw
    last_bit4: bool = False
    pdo_ready: bool = False
    homed: bool = False
    last_tpdo: float = -math.inf
    rpdo_sync: bytearray | None = None  # a synchronous RPDO waiting for the next SYNC
    syncs: int = 0


class Cia402Twin(DriveTwin):
    """Eight emulated CiA 402 axes (canopen ``LocalNode`` with the project's EDS).

    SDO is served by canopen's ``SdoServer`` (the object dictionary lives in the
    ``LocalNode``), PDOs are mapped by canopen's ``PdoMap`` from what the controller wrote,
    NMT and the heartbeat producer / consumer are emulated here, from the twin's tick (so a
    heartbeat can be silenced). The consumer heartbeat (0x1016) with 0x6007 = 3 quick-stops
    the axis when the controller's heartbeat is missing; the wheel then ramps down
    (``DriveParams.brake_decel``, standing in for 0x6085).
    """

    name = "cia402"

    def __init__(
        self,
        config: DrivesConfig,
        send: Send,
        models: Sequence[DriveUnitModel],
        eds: str | Path | None = None,
    ) -> None:
        super().__init__(config, send, models)
        self.eds = str(eds if eds is not None else default_eds_path())
        self.network = EndpointNetwork(send)
        self.axes: list[_TwinAxis] = []
        for unit, kind, a in config.axes():
            node = canopen.LocalNode(a.node_id, self.eds)
            self.network.add_node(node)
            self.network.unsubscribe(0, node.nmt.on_command)  # NMT is emulated here
            ax = _TwinAxis(unit, kind, a, node, DeviceStateMachine())
            node.add_read_callback(self._read_cb(ax))
            self.axes.append(ax)
        self._by_node = {ax.cfg.node_id: ax for ax in self.axes}
        self.master_hb = math.nan
        self.consumer_trips = 0
        self._now = 0.0
        self._last_tick = -math.inf

    def _read_cb(self, ax: _TwinAxis) -> Callable[..., int | None]:
        def cb(index: int, subindex: int, od: Any) -> int | None:
            if index == 0x6041:
                return ax.dev.statusword
            if index == 0x603F:
                return ax.dev.fault_code
            if index in (0x606C, 0x6064):
                return int(self._actual(ax, index))
            return None

        return cb

    def _actual(self, ax: _TwinAxis, index: int) -> float:
        m = self.models[UNITS.index(ax.unit)]
        s = ax.cfg.scaling
        if index == 0x606C:
            return s.speed_to_raw(m.speed).raw if ax.kind == "traction" else 0.0
        return s.angle_to_raw(m.angle).raw if ax.kind == "steering" else 0.0

    def receive_ids(self) -> frozenset[int]:
        ids = {0x000, 0x080, 0x700 + self.config.master_node_id}
        for ax in self.axes:
            ids |= {0x600 + ax.cfg.node_id, 0x200 + ax.cfg.node_id}
        return frozenset(ids)

    def _u(self, ax: _TwinAxis, index: int, sub: int, signed: bool = False) -> int:
        return int.from_bytes(ax.node.get_data(index, sub), "little", signed=signed)

    def _boot(self, ax: _TwinAxis, now: float, reset_app: bool) -> None:
        if reset_app:  # power-on / reset node: the application's values are lost
            ax.node.data_store.clear()
        for idx in (0x1400, 0x1600, 0x1800, 0x1A00, 0x1016, 0x1017):
            ax.node.data_store.pop(idx, None)  # communication profile: back to the EDS
        ax.dev.power_on()
        ax.nmt = "pre-operational"
        ax.pdo_ready = False
        ax.homed = False
        ax.next_hb = now
        self.network.send_message(0x700 + ax.cfg.node_id, b"\x00")  # boot-up

    def handle(self, msg: can.Message, now: float) -> bool:
        cid = msg.arbitration_id
        if cid not in self.receive_ids() or msg.is_extended_id or msg.is_error_frame:
            return False
        self._now = now
        data = bytes(msg.data)
        if cid == 0x700 + self.config.master_node_id:
            self.master_hb = now
        elif cid == 0x080:
            self._on_sync(now)
        elif cid == 0x000 and len(data) == 2:
            cmd, target = data
            for ax in self.axes:
                if target in (0, ax.cfg.node_id):
                    self._nmt(ax, cmd, now)
        elif 0x600 < cid <= 0x67F:
            sdo_ax = self._by_node.get(cid - 0x600)
            if sdo_ax is not None:
                if sdo_ax.sdo_delay == 0:
                    self.network.notify(cid, bytearray(data), now)
                elif math.isfinite(sdo_ax.sdo_delay):
                    sdo_ax.pending.append((now + sdo_ax.sdo_delay, data))
        elif 0x200 < cid <= 0x27F:
            pdo_ax = self._by_node.get(cid - 0x200)
            if pdo_ax is not None and pdo_ax.nmt == "operational" and pdo_ax.pdo_ready:
                if _synchronous(pdo_ax.node.rpdo[1]):
                    pdo_ax.rpdo_sync = bytearray(data)  # takes effect at the next SYNC
                else:
                    self.network.notify(cid, bytearray(data), now)
                    self._on_rpdo(pdo_ax)
                if not _synchronous(pdo_ax.node.tpdo[1]):
                    self._send_tpdo(pdo_ax)  # event-driven answer (transmission type 0xFF)
        return True

    def _on_sync(self, now: float) -> None:
        """CiA 301 SYNC: buffered synchronous RPDOs take effect, then synchronous TPDOs
        (transmission type n: every n-th SYNC) report."""
        for ax in self.axes:
            if ax.nmt != "operational" or not ax.pdo_ready:
                continue
            if ax.rpdo_sync is not None:
                data, ax.rpdo_sync = ax.rpdo_sync, None
                self.network.notify(0x200 + ax.cfg.node_id, data, now)
                self._on_rpdo(ax)
            tpdo = ax.node.tpdo[1]
            if _synchronous(tpdo):
                ax.syncs += 1
                if ax.syncs % max(1, int(tpdo.trans_type)) == 0:
                    self._send_tpdo(ax)

    def _nmt(self, ax: _TwinAxis, cmd: int, now: float) -> None:
        if cmd in (0x81, 0x82):
            self._boot(ax, now, reset_app=cmd == 0x81)
        elif cmd == 0x01 and ax.nmt != "initialising":
            ax.nmt = "operational"
            ax.node.rpdo.read(from_od=False)  # the mapping the controller wrote (SDO server)
            ax.node.tpdo.read(from_od=False)
            ax.pdo_ready = True
            ax.rpdo_sync, ax.syncs = None, 0
            if not _synchronous(ax.node.tpdo[1]):
                self._send_tpdo(ax)  # event-driven TPDO on entering OPERATIONAL
        elif cmd == 0x80 and ax.nmt != "initialising":
            ax.nmt = "pre-operational"
        elif cmd == 0x02 and ax.nmt != "initialising":
            ax.nmt = "stopped"
            ax.dev.quick_stop()

    def _on_rpdo(self, ax: _TwinAxis) -> None:
        rpdo = ax.node.rpdo[1]
        try:
            cw = int(rpdo["Controlword"].raw)
            var = "Target velocity" if ax.kind == "traction" else "Target position"
            target = float(rpdo[var].raw)
        except (KeyError, struct.error, ValueError):
            return
        ax.node.set_data(0x6040, 0, struct.pack("<H", cw))
        ax.dev.controlword(cw)
        mode = self._u(ax, 0x6060, 0, signed=True) if 0x6060 in ax.node.data_store else 0
        if ax.kind == "traction" or mode == MODE_CSP:
            ax.target = target
        elif mode == MODE_PP:
            bit4 = bool(cw & CW.NEW_SET_POINT)
            if bit4 and not ax.last_bit4:  # new set-point on the rising edge
                ax.target = target
            ax.last_bit4 = bit4
            if not bit4:
                return  # the low half of the pulse: this tick's set-point is still to come
        elif mode == MODE_HOMING and cw & CW.NEW_SET_POINT and ax.dev.enabled:
            ax.homed = True  # method 35: the current position is home
        self._setpoint_arrived(UNITS.index(ax.unit), ax.kind)

    def _process_sdo(self, now: float) -> None:
        for ax in self.axes:
            while ax.pending and ax.pending[0][0] <= now:
                _, data = ax.pending.pop(0)
                self.network.notify(0x600 + ax.cfg.node_id, bytearray(data), now)

    def tick(self, now: float) -> None:
        self._now = now
        if now < self._last_tick:  # the clock restarted (the robot's run after its wait)
            self._last_tick = -math.inf
            for ax in self.axes:
                ax.next_hb = min(ax.next_hb, now)
                ax.last_tpdo = -math.inf
        for ax in self.axes:
            if ax.nmt == "initialising":
                self._boot(ax, now, reset_app=True)  # power-on: boot-up by itself
        self._process_sdo(now)
        self._consumer(now)
        for i, m in enumerate(self.models):
            t, s = self.axes[2 * i], self.axes[2 * i + 1]
            speed = t.cfg.scaling.raw_to_speed(t.target) if t.dev.enabled else 0.0
            angle = s.cfg.scaling.raw_to_angle(s.target) if s.dev.enabled else m.angle
            if not math.isfinite(angle):
                angle = m.angle
            m.command(now, speed, angle, enable=t.dev.enabled and s.dev.enabled)
            for ax in (t, s):
                if abs(m.speed) < 1e-9:
                    ax.dev.stopped()  # the ramp ended: fault reaction / quick stop done
        for ax in self.axes:
            extra = 0
            if ax.kind == "steering" and ax.homed:
                extra |= SW_BIT12 | SW_TARGET_REACHED
            ax.dev.extra_bits = extra
            if ax.nmt == "operational" and ax.pdo_ready:
                # the event timer 0x1800:05 (ms, 0: off), restarted by every TPDO
                ev = (ax.node.tpdo[1].event_timer or 0) / 1000.0
                if ev > 0 and not ax.last_tpdo <= now < ax.last_tpdo + ev:
                    self._send_tpdo(ax)
            if not ax.silent and ax.nmt != "initialising" and now >= ax.next_hb:
                period = self._u(ax, 0x1017, 0) / 1000.0
                if period > 0:
                    ax.next_hb = now + period
                    self.network.send_message(0x700 + ax.cfg.node_id, bytes([NMT_STATE[ax.nmt]]))
        self._last_tick = max(self._last_tick, now)

    def setpoint(self, unit: int) -> tuple[float, float, bool]:
        t, s = self.axes[2 * unit], self.axes[2 * unit + 1]
        m = self.models[unit]
        speed = t.cfg.scaling.raw_to_speed(t.target) if t.dev.enabled else 0.0
        angle = s.cfg.scaling.raw_to_angle(s.target) if s.dev.enabled else m.angle
        if not math.isfinite(angle):
            angle = m.angle
        return speed, angle, t.dev.enabled and s.dev.enabled

    def _consumer(self, now: float) -> None:
        for ax in self.axes:
            entry = self._u(ax, 0x1016, 1) if 0x1016 in ax.node.data_store else 0
            node_id, ms = (entry >> 16) & 0x7F, entry & 0xFFFF
            if (
                ms == 0
                or node_id != self.config.master_node_id
                or not math.isfinite(self.master_hb)
            ):
                continue
            if now - self.master_hb > ms / 1000.0 and ax.dev.power_on_stage:
                option = self._u(ax, 0x6007, 0, signed=True) if 0x6007 in ax.node.data_store else 1
                if ax.dev.state is State402.OPERATION_ENABLED:
                    self.consumer_trips += 1
                    self._emcy(ax, EMCY_HEARTBEAT)
                    if option == 3:
                        ax.dev.quick_stop()
                    elif option == 2:
                        ax.dev.controlword(CW.DISABLE_VOLTAGE)
                    elif option == 1:
                        ax.dev.fault(EMCY_HEARTBEAT)

    def _emcy(self, ax: _TwinAxis, code: int) -> None:
        ax.node.emcy.send(code, 0x01 if code else 0x00)

    def _send_tpdo(self, ax: _TwinAxis) -> None:
        tpdo = ax.node.tpdo[1]
        try:
            tpdo["Statusword"].raw = ax.dev.statusword
            var = "Velocity actual value" if ax.kind == "traction" else "Position actual value"
            tpdo[var].raw = int(self._actual(ax, 0x606C if ax.kind == "traction" else 0x6064))
        except KeyError:
            return
        tpdo.transmit()
        ax.last_tpdo = self._now

    def inject(self, fault: str, unit: str, axis: str = "traction", now: float = 0.0) -> None:
        ax = self.axes[2 * UNITS.index(unit) + (axis == "steering")]
        if fault == "emcy":
            ax.dev.fault(0x2310)  # CiA 301: continuous over-current
            self._emcy(ax, 0x2310)
        elif fault == "fault_bit":
            ax.dev.fault(0x5530)  # without an EMCY: only the statusword shows it
        elif fault == "power_cycle":
            self._boot(ax, now, reset_app=True)
        elif fault == "silent":
            ax.silent = True
        elif fault == "slow_sdo":
            ax.sdo_delay = 2 * self.config.sdo_timeout
        elif fault == "no_sdo":
            ax.sdo_delay = math.inf
        else:
            raise ValueError(f"inject: CiA 402 has no fault {fault!r}")
