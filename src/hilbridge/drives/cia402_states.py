"""CiA 402 state machines as pure tables: the drive's (for the twin) and the start-up (client).

No CAN, no clock, no threads: every call takes ``now`` (s). Protocol facts: CiA 402
(IEC 61800-7-201) state machine, controlword 0x6040 / statusword 0x6041 coding as tabulated in
canopen's ``canopen/profiles/p402.py`` (``State402.SW_MASK``, ``TRANSITIONTABLE``):

=========================  ==================  ============================================
state                      statusword & mask   leaves on controlword (transition)
=========================  ==================  ============================================
NOT READY TO SWITCH ON     x0xx 0000 & 0x4F    automatic -> SWITCH ON DISABLED (1)
SWITCH ON DISABLED         x1xx 0000 & 0x4F    0x06 shutdown -> READY TO SWITCH ON (2)
READY TO SWITCH ON         x01x 0001 & 0x6F    0x07 switch on -> SWITCHED ON (3);
                                               0x00 -> SWITCH ON DISABLED (7)
SWITCHED ON                x01x 0011 & 0x6F    0x0F enable -> OPERATION ENABLED (4);
                                               0x06 -> READY (6); 0x00 -> SOD (10)
OPERATION ENABLED          x01x 0111 & 0x6F    0x07 -> SWITCHED ON (5); 0x06 -> READY (8);
                                               0x00 -> SOD (9); 0x02 quick stop -> QSA (11)
QUICK STOP ACTIVE          x00x 0111 & 0x6F    0x0F -> OE (16); 0x00 -> SOD (12)
FAULT REACTION ACTIVE      x0xx 1111 & 0x4F    automatic -> FAULT (14)
FAULT                      x0xx 1000 & 0x4F    rising edge of bit 7 -> SOD (15)
=========================  ==================  ============================================

Controlword bits: 0 switch on, 1 enable voltage, 2 quick stop (active low), 3 enable
operation, 4 new set-point / homing start (mode specific), 5 change set immediately (pp),
7 fault reset (rising edge), 8 halt. Statusword bits: 0 ready to switch on, 1 switched on,
2 operation enabled, 3 fault, 4 voltage enabled, 5 quick stop (active low), 6 switch on
disabled, 7 warning, 10 target reached, 12 set-point acknowledge (pp) / homing attained (hm),
13 homing error.

:class:`Startup` brings one axis of a drive from power-on to OPERATION ENABLED, one step
per :meth:`Startup.step` call, each step with a timeout and bounded retries:

==========  =================================================  ===========================
phase       does (outputs)                                     next when (inputs)
==========  =================================================  ===========================
BOOT        NMT reset communication (0x82), once per attempt   boot-up seen -> CONFIGURE
CONFIGURE   asks for the SDO configuration job                 job done -> START
START       NMT start (0x01)                                   a statusword seen -> ENABLE
ENABLE      controlword towards OPERATION ENABLED: 0x00/0x80   OPERATION ENABLED -> HOMING
            fault reset edge, 0x06, 0x07, 0x0F                 or READY
HOMING      mode 6 set by the job; controlword 0x1F            bits 12+10 -> READY
READY       controlword 0x0F (and the set-points)              -
FAILED      nothing (the error says node, step and cause)      :meth:`Startup.restart`
==========  =================================================  ===========================

In ENABLE and HOMING a controlword goes out when it differs from the last one sent, when
the statusword changed since then, or ``resend`` after the last one: at most one
controlword per answer of the drive, never one per call. (A drive answers each RPDO with a
TPDO and every TPDO makes the client step again; repeating the same controlword at every
step would be a ping-pong as fast as the bus goes, which on a slow machine delays every
other frame, SDO replies and heartbeats included.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

__all__ = [
    "CW",
    "DeviceStateMachine",
    "Phase",
    "Startup",
    "StartupOutput",
    "StartupParams",
    "State402",
    "decode_statusword",
]


class State402(Enum):
    """The eight states of the CiA 402 drive state machine."""

    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


class CW:
    """Controlword (0x6040) commands and bits."""

    DISABLE_VOLTAGE = 0x0000
    QUICK_STOP = 0x0002
    SHUTDOWN = 0x0006
    SWITCH_ON = 0x0007
    ENABLE_OPERATION = 0x000F
    FAULT_RESET = 0x0080  # bit 7, acts on its rising edge
    NEW_SET_POINT = 0x0010  # bit 4 (pp: new set-point; hm: homing operation start)
    CHANGE_SET_IMMEDIATELY = 0x0020  # bit 5 (pp)
    HALT = 0x0100


#: (mask, value) of each state in the statusword, p402.py ``State402.SW_MASK``
_SW: tuple[tuple[int, int, State402], ...] = (
    (0x4F, 0x00, State402.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, State402.SWITCH_ON_DISABLED),
    (0x6F, 0x21, State402.READY_TO_SWITCH_ON),
    (0x6F, 0x23, State402.SWITCHED_ON),
    (0x6F, 0x27, State402.OPERATION_ENABLED),
    (0x4F, 0x08, State402.FAULT),
    (0x4F, 0x0F, State402.FAULT_REACTION_ACTIVE),
    (0x6F, 0x07, State402.QUICK_STOP_ACTIVE),
)

#: the statusword's state bits as the drive reports them (bit 4 voltage enabled set where
#: the power stage is on; bit 5 quick stop is active low)
_SW_OF: dict[State402, int] = {
    State402.NOT_READY_TO_SWITCH_ON: 0x0000,
    State402.SWITCH_ON_DISABLED: 0x0040,
    State402.READY_TO_SWITCH_ON: 0x0021,
    State402.SWITCHED_ON: 0x0033,
    State402.OPERATION_ENABLED: 0x0037,
    State402.QUICK_STOP_ACTIVE: 0x0017,
    State402.FAULT_REACTION_ACTIVE: 0x001F,
    State402.FAULT: 0x0008,
}

SW_FAULT = 0x0008
SW_TARGET_REACHED = 0x0400
SW_BIT12 = 0x1000  # pp: set-point acknowledge; hm: homing attained
SW_HOMING_ERROR = 0x2000


def decode_statusword(sw: int) -> State402 | None:
    """The state a statusword reports (None: a bit pattern no state has)."""
    for mask, value, state in _SW:
        if sw & mask == value:
            return state
    return None


def _command(cw: int) -> str | None:
    """The device-control command a controlword carries (bits 0-3 and 7), CiA 402 table."""
    b = cw & 0x000F
    if b & 0x2 == 0:
        return "disable_voltage"  # xxxx xx0x
    if b & 0x6 == 0x2:
        return "quick_stop"  # xxxx x01x
    if b & 0x7 == 0x6:
        return "shutdown"  # xxxx x110
    if b == 0x7:
        return "switch_on"  # 0111 (also disable operation from OE)
    if b == 0xF:
        return "enable_operation"  # 1111
    return None


#: (from state, command) -> to state; the device's transition table
_DEVICE_TABLE: dict[tuple[State402, str], State402] = {
    (State402.SWITCH_ON_DISABLED, "shutdown"): State402.READY_TO_SWITCH_ON,  # 2
    (State402.READY_TO_SWITCH_ON, "switch_on"): State402.SWITCHED_ON,  # 3
    (State402.READY_TO_SWITCH_ON, "enable_operation"): State402.SWITCHED_ON,  # 3 (bit 3 later)
    (State402.SWITCHED_ON, "enable_operation"): State402.OPERATION_ENABLED,  # 4
    (State402.OPERATION_ENABLED, "switch_on"): State402.SWITCHED_ON,  # 5
    (State402.SWITCHED_ON, "shutdown"): State402.READY_TO_SWITCH_ON,  # 6
    (State402.READY_TO_SWITCH_ON, "disable_voltage"): State402.SWITCH_ON_DISABLED,  # 7
    (State402.READY_TO_SWITCH_ON, "quick_stop"): State402.SWITCH_ON_DISABLED,  # 7
    (State402.OPERATION_ENABLED, "shutdown"): State402.READY_TO_SWITCH_ON,  # 8
    (State402.OPERATION_ENABLED, "disable_voltage"): State402.SWITCH_ON_DISABLED,  # 9
    (State402.SWITCHED_ON, "disable_voltage"): State402.SWITCH_ON_DISABLED,  # 10
    (State402.SWITCHED_ON, "quick_stop"): State402.SWITCH_ON_DISABLED,  # 10
    (State402.OPERATION_ENABLED, "quick_stop"): State402.QUICK_STOP_ACTIVE,  # 11
    (State402.QUICK_STOP_ACTIVE, "disable_voltage"): State402.SWITCH_ON_DISABLED,  # 12
    (State402.QUICK_STOP_ACTIVE, "enable_operation"): State402.OPERATION_ENABLED,  # 16
}


class DeviceStateMachine:
    """The drive's side: controlwords in, state and statusword out (the emulated twin's core).

    Parameters
    ----------
    quick_stop_option : int
        0x605A: 5..8 stay in QUICK STOP ACTIVE once stopped; 0..4 pass to SWITCH ON
        DISABLED when the ramp ends (:meth:`stopped`).

    Attributes
    ----------
    state : State402
        Current state (NOT READY TO SWITCH ON at power-on; :meth:`power_on` finishes the
        self-test at once: transition 1).
    fault_code : int
        0x603F error code of the last fault (0 when none).
    """

    def __init__(self, quick_stop_option: int = 6) -> None:
        self.quick_stop_option = quick_stop_option
        self.state = State402.NOT_READY_TO_SWITCH_ON
        self.fault_code = 0
        self._last_cw = 0
        self.extra_bits = 0  # mode-specific statusword bits (10, 12, 13) set by the twin

    def power_on(self) -> None:
        """Power-on: NOT READY TO SWITCH ON -> SWITCH ON DISABLED (transition 0, 1)."""
        self.state = State402.SWITCH_ON_DISABLED
        self.fault_code = 0
        self._last_cw = 0
        self.extra_bits = 0

    @property
    def statusword(self) -> int:
        """0x6041 as the drive sends it."""
        return _SW_OF[self.state] | self.extra_bits

    @property
    def enabled(self) -> bool:
        """The power stage follows set-points (OPERATION ENABLED)."""
        return self.state is State402.OPERATION_ENABLED

    @property
    def power_on_stage(self) -> bool:
        """Torque on the motor: OE, QUICK STOP ACTIVE (ramping) or FAULT REACTION ACTIVE."""
        return self.state in (
            State402.OPERATION_ENABLED,
            State402.QUICK_STOP_ACTIVE,
            State402.FAULT_REACTION_ACTIVE,
        )

    def controlword(self, cw: int) -> State402:
        """Apply a controlword (0x6040 written by RPDO or SDO); return the new state."""
        rising_reset = bool(cw & CW.FAULT_RESET) and not self._last_cw & CW.FAULT_RESET
        self._last_cw = cw
        if self.state is State402.FAULT:
            if rising_reset:
                self.state = State402.SWITCH_ON_DISABLED  # 15
                self.fault_code = 0
            return self.state
        if self.state in (State402.FAULT_REACTION_ACTIVE, State402.NOT_READY_TO_SWITCH_ON):
            return self.state
        if cw & CW.FAULT_RESET:
            return self.state  # bit 7 set: no other command is acted on
        cmd = _command(cw)
        if cmd is not None:
            self.state = _DEVICE_TABLE.get((self.state, cmd), self.state)
        return self.state

    def fault(self, code: int) -> None:
        """A fault at the drive (error code ``code``): FAULT REACTION ACTIVE (transition 13)."""
        if self.state not in (State402.FAULT, State402.FAULT_REACTION_ACTIVE):
            self.state = State402.FAULT_REACTION_ACTIVE
            self.fault_code = code

    def stopped(self) -> None:
        """The motor has come to rest: end a fault reaction (14) or a quick stop (12)."""
        if self.state is State402.FAULT_REACTION_ACTIVE:
            self.state = State402.FAULT
        elif self.state is State402.QUICK_STOP_ACTIVE and self.quick_stop_option < 5:
            self.state = State402.SWITCH_ON_DISABLED

    def quick_stop(self) -> None:
        """An internal quick stop (e.g. 0x6007 = 3 on a lost heartbeat) from OE (11)."""
        if self.state is State402.OPERATION_ENABLED:
            self.state = State402.QUICK_STOP_ACTIVE
        elif self.state in (State402.SWITCHED_ON, State402.READY_TO_SWITCH_ON):
            self.state = State402.SWITCH_ON_DISABLED


# ---------------------------------------------------------------------------- client side


class Phase(Enum):
    """Start-up phase of one axis (see the module docstring's table)."""

    BOOT = "boot"
    CONFIGURE = "configure"
    START = "start"
    ENABLE = "enable"
    HOMING = "homing"
    READY = "ready"
    FAILED = "failed"


@dataclass(frozen=True)
class StartupParams:
    """Timeouts (s) and retries of the start-up.

    Attributes
    ----------
    boot_timeout : float
        Wait for the boot-up message after NMT reset communication.
    configure_timeout : float
        Backstop for the whole SDO configuration job (the job has its own SDO timeouts).
    step_timeout : float
        Wait for each statusword step (START, each ENABLE step).
    homing_timeout : float
        Wait for homing attained.
    retries : int
        Attempts of each phase beyond the first before FAILED.
    homing : bool
        Run homing (method set by the job) before READY.
    resend : float
        Repeat an unanswered start-up controlword (same controlword, same statusword)
        after this long.
    """

    boot_timeout: float = 2.0
    configure_timeout: float = 5.0
    step_timeout: float = 0.5
    homing_timeout: float = 10.0
    retries: int = 2
    homing: bool = False
    resend: float = 0.05

    def __post_init__(self) -> None:
        from hilbridge.core.validators import ParameterError, check_positive

        for name in (
            "boot_timeout",
            "configure_timeout",
            "step_timeout",
            "homing_timeout",
            "resend",
        ):
            check_positive(f"drives.startup.{name}", getattr(self, name))
        if (
            not isinstance(self.retries, int)
            or isinstance(self.retries, bool)
            or not 0 <= self.retries <= 100
        ):
            raise ParameterError(
                "drives.startup.retries", f"must be an integer 0..100, got {self.retries!r}"
            )


@dataclass(frozen=True)
class StartupOutput:
    """What to send this step: an NMT command, a controlword, whether to start the SDO job."""

    nmt: int | None = None
    controlword: int | None = None
    start_job: bool = False


#: the controlword that moves each state one step towards OPERATION ENABLED
_TOWARDS_OE: dict[State402, int] = {
    State402.SWITCH_ON_DISABLED: CW.SHUTDOWN,
    State402.READY_TO_SWITCH_ON: CW.SWITCH_ON,
    State402.SWITCHED_ON: CW.ENABLE_OPERATION,
    State402.QUICK_STOP_ACTIVE: CW.DISABLE_VOLTAGE,  # via SOD: quick stop was not ours
    State402.NOT_READY_TO_SWITCH_ON: CW.DISABLE_VOLTAGE,
    State402.FAULT_REACTION_ACTIVE: CW.DISABLE_VOLTAGE,
}

NMT_START = 0x01
NMT_RESET_COMMUNICATION = 0x82


class Startup:
    """Start-up of one CiA 402 axis as a tick-driven state machine (pure; time passed in).

    Feed events with :meth:`on_bootup`, :meth:`on_statusword`, :meth:`on_job_done`; call
    :meth:`step` each tick and send what it returns. ``error`` names the step and the cause
    once ``phase`` is FAILED.

    Parameters
    ----------
    name : str
        The axis (e.g. ``"FL traction (node 1)"``), for errors.
    params : StartupParams
        Timeouts and retries.
    """

    def __init__(self, name: str, params: StartupParams | None = None) -> None:
        self.name = name
        self.params = params if params is not None else StartupParams()
        self.restart()

    def restart(self) -> None:
        """Back to BOOT (explicit recovery; never called by the machine itself)."""
        self.phase = Phase.BOOT
        self.error: str | None = None
        self.statusword: int | None = None
        self.attempt = 0
        self._entered: float | None = None  # time the current phase/step began
        self._sent = False  # this attempt's NMT / job request went out
        self._booted = False
        self._job: bool | None = None  # None: running; True ok; False failed
        self._job_error = ""
        self._last_state: State402 | None = None
        self._emitted: tuple[int, int | None, float] | None = None  # (cw, statusword, t)
        self._homing_started = False

    # -- events --------------------------------------------------------------------------
    def on_bootup(self, now: float) -> None:
        """The node's boot-up message (0x700 + n, data 0x00) arrived."""
        self._booted = True

    def on_statusword(self, now: float, sw: int) -> None:
        """A statusword (TPDO or SDO) arrived."""
        self.statusword = sw

    def on_job_done(self, now: float, ok: bool, error: str = "") -> None:
        """The SDO configuration job finished (``error`` names node, object, abort code)."""
        self._job = ok
        self._job_error = error

    # -- the table ----------------------------------------------------------------------
    @property
    def state(self) -> State402 | None:
        """The drive state of the last statusword (None before one)."""
        return None if self.statusword is None else decode_statusword(self.statusword)

    def _go(self, now: float, phase: Phase) -> None:
        self.phase = phase
        self.attempt = 0
        self._entered = now
        self._sent = False

    def _emit(self, now: float, cw: int, urgent: bool) -> StartupOutput:
        """``cw`` if it is news to the drive (see the module docstring), else nothing."""
        last = self._emitted
        if (
            last is None
            or urgent
            or self.statusword != last[1]
            or not last[2] <= now < last[2] + self.params.resend
        ):
            self._emitted = (cw, self.statusword, now)
            return StartupOutput(controlword=cw)
        return StartupOutput()

    def _last_cw(self) -> int | None:
        return None if self._emitted is None else self._emitted[0]

    def _timed_out(self, now: float, limit: float) -> bool:
        return self._entered is not None and now - self._entered > limit

    def _retry_or_fail(self, now: float, why: str) -> StartupOutput:
        if self.attempt < self.params.retries:
            self.attempt += 1
            self._entered = now
            self._sent = False
            return StartupOutput()
        self.phase = Phase.FAILED
        self.error = f"{self.name}: {why} (after {self.attempt + 1} attempts)"
        return StartupOutput()

    def step(self, now: float) -> StartupOutput:
        """Advance at ``now`` (s); return what to send."""
        if not math.isfinite(now):
            self.phase, self.error = Phase.FAILED, f"{self.name}: non-finite time {now!r}"
            return StartupOutput()
        if self._entered is None:
            self._entered = now
        p = self.params
        phase = self.phase
        if phase is Phase.BOOT:
            if self._booted:
                self._go(now, Phase.CONFIGURE)
                self._job = None
                return StartupOutput(start_job=True)
            if not self._sent:
                self._sent = True
                self._entered = now  # boot_timeout counts from the reset (a retry's too)
                return StartupOutput(nmt=NMT_RESET_COMMUNICATION)
            if self._timed_out(now, p.boot_timeout):
                return self._retry_or_fail(now, f"no boot-up within {p.boot_timeout:g} s")
            return StartupOutput()
        if phase is Phase.CONFIGURE:
            if self._job is True:
                self._go(now, Phase.START)
                self.statusword = None
                self._sent = True
                return StartupOutput(nmt=NMT_START)
            if self._job is False:
                self.phase = Phase.FAILED
                self.error = f"{self.name}: configuration: {self._job_error}"
                return StartupOutput()
            if self._timed_out(now, p.configure_timeout):
                self.phase = Phase.FAILED
                self.error = f"{self.name}: configuration took more than {p.configure_timeout:g} s"
            return StartupOutput()
        if phase is Phase.START:
            if self.statusword is not None:
                self._go(now, Phase.ENABLE)
                return self._enable(now)
            if self._timed_out(now, p.step_timeout):
                out = self._retry_or_fail(
                    now, f"no statusword within {p.step_timeout:g} s of NMT start"
                )
                if self.phase is Phase.START:
                    self._sent = True
                    return StartupOutput(nmt=NMT_START)
                return out
            return StartupOutput()
        if phase is Phase.ENABLE:
            return self._enable(now)
        if phase is Phase.HOMING:
            return self._homing(now)
        if phase is Phase.READY:
            return StartupOutput(controlword=CW.ENABLE_OPERATION)
        return StartupOutput()

    def _enable(self, now: float) -> StartupOutput:
        state = self.state
        p = self.params
        if state is State402.OPERATION_ENABLED:
            self._go(now, Phase.HOMING if p.homing else Phase.READY)
            if p.homing:
                return self._homing(now)
            return StartupOutput(controlword=CW.ENABLE_OPERATION)
        if state is not self._last_state:
            self._last_state = state  # progress: each state gets its own step_timeout
            self._entered = now
        last = self._last_cw()
        if state is State402.FAULT:
            # fault reset: bit 7 low, then high (a rising edge) at once; the next low
            # waits for the drive (or resend)
            rising = last == CW.DISABLE_VOLTAGE
            cw = CW.FAULT_RESET if rising else CW.DISABLE_VOLTAGE
            urgent = rising or last != CW.FAULT_RESET
        else:
            cw = _TOWARDS_OE.get(state, CW.DISABLE_VOLTAGE) if state else CW.DISABLE_VOLTAGE
            urgent = cw != last
        if self._timed_out(now, p.step_timeout):
            name = state.value if state else f"statusword 0x{self.statusword or 0:04X}"
            self._retry_or_fail(now, f"stuck in {name} (controlword 0x{cw:04X})")
            if self.phase is Phase.FAILED:
                return StartupOutput()
        return self._emit(now, cw, urgent)

    def _homing(self, now: float) -> StartupOutput:
        p = self.params
        sw = self.statusword or 0
        if self.state is not State402.OPERATION_ENABLED:
            self.phase = Phase.FAILED
            self.error = f"{self.name}: left OPERATION ENABLED while homing (0x{sw:04X})"
            return StartupOutput()
        if sw & SW_HOMING_ERROR:
            self.phase = Phase.FAILED
            self.error = f"{self.name}: homing error (statusword 0x{sw:04X})"
            return StartupOutput()
        if self._homing_started and sw & SW_BIT12 and sw & SW_TARGET_REACHED:
            self._go(now, Phase.READY)
            return StartupOutput(controlword=CW.ENABLE_OPERATION)
        if self._timed_out(now, p.homing_timeout):
            self.phase = Phase.FAILED
            self.error = f"{self.name}: homing not attained within {p.homing_timeout:g} s"
            return StartupOutput()
        if not self._homing_started:
            self._homing_started = True
            return self._emit(now, CW.ENABLE_OPERATION, urgent=True)  # bit 4 low first
        cw = CW.ENABLE_OPERATION | CW.NEW_SET_POINT
        return self._emit(now, cw, urgent=cw != self._last_cw())
