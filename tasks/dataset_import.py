"""Import-source tasks (``dataset: {source: import}``): import the peer files, judge each shard once."""

from __future__ import annotations

from pathlib import Path

from prefect import task
from prefect.artifacts import create_markdown_artifact

from ragrasp.dataset.source import import_source
from ragrasp.dataset.source import validate_scene as validate_scene_lib
from ragrasp.dataset.store import shard_dir
from ragrasp.dataset.verdicts import ShardVerdicts
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.sim.protocol import EvalProtocol
from tasks.common import SYNTHESIS, cached_options
from tasks.objects import object_set


@task(name="import-dataset", retries=0)
def import_task(dataset_cfg, objects_cfg: ObjectSetConfig, dataset_root: Path) -> list[str]:
    """Import the profile's peer files into its store (checked against its objects); the scene ids.
    Not cached: the import itself skips shards whose records are unchanged, and replaces changed ones."""
    report = import_source(dataset_cfg, objects_cfg, dataset_root)
    print(report.summary())
    return report.shards


def _shard_written(p: dict) -> list[Path]:
    return [shard_dir(p["dataset_root"], p["scene_id"])]


@task(name="validate-imported-scene", retries=1, **cached_options(code=SYNTHESIS, outputs=_shard_written))
def validate_scene(*, objects_cfg: ObjectSetConfig, scene_id: str, protocol: EvalProtocol,
                   dataset_root: Path) -> ShardVerdicts:  # fmt: skip
    """Our evaluator's verdict on every not yet judged grasp of one imported shard, written back into it."""
    return validate_scene_lib(object_set(objects_cfg).get, scene_id, dataset_root, protocol)


@task(name="report-import-validation")
def report_validation(verdicts: list[ShardVerdicts], title: str) -> dict:
    """Per-scene verdict counts as a Prefect artifact; the summary dict of the import stage."""
    rows = [f"| {v.scene_id} | {v.n_grasps} | {v.n_judged} | {v.n_success} |" for v in verdicts]
    key = "".join(c if c.isalnum() else "-" for c in title.lower()).strip("-")
    create_markdown_artifact(key=f"{key}-validation", markdown="\n".join(
        [f"# {title}", "", "| scene | imported | judged now | pass |", "|---|---|---|---|", *rows]))
    return {"scenes": len(verdicts), "scenes_with_grasp": sum(1 for v in verdicts if v.n_success > 0),
            "judged": sum(v.n_judged for v in verdicts), "validated": sum(v.n_success for v in verdicts)}  # fmt: skip
