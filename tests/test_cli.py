"""The one error policy of every subcommand: one line, documented exit codes, --debug."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hilbridge.cli import COMMANDS, build_parser, main


def test_bad_input_is_one_line_with_the_command_name(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "missing.log"
    assert main(["rerun", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"hilbridge rerun: error: {missing}: ") and err.count("\n") == 1


@pytest.mark.parametrize("where", ["before", "after"])
def test_debug_adds_the_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], where: str
) -> None:
    argv = ["rerun", str(tmp_path / "missing.log")]
    argv = ["--debug", *argv] if where == "before" else [*argv, "--debug"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):") and "LogError" in err
    assert err.splitlines()[-1].startswith("hilbridge rerun: error: ")


def test_a_failed_check_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nrate_hz = -1\n")
    assert main(["config", "--check", str(bad)]) == 1
    assert capsys.readouterr().err.startswith(f"hilbridge config: error: {bad}: ")
    assert main(["config", "--show", str(bad)]) == 2  # not a check: bad input


def test_a_programming_error_is_not_swallowed(monkeypatch: pytest.MonkeyPatch) -> None:
    """A bug in the numerics (not a HilbridgeError) keeps its exception and traceback."""

    def broken(*args: object, **kwargs: object) -> None:
        raise FloatingPointError("a numerics bug")

    monkeypatch.setattr("hilbridge.core.simulate.simulate", broken)
    with pytest.raises(FloatingPointError, match="a numerics bug"):
        main(["sim", "--duration", "1"])


@pytest.mark.slow
def test_a_programming_error_in_a_process_prints_its_traceback(tmp_path: Path) -> None:
    code = (
        "import sys, hilbridge.core.simulate as s\n"
        "def broken(*a, **k): raise FloatingPointError('a numerics bug')\n"
        "s.simulate = broken\n"
        "from hilbridge.cli import main\n"
        "raise SystemExit(main(['sim', '--duration', '1']))\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1
    assert "Traceback" in res.stderr and "FloatingPointError: a numerics bug" in res.stderr


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_takes_debug(name: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([name, "--help"])
    assert exc.value.code == 0 and "--debug" in capsys.readouterr().out
