"""``hilbridge bench``: JSON output; a start-up child that cannot run is a one-line error."""

from __future__ import annotations

import json

import pytest

from hilbridge.cli import main
from hilbridge.cli import main as cli


def test_bench_without_a_required_package_is_a_one_line_error(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["bench", "--samples", "5", "--warmup", "0", "--startup-runs", "1"]
    assert cli([*argv, "--without", "numpy"]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("hilbridge bench: error: ModuleNotFoundError: ")
    assert len(captured.err.strip().splitlines()) == 1


def test_bench_command_json(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["bench", "--json", "--samples", "200", "--warmup", "20", "--startup-runs", "0"]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    for key in ("tick_p50_us", "tick_p99_us", "floor_p50_us", "floor_p99_us", "ratio_p50"):
        assert key in result
    assert "startup_s" not in result and set(result["checks"]) >= {"ratio_p50", "tracking"}
    assert main(["bench", "--samples", "0"]) == 2
