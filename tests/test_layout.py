"""The tree shows the architecture (issue 14): read every module's imports with ``ast`` and check the rules.

- ``fmu_common`` (FMU-side machinery) imports neither the physics, the laws nor the harness;
- ``fmu_plant`` imports neither ``fmu_controller`` nor ``harness``; ``fmu_controller`` does not import ``harness``;
- the co-simulation engine (``harness.cosim``) imports none of the studies, sweeps, packaging or checker;
- no import cycles between modules (module-level and function-level imports alike);
- no module over 500 lines unless its docstring says it is one cohesive thing.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("fmu_common", "fmu_plant", "fmu_controller", "harness")
MAX_LINES = 500


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(f.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """Project modules that ``name`` imports (``from pkg import mod`` counts as importing ``pkg.mod``)."""
    is_pkg = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in MODULES:  # a name imported from a module: take the module
                t = t.rpartition(".")[0]
            if t and t != name and not name.startswith(t + "."):  # its own package runs first anyway: no cycle
                found.add(t)
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _under(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


FORBIDDEN = [
    ("fmu_common", ("fmu_plant", "fmu_controller", "harness")),
    ("fmu_plant", ("fmu_controller", "harness")),
    ("fmu_controller", ("harness",)),
    ("harness.cosim", ("harness.studies", "harness.sweep", "harness.packaging", "harness.check", "harness.interop")),
]


@pytest.mark.parametrize("package,forbidden", FORBIDDEN, ids=[p for p, _ in FORBIDDEN])
def test_dependencies_point_one_way(package, forbidden):
    bad = sorted(f"{m} imports {t}" for m, targets in GRAPH.items() if _under(m, package)
                 for t in targets if any(_under(t, f) for f in forbidden))
    assert not bad, "\n".join(bad)


def test_no_import_cycles():
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    stack: list[str] = []
    cycles = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(GRAPH[m]):
            if state.get(t) == 1:
                cycles.append(" -> ".join(stack[stack.index(t):] + [t]))
            elif t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)
    assert not cycles, "\n".join(cycles)


def test_long_modules_say_they_are_one_thing():
    long = []
    for name, path in MODULES.items():
        n = len(path.read_text().splitlines())
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        if n > MAX_LINES and "one cohesive thing" not in doc.lower():
            long.append(f"{name}: {n} lines")
    assert not long, "\n".join(long)


def test_the_checks_see_the_tree():
    """The rules above would pass vacuously on a wrong module list: make sure they read the real tree."""
    assert {"harness.cosim.master", "harness.studies.run", "fmu_common.slave", "fmu_plant.model"} <= set(GRAPH)
    assert "harness.cosim.system" in GRAPH["harness.cosim.master"]
    assert "fmu_common.slave" in GRAPH["fmu_controller.fmu"]
