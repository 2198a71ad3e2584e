"""The module boundaries of src/hilbridge, from its import statements (ast, nothing imported)."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[2] / "src" / "hilbridge"


def module_name(path: Path) -> str:
    parts = path.relative_to(SRC.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> set[str]:
    """Every module an ``import``/``from ... import`` of ``path`` names (absolute names)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join([*anchor, base]) if base else ".".join(anchor)
            found.add(base)
    return found


MODULES = {module_name(p): imports(p) for p in sorted(SRC.rglob("*.py"))}


def test_only_the_codec_package_imports_cantools() -> None:
    users = sorted(
        m for m, deps in MODULES.items() if any(d.split(".")[0] == "cantools" for d in deps)
    )
    assert users and all(m.startswith("hilbridge.codec.") for m in users), users


def test_only_the_transport_creates_buses() -> None:
    """``can.Bus(`` (python-can's factory) is called in transport.py only."""
    callers = []
    for path in SRC.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Attribute)
                and node.func.attr == "Bus"
                and isinstance(node.func.value, ast.Name)
                and node.func.value.id == "can"
            ):
                callers.append(module_name(path))
    assert callers and set(callers) == {"hilbridge.transport"}, callers
