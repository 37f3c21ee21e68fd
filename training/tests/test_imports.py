"""The package's import graph, read from the source (ast): no cycle, no function-local import of
the package's own modules, and torch only where the package docstring says."""
import ast
import re
from pathlib import Path

import rsmt_train

PACKAGE = Path(rsmt_train.__file__).resolve().parent
NAME = "rsmt_train"


def module_name(path: Path) -> str:
    parts = (NAME,) + path.relative_to(PACKAGE).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


class Imports(ast.NodeVisitor):
    """Every import of a module as (target, line, function-local), targets fully qualified."""

    def __init__(self, name: str, is_package: bool):
        self.package = name if is_package else name.rpartition(".")[0]
        self.found, self.depth = [], 0

    def visit_FunctionDef(self, node):
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_AsyncFunctionDef = visit_FunctionDef

    def add(self, target: str, line: int):
        self.found.append((target, line, self.depth > 0))

    def visit_Import(self, node):
        for a in node.names:
            self.add(a.name, node.lineno)

    def visit_ImportFrom(self, node):
        if node.level:
            base = self.package.split(".")[: len(self.package.split(".")) - node.level + 1]
            base = ".".join(base + ([node.module] if node.module else []))
        else:
            base = node.module
        for a in node.names:  # `from pkg import module` imports the module
            sub = f"{base}.{a.name}"
            self.add(sub if sub in MODULES else base, node.lineno)


def imports(name: str) -> list:
    path = MODULES[name]
    v = Imports(name, path.name == "__init__.py")
    v.visit(ast.parse(path.read_text()))
    return v.found


def own(target: str) -> list:
    """The package's modules that importing `target` runs: its packages, then itself."""
    parts = target.split(".")
    return [m for m in (".".join(parts[:i]) for i in range(1, len(parts) + 1)) if m in MODULES]


GRAPH = {m: {t for target, _, _ in imports(m) for t in own(target)} - {m} for m in MODULES}


def test_the_import_graph_has_no_cycle():
    state, cycles = {}, []

    def visit(m, path):
        state[m] = "open"
        for t in sorted(GRAPH[m]):
            if state.get(t) == "open":
                cycles.append(path[path.index(t):] + [t])
            elif t not in state:
                visit(t, path + [t])
        state[m] = "done"

    for m in MODULES:
        if m not in state:
            visit(m, [m])
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_the_package_imports_its_own_modules_at_the_top():
    local = [f"{m}:{line} imports {t}" for m in MODULES for t, line, inner in imports(m) if inner and own(t)]
    assert not local, local


def test_a_function_local_import_says_why():
    """A third-party import inside a function (an optional or slow package) has a comment on its
    line or the line above, at the function's first such import."""
    missing = []
    for m, path in MODULES.items():
        lines = path.read_text().splitlines()
        seen = set()
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            first = min((n.lineno for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom))),
                        default=None)
            if first is None or first in seen:
                continue
            seen.add(first)
            if "#" not in lines[first - 1] and "#" not in lines[first - 2]:
                missing.append(f"{m}:{first}")
    assert not missing, missing


def test_torch_is_imported_only_by_the_torch_modules():
    """The modules that import torch when imported (directly or through the package's own) are
    exactly those the package docstring names; the rest, and so the `fast` suite, run without it."""
    memo = {}

    def needs_torch(m):
        if m not in memo:
            memo[m] = False
            top = [t for t, _, inner in imports(m) if not inner]
            memo[m] = any(t.split(".")[0] == "torch" for t in top) or any(
                needs_torch(o) for t in top for o in own(t) if o != m)
        return memo[m]

    sentence = rsmt_train.__doc__.split("need torch:")[1].split(".")[0]
    documented = {f"{NAME}.{m}" for m in re.findall(r"`(\w+)`", sentence)}
    assert {m for m in MODULES if needs_torch(m)} == documented
