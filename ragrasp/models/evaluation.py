"""Evaluating a grasp model on held-out objects, per grasp type, in the paper's table shapes.

`evaluate_model` samples the model into its own store (`ragrasp.models.sampling.sample_to_store`,
source ``model``), runs the foundation evaluator (`ragrasp.sim.evaluate_grasp_set`) on every kept
grasp, writes the verdicts back into those shards (so they can serve as RAGrasp's D^succ), and
aggregates per grasp type with `ragrasp.sim.metrics.aggregate`:

* GSR -- successful / evaluated grasps;  OSR -- scenes (object x scale) with >= 1 success;
* PD, SPD, CDC -- means over all evaluated grasps (failures included), reported in mm;
* D -- PC1 explained-variance ratio of the pooled grasp features (lower = more diverse).

Outputs in ``out_dir``: ``<method>_grasps.parquet`` (one row per grasp: the evaluator's columns
plus ``type_id``), ``<method>_per_type.parquet`` (one row per type and a pooled ``all`` row) and
``<method>.md``. `write_table3` puts several methods side by side like the paper's Table 3
(rows = methods; "Avg. Success" = mean of the per-type GSRs, then one column per type) and adds a
Table-2-shaped summary (GSR, OSR, CDC, PD, SPD, D).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from ragrasp.atomic import write_parquet, write_text
from ragrasp.dataset.schema import type_name
from ragrasp.dataset.shard import with_evaluation
from ragrasp.dataset.store import read_shard, write_shard
from ragrasp.models.sampling import Mode, sample_to_store
from ragrasp.sim.grasp_set import GraspSet
from ragrasp.sim.metrics import aggregate

__all__ = [
    "PER_TYPE_COLUMNS",
    "ModelEvaluation",
    "evaluate_model",
    "evaluate_store",
    "per_type_table",
    "table3",
    "table3_markdown",
    "write_table3",
]

#: Columns of a per-type table (rates are fractions in [0, 1], distances in mm).
PER_TYPE_COLUMNS = ("method", "type_id", "type_name", "n_grasps", "n_scenes", "gsr", "osr", "pd_mm", "spd_mm",
                    "cdc_mm", "diversity")  # fmt: skip
ALL_TYPES = -1


@dataclass
class ModelEvaluation:
    method: str
    per_type: pa.Table
    results: pa.Table
    per_type_path: Path
    results_path: Path
    markdown_path: Path
    samples_root: Path


def _lookup(objects) -> Callable[[str, float], Any]:
    """An ObjectSet's ``get``, or the lookup callable itself."""
    return objects.get if hasattr(objects, "by_scene_id") else objects


def evaluate_store(
    samples_root: str | os.PathLike,
    scene_ids: Iterable[str],
    objects,
    *,
    protocol=None,
    workers: int = 2,
    write_back: bool = True,
) -> pa.Table:
    """Evaluate every grasp of the given shards of ``samples_root``; per-grasp table (+ ``type_id``).

    objects: an ObjectSet (``.get(object_id, scale)``) or a lookup callable. With ``write_back`` the
    verdicts and metrics are stored into the shards (overwrite)."""
    from ragrasp.sim.evaluator import evaluate_grasp_set

    lookup = _lookup(objects)
    shards = [read_shard(samples_root, sid) for sid in scene_ids]
    shards = [s for s in shards if len(s)]
    if not shards:
        raise ValueError(f"no grasps to evaluate in {samples_root}")
    sets = [s.to_grasp_set() for s in shards]
    grasps = GraspSet.concatenate(sets)
    grasps.record_ids = np.asarray([f"{s.scene_id}#{r}" for s in shards for r in s.record_id])
    table = evaluate_grasp_set(grasps, lookup, protocol, workers=workers)
    type_ids = np.concatenate([s.type_id for s in shards]).astype(np.int64)
    table = table.append_column("type_id", pa.array(type_ids, pa.int64()))
    if write_back:
        start = 0
        for s in shards:
            part = table.slice(start, len(s)).drop_columns(["record_id"])
            part = part.append_column("record_id", pa.array(s.record_id))
            write_shard(samples_root, with_evaluation(s, part), overwrite=True)
            start += len(s)
    return table


