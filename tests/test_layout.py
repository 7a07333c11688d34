"""The package's layout keeps its architecture: no import cycles between modules at import
time, the command line imported by no library module, and no module over 400 lines.

The import graph is read from the source (module-level imports; those under
``if TYPE_CHECKING:`` and inside functions do not run at import time).  Importing ``a.b.c``
runs ``a/__init__`` and ``a/b/__init__`` too, so those count as edges, except a module's edge
to its own package's ``__init__`` (every module of a package runs it; a package re-exporting
its modules is not a cycle).
"""

from __future__ import annotations

import ast
from pathlib import Path

import arm_sqp

PACKAGE = Path(arm_sqp.__file__).parent
MAX_LINES = 400
OVER_LIMIT_ALLOWED: set[str] = set()
"""Modules allowed over the limit while a split is under way (none left after issue 11)."""


def modules(root: Path, name: str) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package ``__init__``) of every module under ``root``
    (the package directory called ``name``)."""
    out = {}
    for path in root.rglob("*.py"):
        parts = [name, *path.relative_to(root).with_suffix("").parts]
        is_pkg = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return out


def _import_time_nodes(body: list[ast.stmt]):
    """Import statements that run when the module is imported (module level, also inside
    ``if``/``try`` blocks, not under ``if TYPE_CHECKING``)."""
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, ast.If):
            test = ast.unparse(node.test)
            if test not in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
                yield from _import_time_nodes(node.body)
            yield from _import_time_nodes(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody, *(h.body for h in node.handlers)):
                yield from _import_time_nodes(block)


def imported(mod: str, is_pkg: bool, nodes, mods) -> set[str]:
    """The package's modules that the import statements ``nodes`` of ``mod`` run."""
    deps = set()
    for node in nodes:
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            targets = [target] + [f"{target}.{a.name}" for a in node.names]
        else:
            targets = [a.name for a in node.names]
        for t in targets:
            parts = t.split(".")
            for i in range(1, len(parts) + 1):
                dep = ".".join(parts[:i])
                if dep in mods and dep != mod and not mod.startswith(dep + "."):
                    deps.add(dep)
    return deps


def import_graph(mods: dict[str, tuple[Path, bool]]) -> dict[str, set[str]]:
    """Module -> the package's modules it imports at import time."""
    return {
        mod: imported(mod, is_pkg, _import_time_nodes(ast.parse(path.read_text()).body), mods)
        for mod, (path, is_pkg) in mods.items()
    }


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            v, edges = work[-1]
            w = next(edges, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def test_the_graph_sees_imports_and_cycles(tmp_path) -> None:
    """The checks below can fail: a cycle of three modules is found, relative and absolute
    imports are edges, ``TYPE_CHECKING`` imports and a package's own ``__init__`` are not."""
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("from .sub import a\n")
    (pkg / "sub" / "__init__.py").write_text("from . import a\n")
    (pkg / "sub" / "a.py").write_text("from ..b import f\nimport pkg.sub\n")
    (pkg / "b.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .c import g\n"
        "try:\n    from .sub.a import x\nexcept ImportError:\n    pass\n"
        "def late():\n    from . import c\n"
    )
    (pkg / "c.py").write_text("from .b import f\n")
    graph = import_graph(modules(pkg, "pkg"))
    assert graph["pkg.sub.a"] == {"pkg.b"}  # (pkg.sub is a.py's own package)
    assert graph["pkg.b"] == {"pkg.sub", "pkg.sub.a"}
    assert graph["pkg.c"] == {"pkg.b"}
    assert cycles(graph) == [["pkg.b", "pkg.sub", "pkg.sub.a"]]
    assert len(graph) == 5


def test_no_import_cycle_at_import_time() -> None:
    graph = import_graph(modules(PACKAGE, "arm_sqp"))
    assert "arm_sqp.qp.base" in graph["arm_sqp.qp.osqp_backend"]  # (the graph is not empty)
    assert cycles(graph) == []


def test_only_the_command_line_imports_the_command_line() -> None:
    """Anywhere in a module (imports inside functions too): ``cli/`` sits on top of the
    library, which never reaches up to it (``__main__.py``, ``python -m arm_sqp``, is the
    command line too)."""
    mods = modules(PACKAGE, "arm_sqp")
    offenders = []
    for mod, (path, is_pkg) in mods.items():
        if mod in ("arm_sqp.cli", "arm_sqp.__main__") or mod.startswith("arm_sqp.cli."):
            continue
        nodes = [
            n
            for n in ast.walk(ast.parse(path.read_text()))
            if isinstance(n, (ast.Import, ast.ImportFrom))
        ]
        deps = imported(mod, is_pkg, nodes, mods)
        offenders += [f"{mod} imports {d}" for d in sorted(deps) if d.startswith("arm_sqp.cli")]
    assert offenders == []
    late = ast.parse("def f():\n    from ..cli import app\n")  # (what it would catch)
    nodes = [n for n in ast.walk(late) if isinstance(n, ast.ImportFrom)]
    assert imported("arm_sqp.sqp.solver", False, nodes, mods) == {"arm_sqp.cli", "arm_sqp.cli.app"}


def test_no_module_over_the_line_limit() -> None:
    sizes = {
        path.relative_to(PACKAGE).as_posix(): len(path.read_text().splitlines())
        for path in PACKAGE.rglob("*.py")
    }
    for name in OVER_LIMIT_ALLOWED:
        assert name in sizes, f"{name} of the allow-list no longer exists: remove it"
    over = {n: k for n, k in sizes.items() if k > MAX_LINES and n not in OVER_LIMIT_ALLOWED}
    assert over == {}, f"modules over {MAX_LINES} lines (split them by concept): {over}"


def readme_tree() -> set[str]:
    """The files the README's layout block lists (``model/arm.py``, ``csrc/riccati.c``, ...)."""
    text = (PACKAGE.parent / "README.md").read_text()
    block = text.split("Inside the package, one line per module", 1)[1]
    block = block.split("```\n", 1)[1].split("```", 1)[0]
    listed, folder = set(), ""
    for line in block.splitlines()[1:]:  # the first line is "arm_sqp/"
        name = line.split()[0]
        depth = (len(line) - len(line.lstrip())) // 2
        if depth == 1 and name.endswith("/") and not name.startswith(("data", "csrc")):
            folder = name
        elif depth == 1:
            folder = ""
            listed.add(name)
        else:
            listed.add(folder + name)
    return listed


def test_readme_lists_every_module_once() -> None:
    files = {
        str(p.relative_to(PACKAGE))
        for p in [*PACKAGE.rglob("*.py"), *PACKAGE.glob("csrc/*.c")]
        if p.name != "__init__.py" or p.parent in (PACKAGE, PACKAGE / "cli")
    }
    listed = readme_tree()
    assert files - listed == set(), "modules the README's layout block does not list"
    assert listed - files - {"data/two_link.urdf"} == set(), "README lists modules that are gone"
