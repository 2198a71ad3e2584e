"""The CiA 402 tables: the drive's state machine and the client's start-up, step by step."""

from __future__ import annotations

import pytest

from hilbridge.core.params import ParameterError
from hilbridge.drives.cia402_states import (
    CW,
    DeviceStateMachine,
    Phase,
    Startup,
    StartupParams,
    State402,
    decode_statusword,
)

S = State402


@pytest.mark.parametrize(
    ("sw", "state"),
    [
        (0x0000, S.NOT_READY_TO_SWITCH_ON),
        (0x0040, S.SWITCH_ON_DISABLED),
        (0x0250, S.SWITCH_ON_DISABLED),  # other bits (remote, voltage) do not matter
        (0x0021, S.READY_TO_SWITCH_ON),
        (0x0031, S.READY_TO_SWITCH_ON),
        (0x0023, S.SWITCHED_ON),
        (0x0027, S.OPERATION_ENABLED),
        (0x1637, S.OPERATION_ENABLED),
        (0x0007, S.QUICK_STOP_ACTIVE),
        (0x000F, S.FAULT_REACTION_ACTIVE),
        (0x0008, S.FAULT),
        (0x0228, S.FAULT),
    ],
)
def test_decode_statusword(sw: int, state: State402) -> None:
    assert decode_statusword(sw) is state


def test_every_state_encodes_to_itself() -> None:
    dev = DeviceStateMachine()
    for state in S:
        dev.state = state
        assert decode_statusword(dev.statusword) is state


def _device_after(*cws: int) -> DeviceStateMachine:
    dev = DeviceStateMachine()
    dev.power_on()
    for cw in cws:
        dev.controlword(cw)
    return dev


def test_device_enable_sequence_and_transitions() -> None:
    dev = DeviceStateMachine()
    assert dev.state is S.NOT_READY_TO_SWITCH_ON
    assert dev.controlword(CW.SHUTDOWN) is S.NOT_READY_TO_SWITCH_ON  # not before power-on
    dev.power_on()
    assert dev.state is S.SWITCH_ON_DISABLED
    assert dev.controlword(CW.ENABLE_OPERATION) is S.SWITCH_ON_DISABLED  # no shortcut
    assert dev.controlword(CW.SHUTDOWN) is S.READY_TO_SWITCH_ON  # 2
    assert dev.controlword(CW.SWITCH_ON) is S.SWITCHED_ON  # 3
    assert dev.controlword(CW.ENABLE_OPERATION) is S.OPERATION_ENABLED  # 4
    assert dev.enabled and dev.power_on_stage
    assert dev.controlword(CW.SWITCH_ON) is S.SWITCHED_ON  # 5
    assert dev.controlword(CW.ENABLE_OPERATION) is S.OPERATION_ENABLED
    assert dev.controlword(CW.SHUTDOWN) is S.READY_TO_SWITCH_ON  # 8
    assert _device_after(0x06, 0x07, 0x0F, 0x00).state is S.SWITCH_ON_DISABLED  # 9
    assert _device_after(0x06, 0x07, 0x00).state is S.SWITCH_ON_DISABLED  # 10
    assert _device_after(0x06, 0x00).state is S.SWITCH_ON_DISABLED  # 7
    assert _device_after(0x06, 0x07, 0x06).state is S.READY_TO_SWITCH_ON  # 6


def test_device_quick_stop_and_option() -> None:
    dev = _device_after(0x06, 0x07, 0x0F)
    assert dev.controlword(CW.QUICK_STOP) is S.QUICK_STOP_ACTIVE  # 11
    assert dev.power_on_stage and not dev.enabled
    dev.stopped()
    assert dev.state is S.QUICK_STOP_ACTIVE  # option 6: stay in QSA
    assert dev.controlword(CW.ENABLE_OPERATION) is S.OPERATION_ENABLED  # 16
    dev.controlword(CW.QUICK_STOP)
    assert dev.controlword(CW.DISABLE_VOLTAGE) is S.SWITCH_ON_DISABLED  # 12
    dev2 = DeviceStateMachine(quick_stop_option=2)
    dev2.power_on()
    for cw in (0x06, 0x07, 0x0F):
        dev2.controlword(cw)
    dev2.quick_stop()  # e.g. 0x6007 = 3 on a lost heartbeat
    assert dev2.state is S.QUICK_STOP_ACTIVE
    dev2.stopped()
    assert dev2.state is S.SWITCH_ON_DISABLED  # option 2: to SOD at standstill


