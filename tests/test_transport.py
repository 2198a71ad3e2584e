"""Bus options and opening: python-can conventions, defaults, errors that name the bus."""

from __future__ import annotations

import argparse
import logging

import pytest

from hilbridge import transport


@pytest.fixture
def no_can_config(monkeypatch: pytest.MonkeyPatch, tmp_path: object) -> None:
    """No CAN_* variables and no python-can config file in HOME."""
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(transport.can.util, "CONFIG_FILES", [])
    monkeypatch.setattr(transport.can, "rc", {})


def _args(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    transport.add_bus_arguments(p)
    return p.parse_args(list(argv))


def test_default_is_vcan_or_virtual(no_can_config: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(transport, "socketcan_available", lambda channel="vcan0": False)
    assert transport.bus_kwargs_from_args(_args()) == {
        "interface": "virtual",
        "channel": transport.VIRTUAL_CHANNEL,
    }
    monkeypatch.setattr(transport, "socketcan_available", lambda channel="vcan0": True)
    assert transport.bus_kwargs_from_args(_args()) == {"interface": "socketcan", "channel": "vcan0"}


def test_explicit_options_win(no_can_config: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    kw = transport.bus_kwargs_from_args(_args("-i", "virtual", "-c", "x", "-b", "250000"))
    assert kw == {"interface": "virtual", "channel": "x", "bitrate": 250000}


def test_python_can_env_is_honoured(no_can_config: None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    kw = transport.bus_kwargs_from_args(_args())
    assert "interface" not in kw  # left to python-can, which reads the same variables
    bus = transport.open_bus(**kw)
    try:
        assert bus.channel_info.endswith("from-env")
    finally:
        bus.shutdown()
    assert transport.is_in_process(kw)


def test_channel_alone_keeps_default_interface(
    no_can_config: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(transport, "socketcan_available", lambda channel="vcan0": False)
    assert transport.bus_kwargs_from_args(_args("-c", "mine")) == {
        "interface": "virtual",
        "channel": "mine",
    }


def test_open_bus_error_names_the_bus() -> None:
    with pytest.raises(transport.can.CanError):
        transport.open_bus(interface="socketcan", channel="no-such-can-if")


def test_unknown_interface_error_names_the_bus() -> None:
    with pytest.raises(transport.can.CanInitializationError, match="cannot open CAN bus no-such"):
        transport.open_bus(interface="no-such-interface", channel="x")


def test_unknown_configured_interface_is_reported(
    no_can_config: None, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setattr(transport, "socketcan_available", lambda channel="vcan0": False)
    monkeypatch.setenv("CAN_INTERFACE", "socketcn")  # a typo
    with caplog.at_level(logging.WARNING, logger="hilbridge.transport"):
        assert transport.resolve_bus_kwargs({})["interface"] == "virtual"
    assert any("socketcn" in r.getMessage() for r in caplog.records)


def test_no_configured_interface_is_not_a_warning(
    no_can_config: None, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Nothing configured anywhere is the normal case: the default, silently."""
    monkeypatch.setattr(transport, "socketcan_available", lambda channel="vcan0": False)
    with caplog.at_level(logging.WARNING, logger="hilbridge.transport"):
        assert transport.resolve_bus_kwargs({})["interface"] == "virtual"
    assert not caplog.records
