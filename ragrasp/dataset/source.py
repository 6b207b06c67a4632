"""A profile's ``dataset: {source: import}``: the peer files imported into the run's own store.

Why a module of its own: the pipeline's import step is one library call (`import_source`) that a
thin Prefect task wraps; validation by our evaluator then runs per shard (`validate_scene`,
fanned out like Stage 0), so the imported store ends up holding what a Stage 0 store holds
(validated grasps, evaluator failures as rejected attempts, the manifest's counts) and no later
stage needs a special case.

Re-runs: the import leaves a complete shard alone when its records are the ones the source still
gives (keeping the verdicts written into it) and replaces it when the source changed.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

from ragrasp.dataset.importers import ImportReport, import_dataset
from ragrasp.dataset.verdicts import ShardVerdicts, evaluate_store
from ragrasp.objects.config import ObjectSetConfig

__all__ = ["import_source", "validate_scene"]


def import_source(dataset_cfg, objects_cfg: ObjectSetConfig, dataset_root: str | os.PathLike) -> ImportReport:
    """Import ``dataset_cfg.path`` (a profile's `DatasetConfig` with source 'import') into
    `dataset_root`, every (object id, scale) checked against `objects_cfg` before anything is written.
    The manifests and the description are left to the stage's manifest task, after validation (they
    would be rewritten then anyway, and the description names the profile's dataset config)."""
    return import_dataset(dataset_cfg.format, Path(dataset_cfg.path), dataset_root, type_id=dataset_cfg.type,
                          clip=dataset_cfg.clip, objects=objects_cfg, replace_changed=True,
                          update_manifest=False)  # fmt: skip


def validate_scene(lookup, scene_id: str, dataset_root: str | os.PathLike, protocol=None) -> ShardVerdicts:
    """Judge every grasp of one imported shard not yet judged; verdicts written back (`evaluate_store`)."""
    report = evaluate_store(dataset_root, lookup, protocol, scene_ids=[scene_id], workers=1, update_manifest=False)
    return replace(report.shards[0], results=None)  # the verdicts live in the shard; the summary travels
