"""The error family: every error bad input causes is a HilbridgeError with an exit code."""

from __future__ import annotations

import can
import pytest

from hilbridge.codec import Codec, CodecError
from hilbridge.config import ConfigError
from hilbridge.core.params import ObserverParams, ParameterError
from hilbridge.errors import (
    EXIT_BAD_INPUT,
    EXIT_CHECK_FAILED,
    CheckFailedError,
    CommandError,
    HilbridgeError,
)
from hilbridge.idplan import IdPlanError
from hilbridge.logs import LogError, read_log
from hilbridge.rerun import DbcMismatchError, RerunError
from hilbridge.transport import BusError, open_bus


@pytest.mark.parametrize(
    ("cls", "also"),
    [
        (ParameterError, ValueError),
        (ConfigError, ValueError),
        (LogError, ValueError),
        (RerunError, ValueError),
        (DbcMismatchError, RerunError),
        (CodecError, HilbridgeError),
        (BusError, can.CanInitializationError),
        (CommandError, HilbridgeError),
        (IdPlanError, ValueError),
    ],
)
def test_every_input_error_is_a_hilbridge_error(cls: type, also: type) -> None:
    assert issubclass(cls, HilbridgeError) and issubclass(cls, also)


def test_exit_codes() -> None:
    assert HilbridgeError.exit_code == EXIT_BAD_INPUT == 2
    assert CommandError("x").exit_code == 2 and ParameterError("a", "b").exit_code == 2
    assert CheckFailedError("x").exit_code == EXIT_CHECK_FAILED == 1


def test_raised_where_bad_input_meets_the_code(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(HilbridgeError, match=r"^observer\.l_o: "):
        ObserverParams(l_o=0.1)
    with pytest.raises(HilbridgeError):
        Codec(tmp_path / "missing.dbc")
    with pytest.raises(HilbridgeError, match="missing.log"):
        read_log(tmp_path / "missing.log")
    with pytest.raises(BusError, match="no-such-interface"):
        open_bus(interface="no-such-interface", channel="x")
