"""The layering of warpdem, checked on its source: every import between two parts of the package
(module-level or inside a function) goes the way the data flows, and no two parts import each
other, even through others.

The parts and what each may import (docs/architecture.md "Layers"): the foundations (errors, values,
materials, clumps, walls, packing, effects, the paper's stalk constants, fidelity) -> the scene ->
the USD layer and the engine -> frames (io) -> measure -> procedures -> the run store ->
statistics, calibration, reports, studies -> the command line. ``measure`` never imports the
engine: it reads frames.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

import warpdem

ROOT = Path(warpdem.__file__).parent

ALLOWED = {
    "errors": set(),
    "values": {"errors"},
    "io": {"errors", "warpdem"},
    "materials": {"errors", "values"},
    "clumps": {"errors", "values"},
    "walls": {"errors", "values"},
    "packing": {"errors", "clumps"},
    "effects": {"errors", "values", "warpdem"},
    "stalk_constants": set(),
    "fidelity": {"errors", "values", "materials", "stalk_constants"},
    "scene": {"errors", "values", "clumps", "walls", "effects", "materials", "warpdem"},
    "engine": {"errors", "values", "materials", "clumps", "scene"},
    "usd": {
        "errors", "values", "clumps", "io", "packing", "scene", "materials", "fidelity", "stalk_constants",
    },
    "measure": {"errors", "io"},
    "verify": {"errors", "materials", "clumps", "scene", "engine"},
    "procedures": {
        "errors", "values", "clumps", "engine", "io", "materials", "measure", "packing", "scene", "usd",
        "fidelity", "effects", "warpdem", "stalk_constants",
    },
    "bench": {"clumps", "engine", "packing", "procedures", "scene", "fidelity"},
    "run": {"errors", "procedures", "io", "warpdem"},
    "doe": {"errors", "io"},
    "report": {"doe", "io", "errors"},
    "calib": {"effects", "errors", "io", "procedures", "run", "warpdem", "fidelity", "values"},
    "study": {"calib", "errors", "io", "report", "run", "doe", "fidelity"},
    "commands": {
        "bench", "calib", "doe", "effects", "engine", "errors", "measure", "procedures", "run", "study",
        "usd", "verify", "warpdem", "io", "report", "fidelity", "scene",
    },
    "cli": {"commands", "errors", "warpdem"},
    "warpdem": set(),
}  # fmt: skip
"""Part -> the parts it may import ("warpdem": the package's __init__, its version)."""


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "warpdem"


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        if "__pycache__" in path.parts:
            continue
        rel = path.relative_to(ROOT.parent).with_suffix("")
        out[".".join(rel.parts).removesuffix(".__init__")] = path
    return out


@functools.cache
def _trees() -> dict[str, ast.Module]:
    """Each module's syntax tree, parsed once for all the scans here."""
    return {name: ast.parse(path.read_text(), str(path)) for name, path in _modules().items()}


@functools.cache
def import_edges() -> dict[tuple[str, str], list[str]]:
    """(importing part, imported part) -> the 'module -> module' imports behind it, for every
    import statement of the package's source (``from warpdem import x`` imports ``warpdem.x``)."""
    modules = _modules()
    edges: dict[tuple[str, str], list[str]] = {}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(_trees()[name]):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join(up + ([node.module] if node.module else []))
                subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in modules]
                targets = subs or [base]
            else:
                continue
            for t in targets:
                if t == "warpdem" or t.startswith("warpdem."):
                    if t not in modules:
                        t = t.rpartition(".")[0]
                    a, b = _part(name), _part(t)
                    if a != b:
                        edges.setdefault((a, b), []).append(f"{name} -> {t}")
    return edges


def test_every_part_is_placed():
    """A new top-level module or package gets its row in ALLOWED (and in the architecture doc)."""
    parts = {_part(m) for m in _modules()}
    assert parts <= set(ALLOWED), f"not placed in a layer: {sorted(parts - set(ALLOWED))}"


def test_the_allowed_imports_have_no_cycle():
    """The layering itself is one-way (a topological order exists)."""
    order, left = [], dict(ALLOWED)
    while left:
        ready = [p for p, deps in left.items() if deps <= set(order)]
        assert ready, f"a cycle among {sorted(left)}"
        order += ready
        for p in ready:
            del left[p]


@pytest.mark.parametrize("part", sorted(ALLOWED))
def test_each_part_imports_only_what_its_layer_allows(part):
    bad = [
        f"{b}: {', '.join(sorted(set(why))[:4])}"
        for (a, b), why in sorted(import_edges().items())
        if a == part and b not in ALLOWED[part]
    ]
    assert not bad, f"{part} imports against the layering:\n" + "\n".join(bad)


def test_the_edges_are_found():
    """The scan sees module-level and function-level imports, absolute and relative (a scan that
    found nothing would pass the layering test vacuously)."""
    edges = import_edges()
    assert ("engine", "scene") in edges and ("cli", "commands") in edges
    assert any("warpdem.scene -> warpdem.effects" in w for w in edges[("scene", "effects")])  # in a function


def _uses(pattern) -> list[str]:
    """Modules whose source matches ``pattern`` outside comments and strings (an AST walk)."""
    found = []
    for name, tree in sorted(_trees().items()):
        for node in ast.walk(tree):
            if pattern(node):
                found.append(f"{name}:{node.lineno}")
    return found


def test_only_the_usd_layer_imports_pxr():
    def pxr(node):
        if isinstance(node, ast.Import):
            return any(a.name.split(".")[0] == "pxr" for a in node.names)
        return isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "pxr"

    assert [m for m in _uses(pxr) if not m.startswith("warpdem.usd")] == []
    assert any(m.startswith("warpdem.usd") for m in _uses(pxr))  # the scan sees the usd layer's


def test_only_the_engine_launches_kernels():
    """wp.launch, wp.capture_launch and a recorded launch's .launch() are the engine's alone."""

    def launch(node):
        if not isinstance(node, ast.Call) or not isinstance(node.func, ast.Attribute):
            return False
        f = node.func
        own = isinstance(f.value, ast.Name) and f.value.id == "wp"
        return (own and f.attr in ("launch", "launch_tiled", "capture_launch")) or f.attr == "launch"

    outside = [m for m in _uses(launch) if not m.startswith("warpdem.engine")]
    assert outside == [] and any(m.startswith("warpdem.engine") for m in _uses(launch))


def test_no_module_is_over_600_lines():
    """Small rooms: a module past 600 lines is split by what it holds (docs/architecture.md)."""
    long = {n: len(p.read_text().splitlines()) for n, p in _modules().items()}
    assert {n: k for n, k in long.items() if k > 600} == {}
