"""Object-set tasks."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from prefect import task

from ragrasp.objects.config import ObjectSetConfig
from ragrasp.objects.library import ObjectSet, build_object_set
from ragrasp.objects.manifest import write_manifest
from tasks.common import OBJECTS, cached_options


@lru_cache(maxsize=4)
def object_set(cfg: ObjectSetConfig) -> ObjectSet:
    """Per-process memo: every task rebuilds the (deterministic) set from its config once."""
    return build_object_set(cfg)


@task(name="build-objects", **cached_options(code=OBJECTS))
def build_objects(cfg: ObjectSetConfig, manifest_path: Path) -> tuple[Path, list[str]]:
    """Normalise the object set and write its Parquet manifest; return it and the good scene ids."""
    objects = object_set(cfg)
    write_manifest(objects.manifest, manifest_path)
    return manifest_path, objects.scene_ids
