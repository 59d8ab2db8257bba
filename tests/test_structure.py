"""The import graph of the ``irl`` packages, read from the sources with ``ast``: no cycles, and
the layers only import downwards (core and messages at the bottom, then services, then tools).
The plant process stays free of torch and the learning algorithms, so that it starts fast and
never shares a dependency with the learner it does not need.

Every ``import`` is read, at module level (class bodies and ``if`` blocks included, as they
run on import) and inside functions (lazy imports, run on call)."""

from __future__ import annotations

import ast
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("core", "messages", "services", "tools", "deploy")  # folder -> irl.<folder>


@dataclass(frozen=True)
class Import:
    source: str  # the importing module
    target: str  # the module imported: an irl module, or an outside one's dotted name
    line: int
    lazy: bool  # inside a function: runs when it is called, not on import

    def __str__(self) -> str:
        where = "in a function" if self.lazy else "at module level"
        return f"{self.source} (line {self.line}) imports {self.target} {where}"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return "irl." + ".".join(parts)


def _sources() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


MODULES = _sources()


def _is_package(module: str) -> bool:
    return MODULES[module].name == "__init__.py"


def _resolve(name: str) -> str:
    """An imported dotted name as the module that defines it: itself if it is an irl module,
    else (``from irl.x import y`` where y is an attribute) its longest irl module prefix."""
    if not name.startswith("irl."):
        return name
    parts = name.split(".")
    for n in range(len(parts), 1, -1):
        if ".".join(parts[:n]) in MODULES:
            return ".".join(parts[:n])
    return name  # an irl module that does not exist: test_every_irl_import_exists says so


class _Collector(ast.NodeVisitor):
    def __init__(self, module: str):
        self.module = module
        self.depth = 0  # function nesting
        self.found: list[Import] = []

    def _add(self, name: str, line: int) -> None:
        self.found.append(Import(self.module, _resolve(name), line, self.depth > 0))

    def visit_FunctionDef(self, node: ast.AST) -> None:
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_AsyncFunctionDef = visit_FunctionDef  # noqa: N815 (ast.NodeVisitor's names)
    visit_Lambda = visit_FunctionDef  # noqa: N815

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, node.lineno)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:  # relative: from the importing module's package
            package = self.module.split(".")
            if not _is_package(self.module):
                package.pop()
            package = package[: len(package) - (node.level - 1)]
            base = ".".join(package + ([node.module] if node.module else []))
        else:
            base = node.module or ""
        for alias in node.names:
            sub = f"{base}.{alias.name}"
            self._add(sub if sub in MODULES else base, node.lineno)


def _imports() -> list[Import]:
    out: list[Import] = []
    for module, path in MODULES.items():
        c = _Collector(module)
        c.visit(ast.parse(path.read_text(), filename=str(path)))
        out.extend(c.found)
    return list(dict.fromkeys(out))  # from m import a, b: one import of m


IMPORTS = _imports()


def _in(module: str, *packages: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in packages)


def _report(rule: str, bad: list[Import]) -> str:
    return rule + ":\n  " + "\n  ".join(str(i) for i in bad)


def test_every_module_is_read():
    assert {"irl.core.config", "irl.messages.models", "irl.services.plant",
            "irl.tools.cli", "irl.deploy"} <= set(MODULES)
    assert any(i.lazy for i in IMPORTS) and any(not i.lazy for i in IMPORTS)


def test_every_irl_import_exists():
    bad = [i for i in IMPORTS if i.target.startswith("irl.") and i.target not in MODULES]
    assert not bad, _report("imports of irl modules that do not exist", bad)


