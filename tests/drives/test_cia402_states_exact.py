"""The CiA 402 tables at their edges: controlword bit patterns, timer origins, homing bits.

tests/drives/test_cia402_states.py walks the state machines through their usual paths; here
each rule of the module docstring's tables is pinned where a slip would hide: the
device-control commands by their bit patterns (CiA 402 / IEC 61800-7-201 table, as in
canopen's p402.py), the exact step at which a timeout fires and from when it counts, and
homing attained as bits 12 *and* 10 (bit 13 clear). Times are binary fractions, so each
boundary is exact.
"""

from __future__ import annotations

import pytest

from hilbridge.core.params import ParameterError
from hilbridge.drives.cia402_states import (
    CW,
    DeviceStateMachine,
    Phase,
    Startup,
    StartupOutput,
    StartupParams,
    State402,
)

S = State402
SW_SOD, SW_SWITCHED_ON, SW_OE = 0x0040, 0x0033, 0x0037


def _enabled_device() -> DeviceStateMachine:
    dev = DeviceStateMachine()
    dev.power_on()
    for cw in (CW.SHUTDOWN, CW.SWITCH_ON, CW.ENABLE_OPERATION):
        dev.controlword(cw)
    assert dev.state is S.OPERATION_ENABLED
    return dev


@pytest.mark.parametrize("cw", [0x0000, 0x0001, 0x0004, 0x0005, 0x0009, 0x000D])
def test_disable_voltage_is_bit_1_low_whatever_bits_0_2_3(cw: int) -> None:
    """Disable voltage: xxxx xx0x (transition 9 from OPERATION ENABLED)."""
    dev = _enabled_device()
    assert dev.controlword(cw) is S.SWITCH_ON_DISABLED


@pytest.mark.parametrize("cw", [0x0002, 0x0003, 0x000A, 0x000B])
def test_quick_stop_is_bits_2_1_equal_01_whatever_bits_0_3(cw: int) -> None:
    """Quick stop: xxxx x01x (transition 11 from OPERATION ENABLED)."""
    dev = _enabled_device()
    assert dev.controlword(cw) is S.QUICK_STOP_ACTIVE


def test_internal_quick_stop_by_state() -> None:
    """quick_stop(): OE ramps (QSA); SWITCHED ON and READY, no torque, go to SOD; others stay."""
    for state, after in [
        (S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE),
        (S.SWITCHED_ON, S.SWITCH_ON_DISABLED),
        (S.READY_TO_SWITCH_ON, S.SWITCH_ON_DISABLED),
        (S.SWITCH_ON_DISABLED, S.SWITCH_ON_DISABLED),
        (S.FAULT, S.FAULT),
        (S.QUICK_STOP_ACTIVE, S.QUICK_STOP_ACTIVE),
    ]:
        dev = DeviceStateMachine()
        dev.power_on()
        dev.state = state
        dev.quick_stop()
        assert dev.state is after, state


# ------------------------------------------------------------------------------- start-up


def _to_enable(st: Startup, t: float, sw: int) -> None:
    """BOOT -> CONFIGURE -> START -> ENABLE at time t, the drive answering ``sw``."""
    st.on_bootup(t)
    assert st.step(t).start_job
    st.on_job_done(t, True)
    assert st.step(t).nmt == 0x01
    st.on_statusword(t, sw)


def test_a_new_startup_has_no_error_and_no_statusword() -> None:
    st = Startup("x")
    assert st.phase is Phase.BOOT
    assert st.error is None and st.statusword is None and st.state is None


def test_a_failed_job_without_a_message_names_only_the_step() -> None:
    st = Startup("FL traction (node 1)")
    st.on_bootup(0.0)
    assert st.step(0.0).start_job
    st.on_job_done(0.0, False)
    st.step(0.0)
    assert st.phase is Phase.FAILED and st.error == "FL traction (node 1): configuration: "


def test_a_timeout_fires_only_after_more_than_its_limit() -> None:
    """'within 0.25 s': at exactly 0.25 s nothing yet; the first step after it retries."""
    st = Startup("x", StartupParams(boot_timeout=0.25, retries=1))
    assert st.step(0.0).nmt == 0x82
    assert st.step(0.25).nmt is None and st.attempt == 0
    st.step(0.25 + 2**-10)
    assert st.attempt == 1  # the retry: the next step resends the reset
    assert st.step(0.25 + 2**-9).nmt == 0x82