def per_type_table(results: pa.Table, method: str = "") -> pa.Table:
    """One row per grasp type present in ``results`` (needs a ``type_id`` column) plus a pooled
    ``all`` row (type_id -1): n_grasps, n_scenes, GSR, OSR, PD / SPD / CDC [mm], D."""
    tids = results.column("type_id").to_numpy(zero_copy_only=False)
    rows = []
    for tid in [*sorted(set(tids.tolist())), ALL_TYPES]:
        sub = results if tid == ALL_TYPES else results.filter(pc.equal(results.column("type_id"), tid))
        agg = aggregate(sub)
        rows.append({
            "method": method, "type_id": int(tid), "type_name": "all" if tid == ALL_TYPES else type_name(tid),
            "n_grasps": int(agg["n_grasps"]), "n_scenes": int(agg["n_scenes"]), "gsr": agg["gsr"], "osr": agg["osr"],
            "pd_mm": 1000 * agg["mean_pd"], "spd_mm": 1000 * agg["mean_spd"], "cdc_mm": 1000 * agg["mean_cdc"],
            "diversity": agg["diversity"],
        })  # fmt: skip
    return pa.Table.from_pylist(rows)


def _fmt(x: float, pct: bool = False) -> str:
    if x is None or not np.isfinite(x):
        return "–"
    return f"{100 * x:.1f}" if pct else f"{x:.2f}"