def test_device_fault_and_reset_needs_a_rising_edge() -> None:
    dev = _device_after(0x06, 0x07, 0x0F)
    dev.fault(0x2310)
    assert dev.state is S.FAULT_REACTION_ACTIVE and dev.fault_code == 0x2310
    assert dev.controlword(CW.FAULT_RESET) is S.FAULT_REACTION_ACTIVE  # not while reacting
    dev.stopped()
    assert dev.state is S.FAULT and dev.statusword & 0x08
    # bit 7 was already high (sent during the reaction): holding it is no edge
    assert dev.controlword(CW.FAULT_RESET) is S.FAULT
    assert dev.controlword(CW.DISABLE_VOLTAGE) is S.FAULT
    assert dev.controlword(CW.FAULT_RESET) is S.SWITCH_ON_DISABLED  # 15, on the edge
    assert dev.fault_code == 0
    # bit 7 held high: no other command is executed
    assert dev.controlword(CW.FAULT_RESET | CW.SHUTDOWN) is S.SWITCH_ON_DISABLED
    assert dev.controlword(CW.SHUTDOWN) is S.READY_TO_SWITCH_ON


class FakeDrive:
    """A drive on the other side of the start-up, driven by its outputs."""

    def __init__(self) -> None:
        self.dev = DeviceStateMachine()
        self.booted = False
        self.started = False

    def apply(self, out) -> None:  # type: ignore[no-untyped-def]
        if out.nmt == 0x82:
            self.dev.power_on()
            self.booted = True
        if out.nmt == 0x01:
            self.started = True
        if out.controlword is not None:
            self.dev.controlword(out.controlword)


def _run(st: Startup, drive: FakeDrive, t0: float, n: int, dt: float = 0.01) -> float:
    t = t0
    for _ in range(n):
        out = st.step(t)
        drive.apply(out)
        if out.nmt == 0x82:
            st.on_bootup(t)
        if out.start_job:
            st.on_job_done(t, True)
        if drive.started:
            st.on_statusword(t, drive.dev.statusword)
        t += dt
    return t


def test_startup_reaches_ready_in_order() -> None:
    st, drive = Startup("FL traction (node 1)"), FakeDrive()
    seen = []
    t = 0.0
    for _ in range(20):
        out = st.step(t)
        seen.append((st.phase, out.nmt, out.controlword, out.start_job))
        drive.apply(out)
        if out.nmt == 0x82:
            st.on_bootup(t)
        if out.start_job:
            st.on_job_done(t, True)
        if drive.started:
            st.on_statusword(t, drive.dev.statusword)
        t += 0.01
    assert st.phase is Phase.READY and drive.dev.state is S.OPERATION_ENABLED
    nmts = [n for _, n, _, _ in seen if n is not None]
    assert nmts == [0x82, 0x01]  # reset communication, then start: once each
    cws = [c for _, _, c, _ in seen if c is not None]
    assert cws[:3] == [0x06, 0x07, 0x0F] and set(cws[3:]) == {0x0F}


def test_startup_fault_reset_is_an_edge() -> None:
    st, drive = Startup("x"), FakeDrive()
    drive.dev.power_on()
    drive.dev.fault(0x5530)
    drive.dev.stopped()
    st.on_bootup(0.0)
    t = 0.0
    cws = []
    for _ in range(15):
        out = st.step(t)
        if out.start_job:
            st.on_job_done(t, True)
        if out.nmt == 0x01:
            drive.started = True
        if out.controlword is not None:
            cws.append(out.controlword)
            drive.dev.controlword(out.controlword)
        if drive.started:
            st.on_statusword(t, drive.dev.statusword)
        t += 0.01
    assert st.phase is Phase.READY
    assert cws[:2] == [0x00, 0x80]  # low, then high: the rising edge of bit 7


def test_startup_no_bootup_retries_then_fails_naming_the_axis() -> None:
    st = Startup("RR steering (node 8)", StartupParams(boot_timeout=0.1, retries=2))
    resets = 0
    t = 0.0
    while st.phase is not Phase.FAILED and t < 5:
        if st.step(t).nmt == 0x82:
            resets += 1
        t += 0.01
    assert resets == 3  # the first try and two retries
    assert st.error == "RR steering (node 8): no boot-up within 0.1 s (after 3 attempts)"
    assert 0.3 < t < 0.4  # three timeouts of 0.1 s
    assert st.step(t).nmt is None  # FAILED sends nothing until restart()
    st.restart()
    assert st.phase is Phase.BOOT and st.step(t).nmt == 0x82


