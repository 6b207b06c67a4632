"""Stage 0 tasks: one synthesis task per object x scale (cached, resumable), manifest + description, yield report."""

from __future__ import annotations

from pathlib import Path

from prefect import task
from prefect.artifacts import create_markdown_artifact, create_table_artifact

from ragrasp.config import SynthesisStageConfig
from ragrasp.dataset.describe import generator_info, write_description
from ragrasp.dataset.store import shard_dir, write_shard
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.sim.protocol import EvalProtocol
from ragrasp.synthesis.shard import result_to_shard
from ragrasp.synthesis.synthesizer import synthesize_scene
from ragrasp.synthesis.templates import DEFAULT_TYPES
from ragrasp.synthesis.yield_report import SceneYield, scene_yield, yield_markdown, yield_rows
from tasks.common import SYNTHESIS, cached_options
from tasks.objects import object_set


def _shard_written(p: dict) -> list[Path]:
    return [shard_dir(p["dataset_root"], p["scene_id"])]


@task(name="synthesize-scene", retries=1, **cached_options(code=SYNTHESIS, outputs=_shard_written))
def synthesize(*, objects_cfg: ObjectSetConfig, scene_id: str, cfg: SynthesisStageConfig, protocol: EvalProtocol,
               dataset_root: Path) -> SceneYield:  # fmt: skip
    """Synthesize + validate typed grasps for one scene and store them as its 'synth' shard."""
    asset = object_set(objects_cfg).by_scene_id(scene_id)
    result = synthesize_scene(asset, cfg.types or DEFAULT_TYPES, cfg.n_inits, seed=cfg.seed, protocol=protocol,
                              config=cfg.synthesizer)
    write_shard(dataset_root, result_to_shard(result, asset), overwrite=True)
    return scene_yield(result)


@task(name="build-dataset-manifest")
def manifest(dataset_root: Path, stage: str, config: object = None, profile: str | None = None) -> Path:
    """The store's manifests, then its description + card (``meta/info.json``, ``README.md``), naming the
    stage and config that wrote it ('stage0', 'import:<format>', 'dsucc')."""
    write_description(dataset_root, generator_info(stage, config, profile=profile))
    return dataset_root / "manifest.parquet"


@task(name="report-yield")
def report_yield(yields: list[SceneYield], title: str) -> dict:
    """Per-type yield table (attempts, passed per stage, validated) as Prefect artifacts."""
    rows = yield_rows(yields)
    key = "".join(c if c.isalnum() else "-" for c in title.lower()).strip("-")
    create_table_artifact(key=f"{key}-yield", table=rows, description=f"{title}: per-type synthesis yield")
    create_markdown_artifact(key=f"{key}-yield-summary", markdown=yield_markdown(title, yields))
    return {"scenes": len(yields), "scenes_with_grasp": sum(1 for y in yields if y.validated_total > 0),
            "validated": sum(y.validated_total for y in yields)}  # fmt: skip
