"""The package's layout: no import cycle between flowdir's modules, no module too long.

The import graph is read from the source with :mod:`ast`, not by importing, so a
cycle that only shows up on one code path (an import inside a function) counts
too. Edges:

* ``import flowdir.a.b`` and ``from flowdir.a import b``, relative imports resolved
  (``from .. import motion`` in ``flowdir.web.app`` is ``flowdir.motion``);
* ``from . import x`` names the submodule ``pkg.x`` when there is one, else the
  package ``pkg`` itself (a name from its ``__init__``);
* importing a package's submodule also runs that package's ``__init__``: an edge to
  it, except for the importer's own parent packages, which are always imported
  first anyway (a package ``__init__`` that re-exports its submodules is no cycle
  as long as those submodules do not import names from it);
* imports under ``if TYPE_CHECKING:`` are skipped: they never run.
"""

from __future__ import annotations

import ast
import itertools
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
ROOT = "flowdir"
MAX_LINES = 800

#: Modules allowed over MAX_LINES, up to a ceiling, and why.
LONG_MODULES = {
    "flowdir.motion": (
        900,
        "one job, the calculator's angle math (references, the polar kernel, compute, "
        "conversions, words), which every other module calls instead of arctan2",
    ),
}


def module_files(src: Path = SRC, root: str = ROOT) -> dict[str, Path]:
    """``{"flowdir.web.jobs": path, "flowdir.web": .../web/__init__.py, …}``."""
    out = {}
    for path in sorted((src / root).rglob("*.py")):
        parts = path.relative_to(src).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement, at any depth (functions too), but not under TYPE_CHECKING."""
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import | ast.ImportFrom):
            found.append(node)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def imports_of(mod: str, path: Path, files: dict[str, Path], root: str = ROOT) -> dict[str, int]:
    """``{module of root that mod imports: line of the first such import}``."""
    is_pkg = path.name == "__init__.py"
    package = mod if is_pkg else mod.rpartition(".")[0]
    parents = {".".join(mod.split(".")[:k]) for k in range(1, mod.count(".") + 1)}
    parents.discard(mod)
    edges: dict[str, int] = {}

    def add(target: str, line: int) -> None:
        # the target and the packages above it that the import runs
        parts = target.split(".")
        for k in range(1, len(parts) + 1):
            name = ".".join(parts[:k])
            if name not in files or name == mod:
                continue
            if k < len(parts) and name in parents:
                continue
            edges.setdefault(name, line)

    for node in _imports(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == root or alias.name.startswith(root + "."):
                    add(alias.name, node.lineno)
            continue
        if node.level:
            base_parts = package.split(".")
            if node.level > 1:
                base_parts = base_parts[: len(base_parts) - (node.level - 1)]
            base = ".".join([*base_parts, *([node.module] if node.module else [])])
        else:
            base = node.module or ""
        if base != root and not base.startswith(root + "."):
            continue
        subs = [a.name for a in node.names if f"{base}.{a.name}" in files]
        if len(subs) < len(node.names):  # names from the module (or package) itself
            add(base, node.lineno)
        for name in subs:  # from pkg import sub: runs pkg/__init__ too, unless a parent
            add(f"{base}.{name}", node.lineno)
    return edges


def import_graph(src: Path = SRC, root: str = ROOT) -> dict[str, dict[str, int]]:
    """``{module: {imported module: line of the first such import}}`` within ``root``."""
    files = module_files(src, root)
    return {mod: imports_of(mod, path, files, root) for mod, path in files.items()}


def cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """One cycle (a closed path ``[a, b, …, a]``) per strongly connected component."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def connect(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                components.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            connect(v)

    out = []
    for comp in components:  # a shortest way back to the start, within the component
        members, start = set(comp), comp[0]
        prev: dict[str, str] = {}
        frontier, seen, end = [start], {start}, None
        while frontier and end is None:
            nxt = []
            for v in frontier:
                for w in sorted(graph[v]):
                    if w == start:
                        end = v
                        break
                    if w in members and w not in seen:
                        seen.add(w)
                        prev[w] = v
                        nxt.append(w)
                if end is not None:
                    break
            frontier = nxt
        path = [start]
        v = end
        while v is not None and v != start:
            path.append(v)
            v = prev.get(v)
        out.append([start, *reversed(path[1:]), start])
    return out


def _describe(cycle: list[str], graph: dict[str, dict[str, int]], files: dict[str, Path]) -> str:
    steps = [
        f"  {a} ({files[a].relative_to(SRC.parent)}:{graph[a][b]}) imports {b}"
        for a, b in itertools.pairwise(cycle)
    ]
    return " -> ".join(cycle) + "\n" + "\n".join(steps)


def test_no_import_cycles():
    graph = import_graph()
    files = module_files()
    assert len(graph) > 20 and any(graph.values()), "found no modules or no imports"
    found = cycles(graph)
    assert not found, "import cycles between flowdir's modules:\n" + "\n".join(
        _describe(c, graph, files) for c in found
    )


def test_no_module_too_long():
    too_long = []
    for mod, path in module_files().items():
        lines = len(path.read_text(encoding="utf-8").splitlines())
        limit, _why = LONG_MODULES.get(mod, (MAX_LINES, ""))
        if lines > limit:
            too_long.append(f"  {path.relative_to(SRC.parent)}: {lines} lines (limit {limit})")
    assert not too_long, "modules too long; split them by job:\n" + "\n".join(too_long)


@pytest.mark.parametrize("mod", sorted(LONG_MODULES))
def test_long_module_exemptions_still_needed(mod):
    """An exemption goes once its module is back under MAX_LINES (or gone)."""
    path = module_files().get(mod)
    assert path is not None, f"{mod} no longer exists: drop it from LONG_MODULES"
    lines = len(path.read_text(encoding="utf-8").splitlines())
    assert lines > MAX_LINES, f"{mod} has {lines} lines now: drop it from LONG_MODULES"


def test_the_graph_sees_cycles(tmp_path):
    """The checks themselves: relative, absolute, in-function and package imports."""
    pkg = tmp_path / ROOT
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "from . import a\n",
        "a.py": "def f():\n    from .sub import b\n",
        "sub/__init__.py": "from .b import g\n",
        "sub/b.py": "from .. import c\ndef g(): pass\n",
        "c.py": "import flowdir.a\n",
        "d.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from . import e\n",
        "e.py": "from . import d\n",
        "sub/x.py": "from . import b\n",  # a submodule: not an edge to sub/__init__
    }
    for name, text in files.items():
        (pkg / name).write_text(text)
    graph = import_graph(tmp_path)
    assert graph["flowdir.a"] == {"flowdir.sub": 2, "flowdir.sub.b": 2}
    assert graph["flowdir.sub.b"] == {"flowdir.c": 1}
    assert graph["flowdir.c"] == {"flowdir.a": 1}
    assert graph["flowdir.d"] == {}
    assert graph["flowdir.sub.x"] == {"flowdir.sub.b": 1}
    found = cycles(graph)
    assert found == [["flowdir.a", "flowdir.sub.b", "flowdir.c", "flowdir.a"]]
