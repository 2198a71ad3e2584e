"""``hilbridge config``: --default, --check, --show."""

from __future__ import annotations

from pathlib import Path

import pytest

from hilbridge.cli import main
from hilbridge.config import (
    default_toml,
)


def _write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_config_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "--default"]) == 0
    text = capsys.readouterr().out
    assert text == default_toml()
    good = _write(tmp_path, text, "good.toml")
    assert main(["config", "--check", str(good)]) == 0
    assert "OK" in capsys.readouterr().out
    bad = _write(tmp_path, "[controller.observer]\nl_oo = 1\n", "bad.toml")
    assert main(["config", "--check", str(bad)]) == 1
    assert "controller.observer.l_oo: unknown key; did you mean l_o?" in capsys.readouterr().err
    assert main(["config", "--show", str(good), "--set", "bus.channel=can0"]) == 0
    assert 'channel = "can0"' in capsys.readouterr().out


def test_default_applies_set(capsys: pytest.CaptureFixture[str]) -> None:
    """Issue 13: config --default --set bus.channel=can0 ignored the override."""
    assert main(["config", "--default", "--set", "bus.channel=can0"]) == 0
    out = capsys.readouterr().out
    assert 'channel = "can0"' in out and out != default_toml()
    assert main(["config", "--default", "--set", "bus.no_such=1"]) == 2
    assert "bus.no_such" in capsys.readouterr().err
