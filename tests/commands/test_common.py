"""The helpers the node commands share: the controller's bus is the one reopen path."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator
from typing import Any

import pytest

from hilbridge.cli import main
from hilbridge.commands import common
from hilbridge.config import Config
from hilbridge.transport import ReopeningBus


def test_node_io_reopen_gives_a_reopening_bus(channel: str) -> None:
    args = argparse.Namespace(log=None)
    kwargs = {"interface": "virtual", "channel": channel}
    with common.node_io(args, Config(), "controller", kwargs, "lockstep", reopen=True) as io:
        assert isinstance(io.bus, ReopeningBus)
    assert io.bus._is_shutdown and io.bus.inner is None
    with common.node_io(args, Config(), "robot", kwargs, "lockstep") as io:
        assert not isinstance(io.bus, ReopeningBus)


def test_the_controller_command_opens_a_reopening_bus(
    channel: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    seen: list[Any] = []
    real = common.node_io

    @contextlib.contextmanager
    def spy(*args: Any, **kwargs: Any) -> Iterator[Any]:
        with real(*args, **kwargs) as io:
            seen.append(io.bus)
            yield io

    monkeypatch.setattr("hilbridge.commands.common.node_io", spy)
    argv = ["controller", "-i", "virtual", "-c", channel, "--duration", "0.05", "--realtime"]
    assert main(argv) == 0
    assert len(seen) == 1 and isinstance(seen[0], ReopeningBus)


@pytest.mark.parametrize(
    ("flag", "configured", "interface", "mode"),
    [
        (None, "auto", "virtual", "lockstep"),  # the default: by the bus
        (None, "auto", "socketcan", "realtime"),
        (None, "realtime", "virtual", "realtime"),  # the configuration's choice
        (None, "lockstep", "socketcan", "lockstep"),
        ("realtime", "lockstep", "virtual", "realtime"),  # the flag wins
    ],
)
def test_timing_mode(flag: str | None, configured: str, interface: str, mode: str) -> None:
    from hilbridge.config import TimingParams

    config = Config(timing=TimingParams(mode=configured))  # type: ignore[arg-type]
    args = argparse.Namespace(mode=flag)
    assert common.timing_mode(args, config, {"interface": interface, "channel": "x"}) == mode
    assert Config().timing.mode == "auto"
