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


@pytest.mark.parametrize("edited", ["sim/metrics.py", "errors.py", "profiles/tiny.yaml", "config.py"])
def test_shared_or_imported_edit_changes_synthesis_scope(package_copy, edited):
    before = code_version(*SYNTH, package=package_copy)
    path = package_copy / edited
    path.write_text(path.read_text() + "\n# edited\n")
    assert code_version(*SYNTH, package=package_copy) != before


def test_imports_are_followed(package_copy):
    """A scope that names only `objects` still covers what objects imports (validation, errors)."""
    units = code_units("synthesis", package=package_copy)
    assert {"synthesis", "sim", "hand", "objects", "dataset", "errors", "atomic", "profiles"} <= set(units)
    assert "models" not in units and "bench" not in units
    # a new import from synthesis into models pulls models into the synthesis scope
    (package_copy / "synthesis" / "extra.py").write_text("from ragrasp.models import training\n")
    assert "models" in code_units("synthesis", package=package_copy)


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
