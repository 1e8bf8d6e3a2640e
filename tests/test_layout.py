"""The house rules of the source tree, checked from the files themselves (no package is imported).

* No import circle among the modules of the three packages: every ``import`` statement counts,
  function-level ones included (a lazy import only hides a circle until both sides run), except
  those under ``if TYPE_CHECKING:``. An edge goes to the module named (``from a.b import c`` goes to
  ``a.b.c`` when that is a module, else to ``a.b``); a parent package is not an edge of its own,
  because Python's import of ``a.b.c`` runs ``a/b/__init__.py`` first by design.
* No package file over 600 lines unless its module docstring says why, in a paragraph that starts
  with ``Why one file:``.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_ROOTS = {
    "semoco_motion": ROOT / "shared-motion" / "src" / "semoco_motion",
    "semoco_tokenizer": ROOT / "tokenizer" / "src" / "semoco_tokenizer",
    "semoco_generator": ROOT / "generator" / "src" / "semoco_generator",
}
MAX_LINES = 600
LENGTH_REASON = "Why one file:"


def _module_files() -> dict[str, Path]:
    """Every module of the three packages: dotted name -> file."""
    modules: dict[str, Path] = {}
    for package, root in PACKAGE_ROOTS.items():
        for path in sorted(root.rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join([package, *parts])] = path
    return modules


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _imports(tree: ast.AST, module: str, is_package: bool) -> list[tuple[str, list[str]]]:
    """(module, names) for every import statement outside ``if TYPE_CHECKING:`` blocks."""
    found: list[tuple[str, list[str]]] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.If) and _is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            found.extend((alias.name, []) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = module.split(".")
                anchor = anchor if is_package else anchor[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base]) if base else ".".join(anchor)
            found.append((base, [alias.name for alias in node.names]))
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree)
    return found


def import_graph() -> dict[str, set[str]]:
    """Module -> the project modules it imports (see the module docstring for what counts)."""
    modules = _module_files()
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for base, names in _imports(tree, name, path.name == "__init__.py"):
            targets = [f"{base}.{n}" for n in names if f"{base}.{n}" in modules]
            if len(targets) < len(names) and base in modules:
                targets.append(base)  # names defined in ``base`` itself
            graph[name].update(t for t in targets if t != name)
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []
    counter = 0

    def strongconnect(v: str) -> None:
        nonlocal counter
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                strongconnect(w)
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
                components.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    return components


def test_find_cycles_sees_a_lazy_circle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert find_cycles(graph) == [["a", "b", "c"]]
    tree = ast.parse("def f():\n    from p.b import x\n")
    assert _imports(tree, "p.a", False) == [("p.b", ["x"])]
    guarded = ast.parse("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import p.b\n")
    assert _imports(guarded, "p.a", False) == [("typing", ["TYPE_CHECKING"])]


def test_no_import_circle() -> None:
    graph = import_graph()
    assert len(graph) > 50, "the package roots moved: update PACKAGE_ROOTS"
    cycles = find_cycles(graph)
    assert not cycles, "import circles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_long_files_say_why() -> None:
    unexplained = []
    for name, path in _module_files().items():
        text = path.read_text(encoding="utf-8")
        lines = text.count("\n") + 1
        if lines <= MAX_LINES:
            continue
        docstring = ast.get_docstring(ast.parse(text)) or ""
        if LENGTH_REASON not in docstring:
            unexplained.append(f"{name} ({lines} lines)")
    assert not unexplained, f"over {MAX_LINES} lines without a '{LENGTH_REASON}' paragraph: " + ", ".join(
        unexplained
    )