def test_the_start_timeout_counts_from_the_nmt_start() -> None:
    """START: the first step more than step_timeout after NMT start repeats NMT start."""
    st = Startup("x", StartupParams(step_timeout=0.5, retries=1))
    st.on_bootup(0.0)
    assert st.step(0.0).start_job
    st.on_job_done(1.0, True)
    assert st.step(1.0).nmt == 0x01  # START entered at t = 1.0
    assert st.step(1.625).nmt == 0x01  # 0.625 s later: no statusword, NMT start again
    assert st.attempt == 1


def test_retries_count_from_each_phase_start() -> None:
    """Each phase has 1 + retries attempts of step_timeout: a drive stuck in SOD fails
    ENABLE at the first step after 2 x 0.5 s, not after 0.5 s, and a retry's timer counts
    from the step that retried."""
    st = Startup("b", StartupParams(step_timeout=0.5, retries=1, resend=0.25))
    _to_enable(st, 0.0, SW_SOD)
    assert st.step(0.0).controlword == CW.SHUTDOWN
    assert st.step(0.625).controlword == CW.SHUTDOWN  # timed out: retry (resent)
    assert st.phase is Phase.ENABLE and st.attempt == 1
    assert st.step(1.0).controlword == CW.SHUTDOWN  # resend; 0.375 s into the retry
    out = st.step(1.1875)  # 0.5625 s after the retry began
    assert st.phase is Phase.FAILED and out.controlword is None  # FAILED sends nothing
    assert st.error == "b: stuck in SWITCH ON DISABLED (controlword 0x0006) (after 2 attempts)"


def test_each_state_gets_its_own_step_timeout() -> None:
    """Progress resets the timer: 0.375 s in each of three states (1.125 s in all) passes
    a 0.5 s step timeout, with no retries; the timer starts at the step that saw the state."""
    st = Startup("x", StartupParams(step_timeout=0.5, retries=0, resend=1.0))
    dev = DeviceStateMachine()
    dev.power_on()
    _to_enable(st, 0.0, dev.statusword)
    t = 0.0
    for _ in range(3):
        out = st.step(t)
        assert st.phase is Phase.ENABLE and out.controlword is not None
        dev.controlword(out.controlword)
        t += 0.375
        st.step(t)  # still waiting for the answer: nothing new, not timed out
        assert st.phase is Phase.ENABLE
        st.on_statusword(t, dev.statusword)
    assert dev.state is S.OPERATION_ENABLED
    out = st.step(t)
    assert st.phase is Phase.READY and out.controlword == CW.ENABLE_OPERATION
    # stuck after progress: the timer runs from the step that saw the new state
    st2 = Startup("y", StartupParams(step_timeout=0.5, retries=0, resend=1.0))
    _to_enable(st2, 0.0, SW_SOD)
    assert st2.step(0.0).controlword == CW.SHUTDOWN
    st2.on_statusword(0.25, 0x0021)  # READY TO SWITCH ON
    assert st2.step(0.25).controlword == CW.SWITCH_ON
    st2.step(0.5)
    assert st2.phase is Phase.ENABLE
    st2.step(0.8125)  # 0.5625 s after the step that saw READY
    assert st2.phase is Phase.FAILED
    assert st2.error == "y: stuck in READY TO SWITCH ON (controlword 0x0007) (after 1 attempts)"


def test_a_statusword_of_no_state_is_named_by_its_value() -> None:
    st = Startup("x", StartupParams(step_timeout=0.5, retries=0))
    _to_enable(st, 0.0, 0x0001)  # bit 0 alone: no state has it
    assert st.state is None
    assert st.step(0.0).controlword == CW.DISABLE_VOLTAGE
    st.step(0.625)
    assert st.error == "x: stuck in statusword 0x0001 (controlword 0x0000) (after 1 attempts)"


def test_the_resend_window_is_half_open() -> None:
    """The same controlword to the same statusword: not again at the same time, nor before
    resend; again at exactly resend after it."""
    st = Startup("x", StartupParams(step_timeout=10.0, resend=0.0625))
    _to_enable(st, 0.5, SW_SWITCHED_ON)
    assert st.step(0.5).controlword == CW.ENABLE_OPERATION
    assert st.step(0.5).controlword is None
    assert st.step(0.53125).controlword is None
    assert st.step(0.5625).controlword == CW.ENABLE_OPERATION


