"""The mutation-testing configuration (pyproject.toml) stays true to the tree it describes.

A module renamed or split, a test file moved, or an equivalent-mutant entry whose line was
edited would otherwise silently shrink what ``tools/mutation.py`` checks.
"""

from __future__ import annotations

import fnmatch
import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CONFIG = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]
MUTMUT = CONFIG["mutmut"]
TESTS = CONFIG["hilbridge"]["mutation"]["tests"]


def _mutated_files() -> list[Path]:
    src = sorted((ROOT / "src").rglob("*.py"))
    return [
        p
        for p in src
        if any(fnmatch.fnmatch(str(p.relative_to(ROOT)), pat) for pat in MUTMUT["only_mutate"])
    ]


def _module(path: Path) -> str:
    rel = path.relative_to(ROOT / "src").with_suffix("")
    return ".".join(rel.parts).removesuffix(".__init__")


def test_the_issue_16_modules_are_mutated() -> None:
    modules = {_module(p) for p in _mutated_files()}
    for needed in (
        "hilbridge.core.safety",
        "hilbridge.core.controllers",
        "hilbridge.core.observer",
        "hilbridge.core.drive",
        "hilbridge.nodes.controller",
        "hilbridge.rerun",
        "hilbridge.drives.base",
    ):
        assert needed in modules
    assert any(m == "hilbridge.codec" or m.startswith("hilbridge.codec.") for m in modules)


def test_every_mutated_module_has_its_tests_and_they_exist() -> None:
    for path in _mutated_files():
        module = _module(path)
        keys = [k for k in TESTS if module == k or module.startswith(k + ".")]
        assert keys, f"{module}: no entry in [tool.hilbridge.mutation.tests]"
    for module, paths in TESTS.items():
        assert paths, module
        for p in paths:
            assert (ROOT / p).exists(), f"{module}: {p} does not exist"


def test_selected_tests_cover_the_per_module_tests() -> None:
    """mutmut learns coverage from its selection: a per-module test outside it never runs."""
    selection = [a for a in MUTMUT["pytest_add_cli_args_test_selection"] if a.startswith("tests")]
    for module, paths in TESTS.items():
        for p in paths:
            assert any(p.startswith(s) for s in selection), f"{module}: {p} not selected"


def test_each_equivalent_mutant_entry_matches_exactly_one_line() -> None:
    """``do_not_mutate_patterns`` (the equivalent mutants): each names one line of code.

    A pattern that matches nothing is stale (the line changed: look at its mutants again); one
    that matches several lines would exclude mutants nobody looked at.
    """
    lines = [
        (p.relative_to(ROOT), n, line)
        for p in _mutated_files()
        for n, line in enumerate(p.read_text().splitlines(), 1)
    ]
    for pattern in MUTMUT.get("do_not_mutate_patterns", []):
        hits = [(str(f), n) for f, n, line in lines if re.search(pattern, line)]
        assert len(hits) == 1, (pattern, hits)
