"""Every cached task of the pipeline, bound once to one storage root.

Why: the storage root decides where a task's result records and its locks live (`with_storage`),
and stage code used to repeat ``with_storage(task, prof.root)`` at every call site. A stage now
binds once, ``t = stage_tasks(prof.root)``, and calls ``t.evaluate_chunk.submit(...)``. The cache
*key* of a bound task is the one of the declared task (inputs + source + code scope + read
contents): binding changes only where records are kept, so two roots never see each other's records.

Only tasks declared with `cached_options` belong here: `with_storage` would give an uncached task
(a report, the ledger) a cache policy it was never meant to have. Uncached tasks are called directly.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Any

from tasks.common import _policy, with_storage
from tasks.dataset_import import validate_scene
from tasks.das import operating_points_task, train_selector_task, type_plans_task
from tasks.evaluation import evaluate_chunk, merge_results
from tasks.gai import (collect_scene_task, evaluate_samples_task, flywheel_data_task, gai_sample_task, index_task,
                       random_sample_task, train_completion_task)  # fmt: skip
from tasks.grasps import builtin_grasps
from tasks.learning import evaluate, train
from tasks.objects import build_objects
from tasks.perception import render_views
from tasks.synthesis import synthesize

__all__ = ["StageTasks", "stage_tasks"]


class _Bound:
    """Descriptor: the declared task moved to the owner's storage root (built on first use, then kept)."""

    def __init__(self, task: Any) -> None:
        if _policy(task) is None:
            raise TypeError(f"task {task.name!r} has no ragrasp cache policy; call it directly instead of binding it")
        self.task = task

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, obj: StageTasks | None, owner: type) -> Any:
        if obj is None:
            return self.task
        bound = obj.__dict__.get(self.name)
        if bound is None:
            bound = obj.__dict__[self.name] = with_storage(self.task, obj.root)
        return bound


class StageTasks:
    """The cached tasks, caching under ``root`` (``<root>/prefect-results``, ``<root>/prefect-locks``)."""

    build_objects = _Bound(build_objects)
    render_views = _Bound(render_views)
    builtin_grasps = _Bound(builtin_grasps)
    evaluate_chunk = _Bound(evaluate_chunk)
    merge_results = _Bound(merge_results)
    synthesize = _Bound(synthesize)
    validate_scene = _Bound(validate_scene)
    train = _Bound(train)
    evaluate_model = _Bound(evaluate)
    train_completion = _Bound(train_completion_task)
    collect_scene = _Bound(collect_scene_task)
    build_index = _Bound(index_task)
    flywheel_data = _Bound(flywheel_data_task)
    gai_sample = _Bound(gai_sample_task)
    random_sample = _Bound(random_sample_task)
    evaluate_samples = _Bound(evaluate_samples_task)
    train_selector = _Bound(train_selector_task)
    type_plans = _Bound(type_plans_task)
    operating_points = _Bound(operating_points_task)

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    def __repr__(self) -> str:
        return f"StageTasks({str(self.root)!r})"


@lru_cache(maxsize=8)
def stage_tasks(root: Path) -> StageTasks:
    """The bound tasks of ``root`` (one object per root per process, so each task is bound once)."""
    return StageTasks(Path(root))