def test_fault_reset_waits_for_the_drive_after_the_edge() -> None:
    """0x00 then 0x80 at once (the edge); then the next 0x00 waits for an answer (a new
    statusword) or the resend time: no 0x00/0x80 ping-pong while the drive is silent."""
    st = Startup("x", StartupParams(step_timeout=10.0, resend=0.0625))
    _to_enable(st, 0.0, 0x0008)  # FAULT
    assert st.step(0.0).controlword == CW.DISABLE_VOLTAGE
    assert st.step(0.0).controlword == CW.FAULT_RESET
    assert st.step(0.0).controlword is None
    assert st.step(0.03125).controlword is None
    assert st.step(0.0625).controlword == CW.DISABLE_VOLTAGE  # resend: low again
    assert st.step(0.0625).controlword == CW.FAULT_RESET  # and the edge at once


def _homing_startup(timeout: float = 0.25) -> Startup:
    return Startup("FL steering", StartupParams(homing=True, homing_timeout=timeout))


def test_homing_from_a_drive_already_enabled_starts_with_bit_4_low() -> None:
    """HOMING starts homing on a rising edge of bit 4: 0x0F first, then 0x1F, even when
    the drive was OPERATION ENABLED before the start-up said anything; with the clock held
    and the drive answering the same statusword, 0x1F goes out at once."""
    st = _homing_startup()
    _to_enable(st, 0.0, SW_OE)
    out = [st.step(0.0).controlword for _ in range(3)]
    assert st.phase is Phase.HOMING
    assert out == [CW.ENABLE_OPERATION, CW.ENABLE_OPERATION | CW.NEW_SET_POINT, None]


@pytest.mark.parametrize(
    ("sw", "ready"),
    [
        (SW_OE | 0x1400, True),  # bits 12 + 10: homing attained, target reached
        (SW_OE | 0x1000, False),  # attained without target reached: still moving
        (SW_OE | 0x0400, False),  # target reached alone: not attained
    ],
)
def test_homing_attained_needs_bits_12_and_10(sw: int, ready: bool) -> None:
    st = _homing_startup()
    _to_enable(st, 0.0, SW_OE)
    st.step(0.0)
    st.step(0.0)  # 0x1F: homing started
    st.on_statusword(0.0, sw)
    out = st.step(0.0)
    assert (st.phase is Phase.READY) is ready
    # not ready: the changed statusword is answered with the homing start held (0x1F)
    assert out.controlword == (CW.ENABLE_OPERATION if ready else 0x1F)


def test_homing_failures_name_the_statusword() -> None:
    st = _homing_startup()
    _to_enable(st, 0.0, SW_OE)
    st.step(0.0)
    st.on_statusword(0.0, SW_OE | 0x2000)  # bit 13: homing error
    assert st.step(0.0).controlword is None
    assert st.phase is Phase.FAILED
    assert st.error == "FL steering: homing error (statusword 0x2037)"
    st2 = _homing_startup()
    _to_enable(st2, 0.0, SW_OE)
    st2.step(0.0)
    st2.on_statusword(0.0, 0x0000)  # the drive dropped to NOT READY TO SWITCH ON
    st2.step(0.0)
    assert st2.phase is Phase.FAILED
    assert st2.error == "FL steering: left OPERATION ENABLED while homing (0x0000)"


def test_the_homing_timeout_counts_from_operation_enabled() -> None:
    st = _homing_startup(timeout=0.25)
    _to_enable(st, 0.0, SW_SWITCHED_ON)
    assert st.step(0.0).controlword == CW.ENABLE_OPERATION
    st.on_statusword(0.5, SW_OE)
    assert st.step(0.5).controlword == CW.ENABLE_OPERATION  # HOMING entered at 0.5
    assert st.phase is Phase.HOMING
    st.step(0.75)
    assert st.phase is Phase.HOMING  # exactly the timeout: not more
    st.step(0.8125)
    assert st.phase is Phase.FAILED
    assert st.error == "FL steering: homing not attained within 0.25 s"


