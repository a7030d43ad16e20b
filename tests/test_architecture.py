"""The layout keeps its promises (ARCHITECTURE.md): one MAVLink edge, arrows one way, small modules.

Read from the source with ``ast``, every import counted, those inside functions too (a lazy import is
still a dependency).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("apf_mav", "sitl_plant")
EDGE = "apf_mav.mavlink.dialect"  # the one module that imports pymavlink
MAX_LINES = 500


def modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = modules()


def imports(name: str, path: Path) -> set[str]:
    """Every module ``name`` imports (absolute dotted names; relative imports resolved)."""
    is_pkg = path.name == "__init__.py"
    here = name if is_pkg else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = here.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            out.add(base)
            out.update(f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES)
    return out


def test_only_the_mavlink_edge_imports_pymavlink() -> None:
    users = sorted(n for n, p in MODULES.items() if any(i.split(".")[0] == "pymavlink" for i in imports(n, p)))
    assert users == [EDGE]


def test_the_core_imports_neither_mavlink_nor_drivers_nor_files() -> None:
    outside = ("apf_mav.mavlink", "apf_mav.drivers", "apf_mav.formats", "sitl_plant")
    for name, path in MODULES.items():
        if name.startswith("apf_mav.core"):
            bad = {i for i in imports(name, path) if i.startswith(outside)}
            assert not bad, f"{name} imports {sorted(bad)}"


def test_the_plant_depends_on_the_airframe_model_and_the_edge_only() -> None:
    allowed = ("apf_mav.core", "apf_mav.errors", "apf_mav.mavlink", "sitl_plant")
    for name, path in MODULES.items():
        if name.startswith("sitl_plant"):
            ours = {i for i in imports(name, path) if i.startswith(("apf_mav", "sitl_plant"))}
            extra = {i for i in ours if not i.startswith(allowed)}
            if name == "sitl_plant.cli":
                extra -= {"apf_mav.formats.airframes"}  # the command line reads airframe files
            assert not extra, f"{name} imports {sorted(extra)}"


def test_no_import_cycles() -> None:
    graph = {n: {i for i in imports(n, p) if i in MODULES and i != n} for n, p in MODULES.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph[n]):
            if state.get(m) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(m):] + [m]))
            if m not in state:
                visit(m)
        stack.pop()
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n)


def test_no_module_is_over_500_lines() -> None:
    long = {n: len(p.read_text(encoding="utf-8").splitlines()) for n, p in MODULES.items()}
    assert {n: k for n, k in long.items() if k > MAX_LINES} == {}
