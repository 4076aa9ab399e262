"""The package layout is the architecture (docs/architecture.md, "Layout"): every module of a
package imports only from its own package or from the packages below it, and the modules of
one package import each other without cycles.  In tests/, no test module imports another
(what several share lives in conftest.py or a helper module that is not a test module)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from orchestrator.common.paths import REPO_ROOT

# Bottom to top: a package may import only from itself and from the packages before it.
LAYERS = ("codegen", "orchestrator.common", "orchestrator.cosim", "orchestrator.scenarios",
          "orchestrator.sweeps", "orchestrator.analysis", "orchestrator.interop",
          "orchestrator.hardware", "orchestrator.cli")
# Siblings that never import each other (above scenarios, the jobs are independent)
SIBLINGS = {"orchestrator.interop", "orchestrator.hardware"}


def package_of(module: str) -> str | None:
    """The layer a dotted module name belongs to (``orchestrator`` itself: the bottom)."""
    if module == "orchestrator":
        return "orchestrator.common"
    for layer in sorted(LAYERS, key=len, reverse=True):
        if module == layer or module.startswith(layer + "."):
            return layer
    return None


def imports_of(path: Path, module: str, known: set[str] = frozenset()) -> list[tuple[int, str]]:
    """(line, imported module) of every import of the project's packages in a file, at any
    depth (function-level imports count the same as module-level ones); ``from P import x``
    counts as an import of ``P.x`` when that is a module of ``known`` or x is lower-case under
    a package root (``from orchestrator import cli``)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = module.split(".")[:-node.level]
                base = ".".join([*parts, base] if base else parts)
            for a in node.names:
                sub = f"{base}.{a.name}"
                found.append((node.lineno, sub if sub in known or base in ROOTS else base))
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
    return [(n, m) for n, m in found if m.split(".")[0] in ROOTS]


ROOTS = {"codegen", "orchestrator"}


def modules() -> dict[str, Path]:
    out = {}
    for root in ("codegen", "orchestrator"):
        for p in sorted((REPO_ROOT / root).rglob("*.py")):
            rel = p.relative_to(REPO_ROOT).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out[".".join(parts)] = p
    return out


def violations(graph: dict[str, list[tuple[int, str]]]) -> list[str]:
    """Upward and sibling imports in an import graph {module: [(line, imported)]}."""
    rank = {layer: k for k, layer in enumerate(LAYERS)}
    problems = []
    for mod, deps in sorted(graph.items()):
        own = package_of(mod)
        for line, dep in deps:
            other = package_of(dep)
            if own is None or other is None or other == own:
                continue
            if rank[other] > rank[own] or {own, other} <= SIBLINGS:
                problems.append(f"{mod}:{line} imports {dep} ({other} is not below {own})")
    return problems


def cycles(graph: dict[str, list[tuple[int, str]]]) -> list[list[str]]:
    """Import cycles between modules (depth-first search; each cycle reported once)."""
    edges = {m: sorted({d for _, d in deps if d in graph and d != m}) for m, deps in graph.items()}
    found, state = [], {}

    def visit(m: str, stack: list[str]) -> None:
        state[m] = 1
        stack.append(m)
        for d in edges[m]:
            if state.get(d) == 1:
                found.append(stack[stack.index(d):] + [d])
            elif d not in state:
                visit(d, stack)
        stack.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m, [])
    return found


@pytest.fixture(scope="module")
def graph() -> dict[str, list[tuple[int, str]]]:
    mods = modules()
    return {m: imports_of(p, m, set(mods)) for m, p in mods.items()}


def test_every_module_belongs_to_a_layer(graph) -> None:
    assert [m for m in graph if package_of(m) is None] == []


def test_no_module_imports_from_a_package_above_it(graph) -> None:
    assert violations(graph) == []


def test_no_import_cycles(graph) -> None:
    assert cycles(graph) == []