def test_device_before_power_on_and_after_a_power_cycle() -> None:
    dev = DeviceStateMachine()
    assert dev.fault_code == 0 and dev.quick_stop_option == 6
    # before power-on nothing is acted on, a fault reset included
    assert dev.controlword(CW.FAULT_RESET) is S.NOT_READY_TO_SWITCH_ON
    dev = _enabled_device()
    dev.fault(0x2310)
    dev.controlword(CW.FAULT_RESET)  # bit 7 high during the reaction
    dev.stopped()
    assert dev.state is S.FAULT
    dev.power_on()  # a power cycle clears the fault and the controlword history
    assert dev.state is S.SWITCH_ON_DISABLED and dev.fault_code == 0
    dev.fault(0x5530)
    dev.stopped()
    assert dev.controlword(CW.FAULT_RESET) is S.SWITCH_ON_DISABLED  # an edge after the cycle


@pytest.mark.parametrize(("option", "after"), [(4, S.SWITCH_ON_DISABLED), (5, S.QUICK_STOP_ACTIVE)])
def test_quick_stop_option_code_5_is_the_first_to_stay(option: int, after: State402) -> None:
    """0x605A: 1..4 go to SWITCH ON DISABLED when stopped, 5..8 stay in QUICK STOP ACTIVE."""
    dev = DeviceStateMachine(quick_stop_option=option)
    dev.power_on()
    for cw in (CW.SHUTDOWN, CW.SWITCH_ON, CW.ENABLE_OPERATION, CW.QUICK_STOP):
        dev.controlword(cw)
    dev.stopped()
    assert dev.state is after


def test_startup_retries_bounds_and_message() -> None:
    for ok in (0, 100):
        assert StartupParams(retries=ok).retries == ok
    for bad in (-1, 101, True, 1.5, "2"):
        with pytest.raises(ParameterError) as info:
            StartupParams(retries=bad)  # type: ignore[arg-type]
        assert str(info.value) == f"drives.startup.retries: must be an integer 0..100, got {bad!r}"


def test_a_non_finite_time_fails_the_startup() -> None:
    st = Startup("x")
    assert st.step(float("nan")) == StartupOutput()
    assert st.phase is Phase.FAILED and st.error == "x: non-finite time nan"


def test_a_boot_retry_waits_boot_timeout_after_its_own_reset() -> None:
    st = Startup("x", StartupParams(boot_timeout=0.25, retries=2))
    assert st.step(0.0).nmt == 0x82
    assert st.step(0.3125).nmt is None and st.attempt == 1  # timed out: retry
    assert st.step(0.625).nmt == 0x82  # the retry's reset, at the next step
    st.step(0.875)  # exactly boot_timeout after it: still waiting
    assert st.attempt == 1
    st.step(0.9375)
    assert st.attempt == 2


def test_the_configure_timeout_counts_from_the_boot_up() -> None:
    st = Startup("x", StartupParams(configure_timeout=0.5))
    st.step(0.0)
    st.on_bootup(1.0)
    assert st.step(1.0).start_job
    st.step(1.5)
    assert st.phase is Phase.CONFIGURE
    st.step(1.5625)
    assert st.phase is Phase.FAILED and st.error == "x: configuration took more than 0.5 s"


def test_start_ignores_a_statusword_from_before_the_nmt_start() -> None:
    """START waits for a statusword after NMT start: one seen before (an SDO read while
    configuring) does not count."""
    st = Startup("x", StartupParams(step_timeout=0.5, retries=1))
    st.on_bootup(0.0)
    assert st.step(0.0).start_job
    st.on_statusword(0.0, SW_OE)
    st.on_job_done(0.0, True)
    assert st.step(0.0).nmt == 0x01
    assert st.statusword is None and st.state is None
    st.step(0.25)
    assert st.phase is Phase.START
    assert st.step(0.5625).nmt == 0x01  # the retry
    out = st.step(1.125)
    assert st.phase is Phase.FAILED and out.nmt is None
    assert st.error == "x: no statusword within 0.5 s of NMT start (after 2 attempts)"


def test_ready_sends_enable_operation_every_step() -> None:
    st = Startup("x")
    _to_enable(st, 0.0, SW_OE)
    assert [st.step(0.0).controlword for _ in range(3)] == [CW.ENABLE_OPERATION] * 3
    assert st.phase is Phase.READY