def model_markdown(per_type: pa.Table, title: str) -> str:
    lines = [f"# {title}", "", "| type | grasps | scenes | GSR % | OSR % | PD mm | SPD mm | CDC mm | D % |",
             "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in per_type.to_pylist():
        name = "**all (pooled)**" if r["type_id"] == ALL_TYPES else f"{r['type_id']} {r['type_name']}"
        lines.append(f"| {name} | {r['n_grasps']} | {r['n_scenes']} | {_fmt(r['gsr'], True)} | {_fmt(r['osr'], True)} | "
                     f"{_fmt(r['pd_mm'])} | {_fmt(r['spd_mm'])} | {_fmt(r['cdc_mm'])} | {_fmt(r['diversity'], True)} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def evaluate_model(
    model,
    scene_ids: Iterable[str],
    objects,
    pointcloud_root: str | os.PathLike | None,
    out_dir: str | os.PathLike,
    *,
    method: str | None = None,
    type_ids: Iterable[int] | Mapping[str, Iterable[int]] = (1,),
    n: int = 100,
    keep: int = 10,
    mode: Mode = "base",
    seed: int = 0,
    protocol=None,
    workers: int = 2,
    samples_root: str | os.PathLike | None = None,
    overwrite: bool = False,
    views_for=None,
    batch_objects: int = 8,
) -> ModelEvaluation:
    """Sample ``model`` (a model or a checkpoint path) on held-out ``scene_ids``, evaluate, tabulate.

    The samples go to ``samples_root`` (default ``<out_dir>/samples_<method>``, a dataset root of
    ``model`` shards). ``method`` defaults to the model kind ("nflow" / "diffusion").
    """
    from ragrasp.models.sampling import resolve_model

    net, n_pts, _ = resolve_model(model)
    method = method or net.cfg.kind
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    samples_root = Path(samples_root) if samples_root is not None else out_dir / f"samples_{method}"
    scene_ids = list(dict.fromkeys(scene_ids))
    sample_to_store(net, scene_ids, samples_root, pointcloud_root, type_ids=type_ids, n=n, keep=keep, mode=mode,
                    seed=seed, n_points=n_pts, overwrite=overwrite, views_for=views_for, batch_objects=batch_objects)  # fmt: skip
    results = evaluate_store(samples_root, scene_ids, objects, protocol=protocol, workers=workers)
    per_type = per_type_table(results, method)
    results_path = write_parquet(results, out_dir / f"{method}_grasps.parquet")
    per_type_path = write_parquet(per_type, out_dir / f"{method}_per_type.parquet")
    md = model_markdown(per_type, f"{method} ({mode}) on {len(scene_ids)} held-out scenes, top {keep} of {n}")
    markdown_path = write_text(md, out_dir / f"{method}.md")
    return ModelEvaluation(method, per_type, results, per_type_path, results_path, markdown_path, samples_root)


def table3(per_method: Mapping[str, pa.Table]) -> pa.Table:
    """Wide table like the paper's Table 3: one row per method, ``avg_success`` (mean of the
    per-type GSRs, in %) and one column per grasp type (GSR %, named like the paper: 'Large Diameter')."""
    types: dict[int, str] = {}
    for t in per_method.values():
        for r in t.to_pylist():
            if r["type_id"] != ALL_TYPES:
                types[r["type_id"]] = r["type_name"]
    order = sorted(types)
    rows = []
    for method, t in per_method.items():
        gsr = {r["type_id"]: r["gsr"] for r in t.to_pylist()}
        vals = [100 * gsr[k] if k in gsr and gsr[k] is not None else float("nan") for k in order]
        finite = [v for v in vals if np.isfinite(v)]
        row = {"method": method, "avg_success": float(np.mean(finite)) if finite else float("nan")}
        row.update({types[k].replace("_", " "): v for k, v in zip(order, vals)})
        rows.append(row)
    return pa.Table.from_pylist(rows)


def table3_markdown(per_method: Mapping[str, pa.Table], title: str = "Grasp success rate per type (%)") -> str:
    """Markdown: the Table-3 block (Method | Avg. Success↑ | types...) and a GSR/OSR/CDC/PD/SPD/D summary."""
    wide = table3(per_method)
    cols = wide.column_names
    head = ["Method", "Avg. Success↑"] + cols[2:]
    lines = [f"## {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in wide.to_pylist():
        lines.append("| " + " | ".join([r["method"]] + [_fmt(r[c] / 100, True) for c in cols[1:]]) + " |")
    lines += ["", "## Pooled over types", "", "| Method | GSR↑ | OSR↑ | CDC↓ mm | PD↓ mm | SPD↓ mm | D↓ % | grasps |",
              "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for method, t in per_method.items():
        r = next(x for x in t.to_pylist() if x["type_id"] == ALL_TYPES)
        lines.append(f"| {method} | {_fmt(r['gsr'], True)} | {_fmt(r['osr'], True)} | {_fmt(r['cdc_mm'])} | "
                     f"{_fmt(r['pd_mm'])} | {_fmt(r['spd_mm'])} | {_fmt(r['diversity'], True)} | {r['n_grasps']} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def write_table3(per_method: Mapping[str, pa.Table], out_dir: str | os.PathLike, name: str = "table3") -> tuple[Path, Path]:
    """``<name>.parquet`` (the wide table) and ``<name>.md`` in ``out_dir``."""
    out_dir = Path(out_dir)
    pq_path = write_parquet(table3(per_method), out_dir / f"{name}.parquet")
    md_path = write_text(table3_markdown(per_method), out_dir / f"{name}.md")
    return pq_path, md_path


def build_heuristic_fixture(
    objects,
    dataset_root: str | os.PathLike,
    pointcloud_root: str | os.PathLike,
    *,
    per_scene: int = 16,
    seed: int = 0,
    type_id: int = 1,
    n_views: int = 4,
    workers: int = 2,
    backend: str = "auto",
    protocol=None,
) -> pa.Table:
    """A small *real* training fixture until the Stage-0 synthesizer exists: for every asset of
    ``objects``, render its partial views (perception store), make ``per_scene`` heuristic power
    grasps (`ragrasp.synthesis.heuristic.power_grasps`), evaluate them, and store all of them with
    their verdicts as source ``synth`` (type ``type_id``, Large_Diameter by default; the heuristic
    has no taxonomy). Only the evaluator-valid ones are training data. Returns per-scene counts."""
    from ragrasp.dataset.shard import make_shard
    from ragrasp.perception.store import ensure_views
    from ragrasp.sim.evaluator import evaluate_grasp_set
    from ragrasp.synthesis.heuristic import power_grasps

    assets = list(objects)
    sets = []
    for k, asset in enumerate(assets):
        ensure_views(pointcloud_root, asset, n_views=n_views, seed=seed, backend=backend)
        sets.append(power_grasps(asset, per_scene, seed=seed * 1000 + k))
    res = evaluate_grasp_set(GraspSet.concatenate(sets), lookup_from_assets(assets), protocol, workers=workers)
    rows, start = [], 0
    for asset, gs in zip(assets, sets):
        part = res.slice(start, len(gs))
        start += len(gs)
        shard = make_shard(asset.object_id, asset.scale, gs.pregrasp, gs.grasp, gs.squeeze, type_id, source="synth",
                           record_id=gs.record_ids, evaluation=part, attrs={"fixture": "heuristic", "seed": seed})  # fmt: skip
        write_shard(dataset_root, shard, overwrite=True)
        rows.append({"scene_id": asset.scene_id, "n_grasps": len(shard), "n_valid": int(shard.valid_mask().sum())})
    return pa.Table.from_pylist(rows)


def lookup_from_assets(assets):
    from ragrasp.sim.evaluator import lookup_from

    return lookup_from(assets)
