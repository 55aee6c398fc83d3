"""The project's imports run one way: down the layers, never up, never in a circle.

Every ``import`` and ``from ... import`` of every module (at the top, inside
functions, under ``TYPE_CHECKING``) is read with :mod:`ast`.  The layers,
lowest first:

* ``dbc`` -- the contract; imports nothing of the project above it;
* ``ecu`` and ``emulator`` -- the pure models and control laws; import
  ``dbc`` only (never each other, ``harness``, ``asyncio`` or ``can``);
* ``harness``, whose sub-packages are layered in :data:`HARNESS_ORDER`: a
  module may import its own sub-package and any lower rank, nothing of its
  own rank in another sub-package, nothing above.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("dbc", "ecu", "emulator", "harness")

# rank of each harness sub-package (same rank: siblings that must not import each other)
HARNESS_ORDER: dict[str, int] = {
    "harness.errors": 0,
    "harness.native": 0,
    "harness.buses": 1,
    "harness.runtime": 2,
    "harness.analysis": 3,
    "harness.nodes": 4,
    "harness.sim": 5,
    "harness.realtime": 5,
    "harness.experiments": 6,
    "harness.perf": 6,
    "harness.cli": 7,
}
# what a pure package may import of the project, and what it must not import at all
PURE_ALLOWED = {"dbc": {"dbc"}, "ecu": {"dbc", "ecu"}, "emulator": {"dbc", "emulator"}}
PURE_FORBIDDEN = {"asyncio", "can"}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(module: str, path: Path) -> Iterator[tuple[int, str]]:
    """(line, imported module) for every import in ``path``; relative imports resolved."""
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            yield node.lineno, base
            for alias in node.names:  # `from harness.buses import udpwire` imports a module
                if f"{base}.{alias.name}" in MODULES:
                    yield node.lineno, f"{base}.{alias.name}"


def _project(name: str) -> str | None:
    """The project module ``name`` refers to (its longest known prefix), or None."""
    parts = name.split(".")
    for n in range(len(parts), 0, -1):
        candidate = ".".join(parts[:n])
        if candidate in MODULES:
            return candidate
    return None


def _harness_layer(module: str) -> str:
    for layer in sorted(HARNESS_ORDER, key=len, reverse=True):
        if module == layer or module.startswith(layer + "."):
            return layer
    raise AssertionError(f"{module}: not in any harness layer; add its sub-package to HARNESS_ORDER")


def layer_violations() -> list[str]:
    """Every import against the layer order, as ``file:line: a -> b (why)``."""
    bad = []
    for module, path in MODULES.items():
        top = module.split(".")[0]
        for line, imported in _imports(module, path):
            where = f"{path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}:{line}: {module} -> {imported}"
            if top in PURE_ALLOWED and imported.split(".")[0] in PURE_FORBIDDEN:
                bad.append(f"{where} (the pure packages use no bus and no event loop)")
            target = _project(imported)
            if target is None:
                continue
            target_top = target.split(".")[0]
            if top in PURE_ALLOWED:
                if target_top not in PURE_ALLOWED[top]:
                    bad.append(f"{where} ({top} may import only {sorted(PURE_ALLOWED[top])} of the project)")
                continue
            if target_top != "harness" or module == "harness" or target == "harness":
                continue  # harness imports the pure packages freely
            mine, theirs = _harness_layer(module), _harness_layer(target)
            if mine == theirs:
                continue
            if HARNESS_ORDER[theirs] >= HARNESS_ORDER[mine]:
                bad.append(f"{where} ({theirs} is not below {mine})")
    return bad


def import_cycles() -> list[list[str]]:
    """Cycles in the graph of project modules importing project modules."""
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for module, path in MODULES.items():
        for _, imported in _imports(module, path):
            target = _project(imported)
            # a module imports its package's __init__ on the way: only real edges to other modules count
            if target is not None and target != module and not module.startswith(target + "."):
                graph[module].add(target)
    cycles: list[list[str]] = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph[m]):
            if state.get(n) == 1:
                cycles.append([*stack[stack.index(n) :], n])
            elif n not in state:
                visit(n)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    return cycles


def test_imports_follow_the_layer_order() -> None:
    assert layer_violations() == []


def test_no_import_cycles() -> None:
    assert import_cycles() == []


def test_every_harness_module_is_in_a_layer() -> None:
    for module in MODULES:
        if module.startswith("harness."):
            _harness_layer(module)


def test_harness_top_level_stays_small_and_modules_short() -> None:
    skip = {"__init__.py", "__pycache__", "py.typed"}
    entries = [p.name for p in (ROOT / "harness").iterdir() if p.name not in skip and not p.name.startswith(".")]
    assert len(entries) <= 11, sorted(entries)
    long = {str(p.relative_to(ROOT)): n for p in MODULES.values() if (n := len(p.read_text().splitlines())) > 420}
    assert long == {}


@pytest.mark.parametrize(
    ("source", "module", "expected"),
    [
        ("import harness.sim\n", "ecu.fake", "ecu may import only"),
        ("import asyncio\n", "emulator.fake", "no bus and no event loop"),
        ("from harness.cli import main\n", "harness.runtime.fake", "harness.cli is not below harness.runtime"),
        ("from harness.realtime import process\n", "harness.sim", "harness.realtime is not below harness.sim"),
        ("from ..experiments import scenarios\n", "harness.perf.fake", "harness.experiments is not below harness.perf"),
    ],
)
def test_the_checker_catches_an_upward_import(
    source: str, module: str, expected: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The check itself can fail: a module with one bad import is reported."""
    path = tmp_path / "fake.py"
    path.write_text(source)
    monkeypatch.setitem(MODULES, module, path)
    assert any(expected in v for v in layer_violations()), layer_violations()


def test_the_checker_catches_a_cycle(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    a, b = tmp_path / "a.py", tmp_path / "b.py"
    a.write_text("import harness.analysis.fake_b\n")
    b.write_text("from harness.analysis import fake_a\n")
    monkeypatch.setitem(MODULES, "harness.analysis.fake_a", a)
    monkeypatch.setitem(MODULES, "harness.analysis.fake_b", b)
    assert ["harness.analysis.fake_a", "harness.analysis.fake_b", "harness.analysis.fake_a"] in import_cycles()


def test_every_test_on_a_udp_bus_runs_on_the_bus_worker() -> None:
    """A test module that opens udp_multicast buses must be in conftest's BUS_MODULES (one xdist worker),
    or two workers would share ports and the group."""
    import conftest

    on_udp = {
        p.name
        for p in (ROOT / "tests").glob("test_*.py")
        if p.name != "test_layers.py" and ("TEST_GROUP" in p.read_text() or "loopback_multicast" in p.read_text())
    }
    assert on_udp <= conftest.BUS_MODULES, sorted(on_udp - conftest.BUS_MODULES)
