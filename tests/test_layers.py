"""The packages import one way: sim.app -> sim.recording -> sim.execution -> planner, nothing back; only
sim.recording imports rerun. Checked on the source (every import statement, at any depth), so a lazy import
inside a function counts too."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# package -> the first-party packages it must never import
FORBIDDEN = {
    "planner": ("sim", "costaware"),
    "sim/execution": ("sim.recording", "sim.app", "sim.api", "costaware", "rerun"),
    "sim/recording": ("sim.app", "sim.api", "costaware"),
    "sim/app": ("costaware",),
}


def _imports(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names


def _under(name: str, package: str) -> bool:
    return name == package or name.startswith(package + ".")


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_imports_go_one_way(package):
    files = sorted((ROOT / package).rglob("*.py"))
    assert files, package
    bad = [f"{f.relative_to(ROOT)} imports {name}" for f in files for name in _imports(f)
           if any(_under(name, p) for p in FORBIDDEN[package])]
    assert not bad, "; ".join(bad)


def test_only_recording_imports_rerun():
    users = {f.relative_to(ROOT).parts[:2] for top in ("planner", "sim") for f in (ROOT / top).rglob("*.py")
             if any(_under(n, "rerun") for n in _imports(f))}
    assert users <= {("sim", "recording")}, users