def test_startup_job_error_and_stuck_state() -> None:
    st = Startup("a")
    st.step(0.0)
    st.on_bootup(0.0)
    assert st.step(0.01).start_job
    st.on_job_done(0.02, False, "node 1: SDO abort 0x06020000 writing 0x6060:00")
    st.step(0.03)
    assert st.phase is Phase.FAILED
    assert st.error == "a: configuration: node 1: SDO abort 0x06020000 writing 0x6060:00"
    # a drive that stays in SWITCH ON DISABLED whatever it is told
    st2 = Startup("b", StartupParams(step_timeout=0.05, retries=1))
    st2.on_bootup(0.0)
    t = 0.0
    while st2.phase is not Phase.FAILED and t < 2:
        out = st2.step(t)
        if out.start_job:
            st2.on_job_done(t, True)
        if st2.phase in (Phase.START, Phase.ENABLE):
            st2.on_statusword(t, 0x0040)
        t += 0.01
    assert st2.error is not None
    assert "stuck in SWITCH ON DISABLED (controlword 0x0006)" in st2.error
    assert "after 2 attempts" in st2.error


def test_startup_homing() -> None:
    st, drive = Startup("FL steering", StartupParams(homing=True, homing_timeout=0.2)), FakeDrive()
    t = _run(st, drive, 0.0, 10)
    assert st.phase is Phase.HOMING
    t += st.params.resend  # the unanswered 0x1F is repeated after resend
    assert st.step(t).controlword == 0x1F  # bit 4: homing operation start
    st.on_statusword(t, drive.dev.statusword | 0x1400)  # attained + target reached
    assert st.step(t + 0.01).controlword == 0x0F and st.phase is Phase.READY
    st2, drive2 = Startup("x", StartupParams(homing=True, homing_timeout=0.2)), FakeDrive()
    t = _run(st2, drive2, 0.0, 40)
    assert st2.phase is Phase.FAILED and "homing not attained within 0.2 s" in (st2.error or "")


def test_startup_params_validated() -> None:
    with pytest.raises(ParameterError, match="drives.startup.retries"):
        StartupParams(retries=-1)
    with pytest.raises(ParameterError, match="drives.startup.step_timeout"):
        StartupParams(step_timeout=0)


def test_startup_sends_a_controlword_only_when_it_is_news() -> None:
    # a drive stuck in SWITCHED ON that answers every controlword with the same statusword:
    # 0x0F goes out once, then once per resend, however often the client steps
    st = Startup("x", StartupParams(step_timeout=10.0, resend=0.05))
    st.on_bootup(0.0)
    t, cws = 0.0, []
    while t < 1.0:
        out = st.step(t)
        if out.start_job:
            st.on_job_done(t, True)
        if st.phase in (Phase.START, Phase.ENABLE):
            st.on_statusword(t, 0x0233)  # SWITCHED ON, each step (a TPDO per RPDO)
        if out.controlword is not None:
            cws.append((round(t, 4), out.controlword))
        t += 0.001
    assert {c for _, c in cws} == {0x0F}
    assert 19 <= len(cws) <= 21  # 1 s / 0.05 s, not 1000
    gaps = [b[0] - a[0] for a, b in zip(cws, cws[1:], strict=False)]
    assert min(gaps) >= 0.05 - 1e-9
    # a changed statusword is answered at once
    st2, drive = Startup("y"), FakeDrive()
    _run(st2, drive, 0.0, 10, dt=0.001)  # boot, job, start, 0x06, 0x07, 0x0F: no resend wait
    assert st2.phase is Phase.READY


def test_startup_fault_reset_with_the_clock_held() -> None:
    # lockstep before the first position frame: the drives' clock stands still; the edge
    # 0x00 -> 0x80 must not wait for a resend that never comes
    st, drive = Startup("x"), FakeDrive()
    drive.dev.power_on()
    drive.dev.fault(0x5530)
    drive.dev.stopped()
    st.on_bootup(0.0)
    cws = []
    for _ in range(15):
        out = st.step(0.0)
        if out.start_job:
            st.on_job_done(0.0, True)
        if out.nmt == 0x01:
            drive.started = True
        if out.controlword is not None and st.phase is not Phase.READY:  # as the adapter
            cws.append(out.controlword)
            drive.dev.controlword(out.controlword)
        if drive.started:
            st.on_statusword(0.0, drive.dev.statusword)
    assert st.phase is Phase.READY
    assert cws == [0x00, 0x80, 0x06, 0x07, 0x0F]
