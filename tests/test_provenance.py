"""Scoped code versions: an edit invalidates exactly the caches of the stages that depend on it."""

import shutil
from pathlib import Path

import pytest

import ragrasp
from ragrasp.provenance import code_units, code_version

PACKAGE = Path(ragrasp.__file__).resolve().parent
SYNTH = ("synthesis", "sim", "hand", "objects", "dataset", "perception")


@pytest.fixture
def package_copy(tmp_path):
    """A throwaway copy of the ragrasp sources to edit."""
    dst = tmp_path / "ragrasp"
    shutil.copytree(PACKAGE, dst, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def test_models_edit_changes_models_scope_only(package_copy):
    before = {s: code_version(*s, package=package_copy) for s in [SYNTH, (*SYNTH, "models"), ()]}
    model_file = sorted((package_copy / "models").glob("*.py"))[-1]
    model_file.write_text(model_file.read_text() + "\n# edited\n")
    after = {s: code_version(*s, package=package_copy) for s in before}
    assert after[SYNTH] == before[SYNTH]
    assert after[(*SYNTH, "models")] != before[(*SYNTH, "models")]
    assert after[()] != before[()]  # the unscoped version still covers everything


@pytest.mark.parametrize("edited", ["sim/metrics.py", "errors.py", "config.py"])
def test_shared_or_imported_edit_changes_synthesis_scope(package_copy, edited):
    before = code_version(*SYNTH, package=package_copy)
    path = package_copy / edited
    path.write_text(path.read_text() + "\n# edited\n")
    assert code_version(*SYNTH, package=package_copy) != before


def test_profile_edit_changes_no_scope(package_copy):
    """Profile values reach tasks as inputs (part of every key), so the YAML files are not code."""
    before = {s: code_version(*s, package=package_copy) for s in [SYNTH, (*SYNTH, "models", "gai", "das")]}
    path = package_copy / "profiles" / "gai.yaml"
    path.write_text(path.read_text() + "\n# edited\n")
    assert {s: code_version(*s, package=package_copy) for s in before} == before
    assert not any(p.parent.name == "profiles" and p.suffix == ".yaml" for p in
                   (package_copy / u for u in code_units(*SYNTH, package=package_copy)))


def test_no_task_module_loads_a_profile():
    """The premise of leaving profiles out of code versions: tasks get config objects, never a profile."""
    import ast

    tasks_dir = PACKAGE.parent / "tasks"
    for path in tasks_dir.glob("*.py"):
        names = {a.name for node in ast.walk(ast.parse(path.read_text())) if isinstance(node, ast.ImportFrom)
                 for a in node.names}  # fmt: skip
        assert not names & {"load_profile", "Profile"}, path


def test_imports_are_followed(package_copy):
    """A scope covers what its packages import, module by module: Stage 0 reaches `config`, which
    imports two small torch-free settings modules (`gai/config.py`, `models/train_settings.py`), but
    not the model code itself; a new import of model code pulls that file in."""
    units = code_units("synthesis", package=package_copy)
    assert {"synthesis", "sim", "hand", "objects", "dataset", "errors", "atomic"} <= set(units)
    assert "bench" not in units and "das" not in units

    def edit_changes_synthesis_scope(rel: str) -> bool:
        before = code_version("synthesis", package=package_copy)
        path = package_copy / rel
        path.write_text(path.read_text() + "\n# edited\n")
        return code_version("synthesis", package=package_copy) != before

    # config imports the profile lookup (ragrasp/profiles/__init__.py), never the profile files: an
    # edited setting re-runs only the tasks that receive it
    assert not edit_changes_synthesis_scope("profiles/tiny.yaml")

    assert not edit_changes_synthesis_scope("models/training.py")
    assert not edit_changes_synthesis_scope("gai/sampler.py")
    assert edit_changes_synthesis_scope("models/train_settings.py")  # config.py imports it
    (package_copy / "synthesis" / "extra.py").write_text("from ragrasp.models import training\n")
    assert edit_changes_synthesis_scope("models/training.py")


def test_unknown_unit_is_an_error():
    with pytest.raises(ValueError, match="no sub-package or module 'synthesys'"):
        code_version("synthesys")


def test_task_scopes_survive_with_storage(tmp_path):
    from tasks.common import LEARNING, SYNTHESIS, code_scope, with_storage
    from tasks.learning import train
    from tasks.synthesis import synthesize

    assert code_scope(synthesize) == SYNTHESIS and code_scope(train) == LEARNING
    moved = with_storage(synthesize, tmp_path)
    assert code_scope(moved) == SYNTHESIS
    assert moved.cache_policy.lock_manager.lock_files_directory == (tmp_path / "prefect-locks").resolve()


def _tiny_package(root: Path) -> Path:
    """A minimal ragrasp-shaped source tree with fixed contents (the BASE units plus one sub-package)."""
    files = {
        "__init__.py": "", "config.py": "X = 1\n", "errors.py": "", "atomic.py": "", "validation.py": "",
        "profiles/tiny.yaml": "name: tiny\n", "sim/__init__.py": "", "sim/run.py": "from ragrasp import errors\n",
    }  # fmt: skip
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return root


def test_code_version_known_answer_and_what_it_ignores(tmp_path):
    """The exact version of a fixed tree: sha256 over (relative posix path, bytes) of each file in sorted
    order, first 16 hex digits (checked by hand with hashlib). It is the cache-key format: a change here
    invalidates every cache, so it must be deliberate. It depends on file contents and relative paths
    only, not on where the tree lives, its mtimes, bytecode or non-source files."""
    pkg = _tiny_package(tmp_path / "a" / "ragrasp")
    assert code_version(package=pkg) == "d3990a222f297e60"
    bare = _tiny_package(tmp_path / "c" / "ragrasp")
    (bare / "profiles" / "tiny.yaml").unlink()
    # sim + BASE is the whole tree but the profile YAML (profile values are task inputs, not code)
    assert code_version("sim", package=pkg) == code_version(package=bare) != code_version(package=pkg)
    elsewhere = _tiny_package(tmp_path / "b" / "deeper" / "ragrasp")
    assert code_version(package=elsewhere) == code_version(package=pkg)
    (pkg / "sim" / "__pycache__").mkdir()
    (pkg / "sim" / "__pycache__" / "run.cpython-313.pyc").write_bytes(b"\0junk")
    (pkg / "notes.txt").write_text("not source\n")
    assert code_version(package=pkg) == "d3990a222f297e60"
    (pkg / "sim" / "run.py").rename(pkg / "sim" / "walk.py")  # same bytes, another module name
    assert code_version(package=pkg) != "d3990a222f297e60"


def test_installed_code_version_equals_a_copy_of_the_sources(package_copy):
    """The memoised version of the installed package is the version of its sources: a fresh copy
    hashes the same (a cache key must not depend on the checkout's location), and edits show."""
    assert len(code_version()) == 16 and int(code_version(), 16) >= 0
    assert code_version(package=package_copy) == code_version()
    assert code_version(*SYNTH, package=package_copy) == code_version(*SYNTH)
    (package_copy / "cli.py").write_text((package_copy / "cli.py").read_text() + "\n# edited\n")
    assert code_version(package=package_copy) != code_version()
