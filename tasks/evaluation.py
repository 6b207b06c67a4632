"""Evaluation tasks: chunked physics tests (cached per chunk, so a crash resumes), merge, report."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from prefect import task
from prefect.artifacts import create_markdown_artifact, create_table_artifact

from ragrasp.atomic import write_parquet
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.sim.evaluator import evaluate_grasp_set
from ragrasp.sim.grasp_set import load_grasp_set
from ragrasp.sim.metrics import aggregate, per_scene
from ragrasp.sim.protocol import EvalProtocol
from ragrasp.sim.report import metrics_markdown
from tasks.common import EVALUATION, cached_options
from tasks.objects import object_set


@task(name="count-grasps")
def count_grasps(grasp_path: Path) -> int:
    return len(load_grasp_set(grasp_path))


@task(name="evaluate-chunk", retries=1, **cached_options(code=EVALUATION, reads=("grasp_path",)))
def evaluate_chunk(grasp_path: Path, start: int, stop: int, objects_cfg: ObjectSetConfig,
                   protocol: EvalProtocol, out_path: Path) -> Path:  # fmt: skip
    """Evaluate records [start, stop) of a grasp file on one core; write their results."""
    grasps = load_grasp_set(grasp_path).subset(np.arange(start, stop))
    results = evaluate_grasp_set(grasps, object_set(objects_cfg).get, protocol, workers=1)
    return write_parquet(results, out_path)


@task(name="merge-results", **cached_options(code=EVALUATION, reads=("chunk_paths",)))
def merge_results(chunk_paths: list[Path], out_path: Path) -> Path:
    tables = [pq.read_table(p) for p in chunk_paths]
    merged = pa.concat_tables(tables).replace_schema_metadata(tables[0].schema.metadata)
    return write_parquet(merged, out_path)


@task(name="report-metrics")
def report_metrics(results_path: Path, title: str) -> dict:
    """Aggregate metrics as a Prefect table artifact + markdown summary; returns the aggregate."""
    results = pq.read_table(results_path)
    agg = aggregate(results)
    key = "".join(c if c.isalnum() else "-" for c in title.lower()).strip("-")
    create_table_artifact(key=f"{key}-metrics", table=[{"metric": k, "value": v} for k, v in agg.items()],
                          description=f"{title}: aggregate grasp metrics ({results_path})")  # fmt: skip
    create_markdown_artifact(key=f"{key}-summary", markdown=metrics_markdown(title, agg, per_scene(results)),
                             description=f"{title}: summary")  # fmt: skip
    return agg
