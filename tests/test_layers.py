"""The layering of DESIGN.md and an acyclic import graph.

The graph holds every import of every ``dbbkit`` module, the ones inside functions
included (an import deferred into a function hides a cycle, it does not remove it), plus
the registry's table of format modules, which it imports by name.
"""
import ast
from pathlib import Path

import dbbkit
from dbbkit.log.registry import BUILTIN

ROOT = Path(dbbkit.__file__).parent
RANK = {"log": 0, "geometry": 1, "metrics": 1, "dbb": 2, "ident": 3, "control": 4, "sim": 5,
        "report": 6, "batch": 7, "pipeline": 8, "cli": 9}
SHARED = {"errors", "_io", "_blas", "__init__", "__main__"}


def _modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = ("dbbkit",) + path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str, path: Path) -> set[str]:
    """The dbbkit modules ``module`` imports, at any depth of its syntax tree."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out: set[str | None] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(_resolve(a.name) for a in node.names if a.name.startswith("dbbkit"))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            if not source.startswith("dbbkit"):
                continue
            for a in node.names:  # ``from pkg import submodule`` imports the submodule
                full = f"{source}.{a.name}"
                out.add(full if full in MODULES else _resolve(source))
    if module == "dbbkit.log.registry":
        out.update(m for _, m in BUILTIN)
    out.discard(None)
    out.discard(module)
    return out  # type: ignore[return-value]


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if parts[0] == "dbbkit" and len(parts) > 1 else None


def test_graph_sees_function_level_imports():
    # batch.execute warms its workers with an import inside a function
    assert "dbbkit.dbb.analyze" in GRAPH["dbbkit.batch.execute"]
    assert "dbbkit.log.formats.mcapfmt" in GRAPH["dbbkit.log.registry"]


def test_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle():
    cycles = _cycles(GRAPH)
    assert not cycles, "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_format_modules_never_import_the_registry():
    for _, module in BUILTIN:
        assert "dbbkit.log.registry" not in GRAPH[module], module
        assert "dbbkit.log" not in GRAPH[module], module


def test_no_import_points_right():
    bad = []
    for module, targets in GRAPH.items():
        own = _layer(module)
        if own is None or own in SHARED:
            continue
        for target in targets:
            layer = _layer(target)
            if layer is None or layer in SHARED or layer == own:
                continue
            if layer in RANK and own in RANK and RANK[layer] > RANK[own]:
                bad.append(f"{module}: imports {target}")
    assert not bad, "rightward imports:\n" + "\n".join(sorted(bad))


def test_no_mid_file_module_level_import():
    """Module-level imports come first (after the docstring), never between definitions."""
    bad = []
    for module, path in MODULES.items():
        body = ast.parse(path.read_text(encoding="utf-8")).body
        seen_code = False
        for node in body:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                if seen_code:
                    bad.append(f"{module}:{node.lineno}")
            elif not (isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)):
                if not isinstance(node, (ast.If, ast.Try)):
                    seen_code = True
    assert not bad, "imports after code:\n" + "\n".join(bad)


def test_only_kernel_imports_numba():
    users = []
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] == "numba" for n in names):
                users.append(module)
    assert set(users) <= {"dbbkit.sim.kernel"}, users
