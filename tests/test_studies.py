"""The house rules the layout promises: studies import the library and are never imported by it,
every study is a command, and no module is a door that only re-exports another one."""

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STUDIES = sorted(p.stem for p in (ROOT / "ragrasp" / "studies").glob("*.py") if p.stem != "__init__")


def _modules(*tops: str):
    for top in tops:
        for path in sorted((ROOT / top).rglob("*.py")):
            if "__pycache__" not in path.parts:
                yield path, ast.parse(path.read_text(), filename=str(path))


def _imported(tree: ast.AST) -> set[str]:
    names = set()
    for node in ast.walk(tree):  # also imports inside functions (the CLIs import lazily)
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return names


def test_no_library_pipeline_or_benchmark_module_imports_a_study():
    offenders = [f"{path.relative_to(ROOT)} imports {name}"
                 for path, tree in _modules("ragrasp", "flows", "tasks") if "studies" not in path.parts
                 for name in sorted(_imported(tree)) if name == "ragrasp.studies" or name.startswith("ragrasp.studies.")]  # fmt: skip
    assert not offenders, offenders


def test_no_module_only_re_exports_another():
    """A module whose body (after its docstring) is nothing but imports from one other module and an
    ``__all__`` is an old import path kept alive: callers must import from the defining module."""
    doors = []
    for path, tree in _modules("ragrasp", "flows", "tasks"):
        body = tree.body[1:] if tree.body and isinstance(tree.body[0], ast.Expr) else tree.body
        imports = [n for n in body if isinstance(n, (ast.Import, ast.ImportFrom))
                   and not (isinstance(n, ast.ImportFrom) and n.module == "__future__")]  # fmt: skip
        rest = [n for n in body if n not in imports and not (isinstance(n, ast.ImportFrom) and n.module == "__future__")
                and not (isinstance(n, ast.Assign) and [getattr(t, "id", "") for t in n.targets] == ["__all__"])]  # fmt: skip
        sources = {n.module if isinstance(n, ast.ImportFrom) else n.names[0].name for n in imports}
        if imports and not rest and len(sources) == 1:
            doors.append(f"{path.relative_to(ROOT)} only re-exports {sources.pop()}")
    assert not doors, doors


@pytest.mark.parametrize("name", STUDIES)
def test_every_study_is_a_command_with_help(name, capsys):
    module = importlib.import_module(f"ragrasp.studies.{name}")
    if name == "das_synthetic":  # the synthetic ledger generator is the experiment's data, not a command
        assert not hasattr(module, "main")
        return
    with pytest.raises(SystemExit) as exc:
        module.main(["--help"])
    assert exc.value.code == 0 and "usage:" in capsys.readouterr().out
