"""The package's imports form no cycle (issue 33): read from the source by AST, nothing is imported.

An edge A -> B is an ``import proxrl.B`` / ``from proxrl.B import x`` of A; ``from proxrl.B import C``
where C is a module of its own is an edge to ``proxrl.B.C``. Two walks: the module-level imports (also
inside a module-level ``try`` or ``if``, not under ``if TYPE_CHECKING``), where a cycle breaks the import
itself, and every import, a function's lazy one included: a lazy import only hides a cycle of the design
(``config -> envs -> config`` was one, closed by ``ConfigError`` taken through ``config`` instead of the
leaf ``errors``). A package's ``__init__`` importing its own submodules is the usual face of a package,
and a submodule is not taken to import its package for that.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).parents[1] / "proxrl"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _top_level(body: list[ast.stmt]):
    """The statements that run when the module loads (not those of functions, classes' methods, TYPE_CHECKING)."""
    for node in body:
        if isinstance(node, ast.If):
            if not _type_checking(node.test):
                yield from _top_level(node.body)
            yield from _top_level(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, *(h.body for h in node.handlers), node.orelse, node.finalbody):
                yield from _top_level(block)
        elif isinstance(node, ast.With):
            yield from _top_level(node.body)
        elif isinstance(node, ast.ClassDef):
            yield from _top_level([n for n in node.body if not isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef)])
        else:
            yield node


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join([*base, node.module] if node.module else base)


def import_graph(lazy: bool = False) -> dict[str, set[str]]:
    """``{module: the proxrl modules it imports when it loads}`` (``lazy``: or whenever it runs)."""
    modules = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        edges: set[str] = set()
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree) if lazy else _top_level(tree.body):
            if isinstance(node, ast.Import):
                edges |= {a.name for a in node.names if a.name in modules}
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(name, path.name == "__init__.py", node)
                if target in modules:
                    edges.add(target)
                edges |= {f"{target}.{a.name}" for a in node.names if f"{target}.{a.name}" in modules}
        graph[name] = {e for e in edges if e != name and not name.startswith(e + ".")}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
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
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_walk_sees_the_known_edges():
    graph = import_graph()
    assert "proxrl.errors" in graph["proxrl.config"]
    assert "proxrl.updates.common" in graph["proxrl.updates"]
    assert graph["proxrl.errors"] == set()  # the leaf every module may import
    assert "proxrl.checkpoint" in import_graph(lazy=True)["proxrl.policy"]  # a function's import


def test_the_walk_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def test_no_import_cycles_through_lazy_imports():
    assert cycles(import_graph(lazy=True)) == []