def test_the_checks_can_fail() -> None:
    """The rules reject what they exist to reject: an upward import, a sibling import, a
    cycle."""
    bad = {"orchestrator.cosim.master": [(3, "orchestrator.scenarios.run")],
           "orchestrator.hardware.pil": [(5, "orchestrator.interop.ssp")],
           "codegen.build": [(7, "orchestrator.common.paths")],
           "orchestrator.scenarios.run": [(9, "orchestrator.cosim.master")]}
    assert len(violations(bad)) == 3
    loop = {"a.x": [(1, "a.y")], "a.y": [(1, "a.z")], "a.z": [(1, "a.x")]}
    assert cycles(loop) == [["a.x", "a.y", "a.z", "a.x"]]


def test_from_package_import_submodule_is_resolved(tmp_path: Path) -> None:
    """``from orchestrator import results``-style imports name the submodule, not the
    package (else they would escape the check)."""
    f = tmp_path / "m.py"
    f.write_text("from orchestrator.scenarios import run\nfrom orchestrator import cli\n")
    deps = [d for _, d in imports_of(f, "orchestrator.cosim.m", set(modules()))]
    assert deps == ["orchestrator.scenarios.run", "orchestrator.cli"]
    assert violations({"orchestrator.cosim.m": [(1, d) for d in deps]}) != []


# ---- tests/: test modules are leaves -----------------------------------------------------------

TESTS_DIR = REPO_ROOT / "tests"


def suite_modules() -> dict[str, Path]:
    return {p.stem: p for p in sorted(TESTS_DIR.glob("test_*.py"))}


def imports_of_test_modules(source: str, names: set[str],
                            filename: str = "<source>") -> list[tuple[int, str]]:
    """(line, module) of every import of a test module (``names``: the stems of tests/test_*.py)
    in a source text of the ``tests`` package, at any depth: ``import tests.test_x``,
    ``from tests.test_x import y``, ``from tests import test_x``, the relative forms
    ``from .test_x import y`` and ``from . import test_x``, and a bare ``import test_x``."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            candidates = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level == 1:          # relative to the tests package
                base = f"tests.{base}" if base else "tests"
            candidates = [base] + [f"{base}.{a.name}" for a in node.names]
        else:
            continue
        for name in candidates:
            parts = name.split(".")
            if parts[0] == "tests" and len(parts) > 1 and parts[1] in names:
                found.append((node.lineno, f"tests.{parts[1]}"))
            elif parts[0] in names:
                found.append((node.lineno, parts[0]))
    return sorted(set(found))


def test_no_test_module_imports_another() -> None:
    """Checked in every tests/test_*.py, and in conftest.py and the helper modules too (a
    helper importing a test module would couple them the same way)."""
    names = set(suite_modules())
    assert len(names) > 30
    problems = [f"tests/{path.name}:{line} imports {dep}"
                for path in sorted(TESTS_DIR.glob("*.py"))
                for line, dep in imports_of_test_modules(path.read_text(), names, str(path))]
    assert problems == []


def test_the_test_import_rule_can_fail() -> None:
    """Every import form of a test module is caught; helper modules are not."""
    names = {"test_codegen", "test_master"}
    bad = ("from tests.test_codegen import write_manifest\n"      # 1
           "import tests.test_master\n"                           # 2
           "from tests import fmi_helpers, test_master\n"         # 3
           "from .test_codegen import OSC_MODEL\n"                # 4
           "from . import test_master as tm\n"                    # 5
           "import test_codegen\n"                                # 6
           "def f():\n"
           "    from tests.test_master import GAIN_C\n")          # 8: inside a function
    assert imports_of_test_modules(bad, names) == [
        (1, "tests.test_codegen"), (2, "tests.test_master"), (3, "tests.test_master"),
        (4, "tests.test_codegen"), (5, "tests.test_master"), (6, "test_codegen"),
        (8, "tests.test_master")]
    fine = ("from tests import control_lib as cl\n"
            "from tests.fmi_helpers import Instance\n"
            "import tests.models\n"
            "from .reference import APPENDIX_B_PRINTED\n"
            "from tests.test_helpers_that_do_not_exist import x\n")   # not a test module
    assert imports_of_test_modules(fine, names) == []
