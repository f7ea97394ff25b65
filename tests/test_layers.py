"""The packages import one way. Floors, bottom up, each importing only its own floor and those below:

    planner.util -> planner.maps -> planner.model -> planner.methods -> planner.planners
    -> planner's top modules (api, protocol, bounds, planfile, export)
    -> sim.execution -> sim.recording -> sim.validation -> sim (api) -> sim.app -> costaware

Only sim.recording imports rerun, and no module imports another that imports it back (no import circle,
within a floor either). Checked on the source (every import statement, at any depth), so a lazy import
inside a function counts too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FIRST_PARTY = ("planner", "sim", "costaware")

# floor of each package (the longest matching prefix wins); planner's top modules are the planner floor
FLOORS = {
    "planner.util": 0,
    "planner.maps": 1,
    "planner.model": 2,
    "planner.methods": 3,
    "planner.planners": 4,
    "planner": 5,
    "sim.execution": 6,
    "sim.recording": 7,
    "sim.validation": 8,  # Monte Carlo validation, falsification: over execution and recording
    "sim": 9,  # sim.api and sim/__init__: the façade over execution, recording and validation
    "sim.app": 10,
    "costaware": 11,
}


def _modules() -> dict[str, Path]:
    out = {}
    for top in FIRST_PARTY:
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> list[str]:
    """The modules ``name`` imports (absolute and relative, resolved; ``from pkg import mod`` as pkg.mod)."""
    is_package = path.name == "__init__.py"
    names = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                pkg = name.split(".") if is_package else name.split(".")[:-1]
                pkg = pkg[: len(pkg) - (node.level - 1)]
                base = ".".join(pkg + ([base] if base else []))
            names += [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
    return names


def _first_party(name: str) -> str | None:
    """The first-party module ``name`` refers to (a module, or the package holding a name), else None."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


GRAPH = {
    m: sorted({t for t in map(_first_party, _imports(m, p)) if t is not None and t != m}) for m, p in MODULES.items()
}


def _floor(module: str) -> int:
    key = max((k for k in FLOORS if module == k or module.startswith(k + ".")), key=len)
    return FLOORS[key]


def test_every_module_has_a_floor():
    assert all(any(m == k or m.startswith(k + ".") for k in FLOORS) for m in MODULES)


def test_no_import_runs_up_a_floor():
    bad = [
        f"{m} (floor {_floor(m)}) imports {t} (floor {_floor(t)})"
        for m in GRAPH
        for t in GRAPH[m]
        if _floor(t) > _floor(m)
    ]
    assert not bad, "; ".join(bad)


def test_no_import_circles():
    """Tarjan's strongly connected components of the import graph: every one a single module."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in GRAPH:
        if v not in index:
            visit(v)
    assert not circles, circles


@pytest.mark.parametrize("package", ["planner", "sim/execution"])
def test_lower_packages_never_import_rerun(package):
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, package
    bad = [str(f.relative_to(ROOT)) for f in files for n in _imports("", f) if n == "rerun" or n.startswith("rerun.")]
    assert not bad, bad


def test_only_recording_imports_rerun():
    users = {
        f.relative_to(ROOT).parts[:2]
        for top in ("planner", "sim")
        for f in (ROOT / top).rglob("*.py")
        if any(n == "rerun" or n.startswith("rerun.") for n in _imports("", f))
    }
    assert users <= {("sim", "recording")}, users
