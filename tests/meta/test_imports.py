"""The module boundaries of src/hilbridge, from its import statements (ast, nothing imported)."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src" / "hilbridge"
DESIGN = ROOT / "docs" / "design.md"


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
            # "from hilbridge import transport" imports the module hilbridge.transport
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


MODULES = {module_name(p): imports(p) for p in sorted(SRC.rglob("*.py"))}


def own_module(name: str) -> str | None:
    """The module of src/hilbridge that an imported name refers to, or None (not ours)."""
    while name:
        if name in MODULES:
            return name
        name = name.rpartition(".")[0]
    return None


def graph() -> dict[str, set[str]]:
    """Module -> the modules of src/hilbridge it imports (itself left out)."""
    out: dict[str, set[str]] = {}
    for name, deps in MODULES.items():
        found = {own_module(d) for d in deps if d == "hilbridge" or d.startswith("hilbridge.")}
        out[name] = {d for d in found if d is not None and d != name}
    return out


def layers() -> dict[str, int]:
    """Module prefix -> layer, from the table in docs/design.md ("## Layers")."""
    text = DESIGN.read_text(encoding="utf-8")
    section = text.split("## Layers", 1)[1].split("\n## ", 1)[0]
    table: dict[str, int] = {}
    for row in re.finditer(r"^\| (\d+) \| (.+?) \|", section, re.M):
        for prefix in re.findall(r"`([\w.]+)`", row.group(2)):
            table[prefix] = int(row.group(1))
    return table


def layer_of(module: str, table: dict[str, int]) -> int | None:
    """The layer of the longest prefix of ``module`` the table lists."""
    name = module
    while name:
        if name in table:
            return table[name]
        name = name.rpartition(".")[0]
    return None


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles (each as a path from a module back to itself), by depth-first search."""
    found: list[list[str]] = []
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                found.append([*path[path.index(nxt) :], nxt])
            elif nxt not in state:
                visit(nxt)
        path.pop()
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node)
    return found


def test_the_cycle_finder_finds_a_cycle() -> None:
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
    assert cycles({"a": {"b"}, "b": set(), "c": {"a", "b"}}) == []


def test_no_import_cycle() -> None:
    assert cycles(graph()) == []


def test_every_module_has_a_layer() -> None:
    table = layers()
    assert len(set(table.values())) >= 5, table
    assert [m for m in MODULES if layer_of(m, table) is None] == []


def test_imports_point_down_the_layers() -> None:
    """No module imports one of a higher layer (design.md's table)."""
    table = layers()
    upward = [
        f"{m} (layer {layer_of(m, table)}) imports {d} (layer {layer_of(d, table)})"
        for m, deps in sorted(graph().items())
        for d in sorted(deps)
        if layer_of(d, table) is not None
        and layer_of(m, table) is not None
        and layer_of(d, table) > layer_of(m, table)  # type: ignore[operator]
    ]
    assert upward == []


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
