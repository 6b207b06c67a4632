"""Built-in grasp set task."""

from __future__ import annotations

from pathlib import Path

from prefect import task

from ragrasp.config import BuiltinGraspConfig
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.sim.grasp_set import GraspSet, save_grasp_set
from ragrasp.synthesis.heuristic import power_grasps
from tasks.common import SYNTHESIS, cached_options
from tasks.objects import object_set


@task(name="builtin-grasps", **cached_options(code=SYNTHESIS))
def builtin_grasps(objects_cfg: ObjectSetConfig, scene_ids: list[str], cfg: BuiltinGraspConfig, out_path: Path) -> Path:
    """Heuristic power grasps for `scene_ids`, written to one Parquet grasp file."""
    objects = object_set(objects_cfg)
    sets = [power_grasps(objects.by_scene_id(sid), cfg.per_scene, seed=cfg.seed + k) for k, sid in enumerate(scene_ids)]
    return save_grasp_set(GraspSet.concatenate(sets), out_path)
