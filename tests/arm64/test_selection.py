"""The board tests run only when their own marker is selected (tests/arm64/conftest.py)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from typing import Any

import pytest

_spec = importlib.util.spec_from_file_location(
    "arm64_conftest", Path(__file__).with_name("conftest.py")
)
assert _spec is not None and _spec.loader is not None
arm64_conftest = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(arm64_conftest)


class _Item:
    """What the hook reads of a test item: its markers, and its keywords, which hold the
    names of its directory and module too (``arm64`` for every test here)."""

    def __init__(self, marker: str | None) -> None:
        self.markers = {marker} if marker else set()
        self.keywords = {"arm64", "test_board.py", *self.markers}
        self.added: list[Any] = []

    def get_closest_marker(self, name: str) -> object | None:
        return name if name in self.markers else None

    def add_marker(self, mark: Any) -> None:
        self.added.append(mark)


class _Config:
    def __init__(self, markexpr: str) -> None:
        self.markexpr = markexpr

    def getoption(self, name: str) -> str:
        assert name == "markexpr"
        return self.markexpr


@pytest.mark.parametrize(
    ("markexpr", "runs"),
    [
        ("", set()),
        ("arm64_smoke", {"arm64_smoke", None}),
        ("arm64", {"arm64", None}),
        ("(arm64 or arm64_smoke)", {"arm64", "arm64_smoke", None}),
        ("not vcan", set()),
    ],
)
def test_a_board_test_runs_only_when_its_marker_is_selected(markexpr: str, runs: set) -> None:
    items = {m: _Item(m) for m in ("arm64", "arm64_smoke", None)}
    arm64_conftest.pytest_collection_modifyitems(_Config(markexpr), list(items.values()))  # type: ignore[arg-type]
    ran = {m for m, item in items.items() if not item.added}
    assert ran == runs | {None}
