"""The import structure the layout promises (docs/architecture.md, "Layout"), read from the sources:

- no import cycle between modules (module-level imports of ragrasp/, tasks/, flows/);
- no back-edge between library rooms: the rooms of ragrasp (a sub-package, or a top-level module)
  import one another along one direction only, function-level (lazy) imports included, so a room
  can be read, tested and cache-keyed with what lies below it and nothing above;
- no re-exports outside package ``__init__`` files: a module's ``__all__`` lists only names it
  defines, no module has a module-level ``__getattr__``, a lazy package export points at the module
  that defines the name, and every ``from ragrasp.x.y import name`` (library, pipeline, tests,
  scripts) names the module where ``name`` is defined. A name kept importable from its old module
  "so old imports keep working" hides the real dependency and lets old paths live for ever.

Pure AST reading, no imports: a second or two.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CODE = ("ragrasp", "tasks", "flows")
CALLERS = (*CODE, "tests", "scripts")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _files(*tops: str) -> Iterator[Path]:
    for top in tops:
        if (ROOT / top).is_dir():
            yield from (p for p in sorted((ROOT / top).rglob("*.py")) if "__pycache__" not in p.parts)


@cache
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


@cache
def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in _files(*CODE)}


def _ours(name: str) -> str | None:
    """The module of ours that ``name`` (a module or ``module.attribute``) refers to, if any."""
    mods = _modules()
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


def _top_level(body: list[ast.stmt]) -> Iterator[ast.stmt]:
    """Module-level statements, also inside module-level if / try / with blocks (not functions or classes)."""
    for node in body:
        yield node
        if isinstance(node, ast.If | ast.With):
            yield from _top_level(node.body)
            yield from _top_level(getattr(node, "orelse", []))
        elif isinstance(node, ast.Try):
            yield from _top_level(node.body + node.orelse + node.finalbody)
            for handler in node.handlers:
                yield from _top_level(handler.body)


def _imports(path: Path, nodes) -> Iterator[tuple[int, str]]:
    """(line, imported module or module.attribute) for the import statements among ``nodes``."""
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in nodes:
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom) and node.module != "__future__":
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module or ""
            yield node.lineno, source
            for alias in node.names:
                yield node.lineno, f"{source}.{alias.name}"


def _edges(all_imports: bool) -> dict[str, dict[str, str]]:
    """module -> {imported module of ours: 'path:line'} (module-level imports, or every import)."""
    graph: dict[str, dict[str, str]] = {}
    for module, path in _modules().items():
        tree = _tree(path)
        nodes = ast.walk(tree) if all_imports else _top_level(tree.body)
        out = graph.setdefault(module, {})
        for line, name in _imports(path, nodes):
            target = _ours(name)
            if target is not None and target != module and not module.startswith(target + "."):
                out.setdefault(target, f"{path.relative_to(ROOT)}:{line}")
    return graph


def _cycle(graph: dict[str, dict[str, str]]) -> list[str] | None:
    """One cycle of ``graph`` (a list of nodes, first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, {})):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def _why(cycle: list[str], graph: dict[str, dict[str, str]]) -> list[str]:
    return [f"{a} -> {b} ({graph[a][b]})" for a, b in zip(cycle, cycle[1:])]


def _room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if parts[0] == "ragrasp" and len(parts) > 1 else parts[0]


def test_no_import_cycle_between_modules():
    graph = _edges(all_imports=False)
    cycle = _cycle(graph)
    assert cycle is None, _why(cycle, graph)


def test_no_back_edge_between_library_rooms():
    """Rooms of ragrasp as a graph over every import (lazy ones too): it must have no cycle."""
    rooms: dict[str, dict[str, str]] = {}
    for module, targets in _edges(all_imports=True).items():
        if not module.startswith("ragrasp.") or module.count(".") == 0:
            continue
        for target, where in targets.items():
            a, b = _room(module), _room(target)
            if target.startswith("ragrasp.") and a != b:
                rooms.setdefault(a, {}).setdefault(b, where)
    cycle = _cycle(rooms)
    assert cycle is None, _why(cycle, rooms)


@cache
def _defined(path: Path) -> frozenset[str]:
    """Names a module binds itself at module level (def, class, assignment), not by importing."""
    names: set[str] = set()
    for node in _top_level(_tree(path).body):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign):
            names.update(n.id for t in node.targets for n in ast.walk(t) if isinstance(n, ast.Name))
        elif isinstance(node, ast.AnnAssign | ast.AugAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return frozenset(names)


def _all(path: Path) -> list[str]:
    for node in _top_level(_tree(path).body):
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            try:
                return list(ast.literal_eval(node.value))
            except ValueError:  # a package's lazy_exports(...) result
                return []
    return []


def _plain_modules() -> dict[str, Path]:
    return {m: p for m, p in _modules().items() if p.name != "__init__.py"}


def test_no_module_lists_in_all_a_name_it_does_not_define():
    offenders = [f"{path.relative_to(ROOT)}: {sorted(set(_all(path)) - _defined(path))}"
                 for path in _plain_modules().values() if set(_all(path)) - _defined(path)]  # fmt: skip
    assert not offenders, offenders


def test_no_module_level_getattr_outside_package_inits():
    offenders = [str(path.relative_to(ROOT)) for path in _plain_modules().values()
                 if "__getattr__" in _defined(path)]  # fmt: skip
    assert not offenders, offenders


def test_every_lazy_package_export_points_at_the_defining_module():
    offenders = []
    for module, path in _modules().items():
        if path.name != "__init__.py":
            continue
        for node in _top_level(_tree(path).body):
            if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "_WHERE" for t in node.targets):
                for name, sub in ast.literal_eval(node.value).items():
                    defining = _modules().get(f"{module}.{sub}")
                    if defining is None or name not in _defined(defining):
                        offenders.append(f"{module}: {name!r} -> {sub} (not defined there)")
    assert not offenders, offenders


def test_every_caller_imports_a_name_from_the_module_that_defines_it():
    """``from ragrasp.models.training import load_model`` worked while training.py imported it; it must
    name ``ragrasp.models.checkpoints``. Package inits may export (lazily) what their modules define."""
    plain = _plain_modules()
    offenders = []
    for path in _files(*CALLERS):
        for node in ast.walk(_tree(path)):
            if not (isinstance(node, ast.ImportFrom) and node.level == 0 and node.module in plain):
                continue
            defined = _defined(plain[node.module])
            for alias in node.names:
                if alias.name not in defined and f"{node.module}.{alias.name}" not in _modules():
                    offenders.append(f"{path.relative_to(ROOT)}:{node.lineno}: {alias.name} from {node.module}")
    assert not offenders, offenders


@pytest.mark.parametrize("source, expect", [
    ("import a\n", None),
    ("from ragrasp.models.checkpoints import load_model\n__all__ = ['load_model']\n", "load_model"),
])  # fmt: skip
def test_the_all_check_sees_an_imported_name(tmp_path, source, expect):
    """The checks above read what they claim: an imported name listed in ``__all__`` is not 'defined'."""
    path = tmp_path / "m.py"
    path.write_text(source)
    missing = set(_all(path)) - _defined(path)
    assert missing == ({expect} if expect else set())


def test_the_cycle_finder_finds_a_back_edge():
    graph = {"a": {"b": "x:1"}, "b": {"c": "x:2"}, "c": {"a": "x:3"}, "d": {"a": "x:4"}}
    assert _cycle(graph) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b": ""}, "b": {}}) is None