def _cycles(edges: dict[str, list[Import]]) -> list[list[Import]]:
    """One cycle through each back edge a depth-first search meets (none: the graph is a DAG)."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[Import] = []
    found: list[list[Import]] = []
    seen: set[frozenset[str]] = set()

    def visit(m: str) -> None:
        state[m] = 1
        for e in edges.get(m, []):
            if state.get(e.target) == 1:
                start = next((k for k, p in enumerate(path) if p.source == e.target), len(path))
                cycle = [*path[start:], e]
                key = frozenset(i.source for i in cycle)
                if key not in seen:
                    seen.add(key)
                    found.append(cycle)
            elif e.target not in state:
                path.append(e)
                visit(e.target)
                path.pop()
        state[m] = 2

    for m in sorted(edges):
        if m not in state:
            visit(m)
    return found


def test_no_import_cycles():
    """No cycle among the irl modules, lazy imports included: a lazy import that closes a cycle
    hides a layering knot rather than untying it. (A package's own __init__ importing its
    submodules is no edge back: a submodule importing a sibling does not import its parent
    here, only the module it names.)"""
    edges: dict[str, list[Import]] = {}
    for i in IMPORTS:
        if i.target in MODULES and i.target != i.source:
            edges.setdefault(i.source, []).append(i)
    cycles = _cycles(edges)
    assert not cycles, "import cycles:\n" + "\n".join(
        "  " + " -> ".join([c[0].source, *(i.target for i in c)]) + "\n    "
        + "\n    ".join(str(i) for i in c) for c in cycles)


def test_services_do_not_import_tools():
    bad = [i for i in IMPORTS if _in(i.source, "irl.services") and _in(i.target, "irl.tools")]
    assert not bad, _report("irl.services importing irl.tools", bad)


def test_core_and_messages_do_not_import_services_or_tools():
    bad = [i for i in IMPORTS if _in(i.source, "irl.core", "irl.messages")
           and _in(i.target, "irl.services", "irl.tools")]
    assert not bad, _report("irl.core / irl.messages importing irl.services / irl.tools", bad)


def test_messages_import_nothing_of_core_services_or_tools():
    bad = [i for i in IMPORTS if _in(i.source, "irl.messages")
           and _in(i.target, "irl.core", "irl.services", "irl.tools")]
    assert not bad, _report("irl.messages importing irl.core / irl.services / irl.tools", bad)


def _parents(module: str) -> list[str]:
    """The packages whose __init__ runs before ``module``: irl.a.b -> irl.a (irl itself is a
    namespace package, with no code)."""
    parts = module.split(".")
    return [".".join(parts[:n]) for n in range(2, len(parts))]


def _module_level_closure(start: str, stop=lambda m: False) -> dict[str, Import | None]:
    """Every module that importing ``start`` runs (and every outside module it names), each
    with the import that first reached it; the parent packages' __init__ included. Modules
    for which ``stop`` is true are reached but not followed."""
    reached: dict[str, Import | None] = {start: None}
    todo = [start]
    by_source: dict[str, list[Import]] = {}
    for i in IMPORTS:
        if not i.lazy:
            by_source.setdefault(i.source, []).append(i)
    while todo:
        m = todo.pop()
        for i in by_source.get(m, []):
            for t in [*_parents(i.target), i.target]:
                if t not in reached:
                    reached[t] = i
                    if t in MODULES and not stop(t):
                        todo.append(t)
    return reached


def _chain(reached: dict[str, Import | None], module: str) -> str:
    """How importing the start reaches ``module``: start -> ... -> module."""
    names = [module]
    while (i := reached[names[-1]]) is not None:
        names.append(i.source)
    return " -> ".join(reversed(names))


def test_plant_imports_neither_torch_nor_the_algorithms():
    def bad(m: str) -> bool:
        return _in(m, "torch", "irl.core.algorithms")

    reached = _module_level_closure("irl.services.plant", stop=bad)

    # the imports that cross into torch or the algorithms, each with how the plant reaches it
    crossing = sorted({i for i in IMPORTS if not i.lazy and i.source in reached
                       and not bad(i.source) and any(bad(t) for t in [*_parents(i.target),
                                                                     i.target])},
                      key=lambda i: (i.source, i.line))
    assert not crossing, "irl.services.plant imports at module level:\n  " + "\n  ".join(
        f"{i}  [{_chain(reached, i.source)}]" for i in crossing)


def test_plant_process_loads_neither_torch_nor_the_algorithms():
    """The same, as the interpreter sees it (dynamic imports and outside packages included)."""
    code = ("import sys, irl.services.plant\n"
            "print(' '.join(sorted(m for m in sys.modules if m == 'torch' or "
            "m.startswith(('torch.', 'irl.core.algorithms')))))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=ROOT, timeout=120, check=True)
    loaded = r.stdout.split()
    algorithms = [m for m in loaded if m.startswith("irl.core.algorithms")]
    assert not loaded, (f"importing irl.services.plant loads torch: {'torch' in loaded}, "
                        f"the algorithms: {algorithms}")
