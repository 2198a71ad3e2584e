"""The mutation-testing configuration (pyproject.toml) stays true to the tree it describes.

A module renamed or split, a test file moved, or an equivalent-mutant entry whose line was
edited would otherwise silently shrink what ``tools/mutation.py`` checks.
"""

from __future__ import annotations

import ast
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


def _functions(path: Path) -> set[str]:
    """mutmut's names of the functions of a file: ``x_f``, methods ``xǁClassǁmethod``."""
    names = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            names.add(f"x_{node.name}")
        elif isinstance(node, ast.ClassDef):
            for item in node.body:
                if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef):
                    names.add(f"x\u01c1{node.name}\u01c1{item.name}")
    return names


def test_each_equivalent_mutant_entry_names_a_mutated_function_and_says_why() -> None:
    """``[tool.hilbridge.mutation.equivalent]``: each entry is a mutant of a function that
    exists in a mutated file, with its mutated line and a reason.

    (Whether mutmut's mutant of that number still holds that line needs the mutants;
    ``tools/mutation.py`` checks it on every run and reports a stale entry.)
    """
    functions = {_module(p): _functions(p) for p in _mutated_files()}
    entries = CONFIG["hilbridge"]["mutation"].get("equivalent", {})
    assert entries
    for name, entry in entries.items():
        match = re.fullmatch(r"(.+?)\.(x(?:_|\u01c1).+)__mutmut_\d+", name)
        assert match, name
        module, function = match.groups()
        assert function in functions.get(module, set()), f"{name}: no such mutated function"
        assert set(entry) == {"line", "why"} and entry["line"].strip() and entry["why"].strip()
