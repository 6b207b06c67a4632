"""Task wiring without a server: storage bound once per root, keyword/config-section task inputs and
their cache keys (stable for equal inputs, different for any changed input)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from tasks.bound import StageTasks, stage_tasks
from tasks.common import code_scope


def test_stage_tasks_bind_every_cached_task_to_one_root(tmp_path):
    t = stage_tasks(tmp_path / "a")
    assert stage_tasks(tmp_path / "a") is t  # one binding per root per process
    assert t.evaluate_chunk is t.evaluate_chunk  # each task bound once, then reused
    other = stage_tasks(tmp_path / "b")
    names = [n for n, v in vars(StageTasks).items() if hasattr(v, "task")]
    assert len(names) >= 16
    for name in names:
        declared, bound, moved = getattr(StageTasks, name), getattr(t, name), getattr(other, name)
        assert bound.cache_policy.results_dir == tmp_path / "a" / "prefect-results", name
        assert bound.cache_policy.lock_manager.lock_files_directory == (tmp_path / "a" / "prefect-locks").resolve()
        assert Path(bound.result_storage) == tmp_path / "a" / "prefect-results"
        assert moved.cache_policy.results_dir == tmp_path / "b" / "prefect-results"
        # the declared scope (code units, content-keyed reads, declared outputs) survives the binding
        assert code_scope(bound) == code_scope(declared) and bound.cache_policy.reads == declared.cache_policy.reads
        assert bound.cache_policy.outputs is declared.cache_policy.outputs
        assert bound.fn is declared.fn and bound.name == declared.name


def test_uncached_tasks_cannot_be_bound():
    from tasks.bound import _Bound
    from tasks.gai import ledger_task

    with pytest.raises(TypeError, match="stage1-ledger.*no ragrasp cache policy"):
        _Bound(ledger_task)


def _key(task, **inputs) -> str:
    """The cache key the task's policy computes for these inputs (what Prefect looks up)."""
    return task.cache_policy.compute_key(SimpleNamespace(task=task), inputs, {})


def test_bound_tasks_keep_the_declared_cache_key(tmp_path, tiny_profile_yaml):
    from ragrasp.config import load_profile

    prof = load_profile(tiny_profile_yaml)
    inputs = dict(cfg=prof.objects, manifest_path=tmp_path / "m.parquet")
    declared = _key(StageTasks.build_objects, **inputs)
    assert _key(stage_tasks(tmp_path / "x").build_objects, **inputs) == declared  # where records live: not the key
    assert _key(StageTasks.build_objects, **{**inputs, "manifest_path": tmp_path / "n.parquet"}) != declared
