"""``hilbridge faults``: the proxy; bad option values and bad fault scripts are one-line errors."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import can
import pytest

from hilbridge.cli import main as cli
from hilbridge.core.params import ParameterError
from hilbridge.faults import (
    load_script,
)


@pytest.mark.parametrize("value", ["nan", "0", "-1", "inf", "soon"])
def test_faults_refuses_a_duration_that_is_not_positive(
    capsys: pytest.CaptureFixture[str], value: str
) -> None:
    argv = ["faults", "--a-interface", "virtual", "--a-channel", "r3-a"]
    argv += ["--b-interface", "virtual", "--b-channel", "r3-b", "--duration", value]
    with pytest.raises(SystemExit) as exc:
        cli(argv)
    assert exc.value.code == 2
    assert "--duration: " in capsys.readouterr().err


def test_a_script_that_is_not_utf8_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "faults.toml"
    path.write_bytes(b"seed = 1\n\xff\xfe\n")
    with pytest.raises(ParameterError, match=r"^faults\.script: cannot read .*faults\.toml"):
        load_script(path)


@pytest.mark.parametrize(("key", "value"), [("stop", '"later"'), ("p", '"half"'), ("rate", "true")])
def test_a_script_value_that_is_not_a_number_names_the_field(
    tmp_path: Path, key: str, value: str
) -> None:
    path = tmp_path / "faults.toml"
    path.write_text(f'[[fault]]\nkind = "drop"\n{key} = {value}\n')
    with pytest.raises(ParameterError, match=rf"^fault\[0\]\.{key}: expected a number"):
        load_script(path)


_channels = itertools.count()


def test_cli_proxy(capsys: pytest.CaptureFixture[str]) -> None:
    """`hilbridge faults` forwards both ways with the flag faults, then prints counters."""
    import threading

    from hilbridge.cli import main

    ca, cb = f"faults-cli-a-{next(_channels)}", f"faults-cli-b-{next(_channels)}"
    node_a = can.Bus(interface="virtual", channel=ca)
    node_b = can.Bus(interface="virtual", channel=cb)
    rc: list[int] = []
    argv = [
        "faults",
        "--a-interface",
        "virtual",
        "--a-channel",
        ca,
        "--b-interface",
        "virtual",
        "--b-channel",
        cb,
        "--drop",
        "0x200:1",
        "--path",
        "a2b",
        "--duration",
        "1.0",
        "--json",
    ]
    thread = threading.Thread(target=lambda: rc.append(main(argv)))
    thread.start()
    try:
        import time

        time.sleep(0.3)  # the proxy opens its buses
        for i in range(3):
            node_a.send(can.Message(arbitration_id=0x100, data=bytes([i]), is_extended_id=False))
            node_a.send(can.Message(arbitration_id=0x200, data=bytes([i]), is_extended_id=False))
            node_b.send(can.Message(arbitration_id=0x200, data=bytes([i]), is_extended_id=False))
        got_b = [node_b.recv(1.0) for _ in range(3)]
        got_a = [node_a.recv(1.0) for _ in range(3)]
    finally:
        thread.join(5)
        node_a.shutdown()
        node_b.shutdown()
    assert rc == [0]
    assert [m.arbitration_id for m in got_b if m] == [0x100] * 3
    assert [m.arbitration_id for m in got_a if m] == [0x200] * 3  # b->a is not faulted
    out = json.loads(capsys.readouterr().out)
    assert out["forwarded"] == {"a->b": 3, "b->a": 3}
    assert out["injected"]["a->b"] == {"drop": 3}
