"""Both nodes in one process: lockstep against the simulator, determinism, rate checks."""

from __future__ import annotations

import pytest

from hilbridge.core.drive import DriveParams
from hilbridge.core.metrics import summary as sim_summary
from hilbridge.core.params import ControllerParams, NoiseParams, SimParams
from hilbridge.core.simulate import simulate
from hilbridge.nodes.runner import RunConfig, run_in_process

PERIOD = 0.01


def test_lockstep_demo_matches_sim(channel: str) -> None:
    """Ideal drives, lockstep: the CAN loop reproduces `hilbridge sim` (2 % or 1 mm)."""
    cp = ControllerParams(controller="smc")
    noise = NoiseParams(kind="fast", seed=3)
    duration = 15.0
    res = run_in_process(
        RunConfig(
            controller=cp,
            noise=noise,
            drive=DriveParams(ideal=True),
            duration=duration,
            lockstep=True,
            bus={"interface": "virtual", "channel": channel},
        )
    )
    ref = sim_summary(simulate(SimParams(controller=cp, noise=noise, duration=duration)))
    s = res.summary
    tol = max(0.02 * ref["rms_ss"], 1e-3)
    assert abs(s["rms_ss"] - ref["rms_ss"]) <= tol, (s["rms_ss"], ref["rms_ss"])
    assert s["sim_s"] == pytest.approx(duration)
    assert s["rejected"] == 0 and s["watchdog_trips"] == 0 and s["lockstep_timeouts"] == 0
    # one tick per sample, four commands answering each position frame
    assert res.controller.core.ticks == round(duration / PERIOD) + 1
    assert res.robot.commands_rx == 4 * res.controller.core.ticks


def test_lockstep_is_deterministic(channel: str) -> None:
    cfg = RunConfig(
        noise=NoiseParams(kind="none", sigma=0.01, seed=7),
        duration=2.0,
        bus={"interface": "virtual", "channel": channel},
    )
    a = run_in_process(cfg)
    b = run_in_process(cfg)
    assert [s.x for s in a.robot.samples] == [s.x for s in b.robot.samples]
    assert [k.out.v for k in a.controller.ticks] == [k.out.v for k in b.controller.ticks]
