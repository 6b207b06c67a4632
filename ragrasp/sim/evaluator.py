"""Evaluating a grasp set: contact metrics + the physics test, per grasp, on N worker processes.

Grasps are grouped by scene (object x scale) so each worker compiles a scene once per chunk;
chunks are dealt round-robin by size. Results are one row per grasp, in input order, as a
pyarrow Table (Parquet-ready, readable without ragrasp). An optional `progress` callback hears how
many grasps finished (per grasp in-process, per chunk from workers); it never changes the results.
"""

from __future__ import annotations

import hashlib
import multiprocessing as mp
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import asdict

import numpy as np
import pyarrow as pa

from ragrasp.errors import UnknownObjectError
from ragrasp.hand.constants import POSE_DIM
from ragrasp.objects.asset import ObjectAsset
from ragrasp.sim.contact_metrics import contact_metrics
from ragrasp.sim.grasp_set import GraspSet
from ragrasp.sim.protocol import EvalProtocol
from ragrasp.sim.rollout import simulate_grasp
from ragrasp.sim.scene import GraspScene

ObjectLookup = Callable[[str, float], ObjectAsset]
#: Called with the number of grasps that just finished (the counts sum to the set's size).
Progress = Callable[[int], None]

RESULT_COLUMNS = ("record_id", "object_id", "scale", "scene_id", "success", "fail_stage", "delta_pos",
                  "delta_angle", "max_delta_pos", "pd", "spd", "contact_num", "contact_dist", "cdc", "steps")  # fmt: skip


def lookup_from(assets: Iterable[ObjectAsset]) -> ObjectLookup:
    """An ObjectLookup over a list of assets, raising UnknownObjectError with the valid menu."""
    by_key = {(a.object_id, round(a.scale, 6)): a for a in assets}

    def get(object_id: str, scale: float) -> ObjectAsset:
        try:
            return by_key[(object_id, round(float(scale), 6))]
        except KeyError:
            menu = sorted({f"{o}@{s:g}" for o, s in by_key})[:8]
            raise UnknownObjectError(f"unknown object {object_id!r} at scale {scale:g}; known e.g. {menu}") from None

    return get


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A process pool for evaluation; spawn, because callers (Prefect, torch) run threads."""
    return ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))


_MAX_SCENES = 16
_LOCAL = threading.local()


def _scene_for(asset: ObjectAsset, protocol: EvalProtocol) -> GraspScene:
    """A per-thread LRU of compiled scenes: a worker compiles each scene once across chunks.

    Per *thread*, not per process: a GraspScene owns one MjData, and two threads stepping the same
    MjData (two evaluation tasks under a thread-pool task runner) crash MuJoCo."""
    scenes: OrderedDict[tuple[str, str, str], GraspScene] = getattr(_LOCAL, "scenes", None) or OrderedDict()
    _LOCAL.scenes = scenes
    geometry = hashlib.sha1(b"".join(np.ascontiguousarray(p.vertices).tobytes() for p in asset.parts)).hexdigest()
    key = (asset.scene_id, geometry, protocol.version_hash())
    scene = scenes.pop(key, None) or GraspScene.build(asset, protocol)
    scenes[key] = scene
    while len(scenes) > _MAX_SCENES:
        scenes.popitem(last=False)
    return scene


def _evaluate_chunk(payload: tuple, progress: Progress | None = None) -> list[dict]:
    """Worker body: evaluate grasps of one or more scenes (runs in a child process; `progress`,
    per grasp, only when run in the caller's process)."""
    assets, pre, grasp, squeeze, index, protocol, branching = payload
    rows: list[dict] = []
    for asset, p, g, s, i in zip(assets, pre, grasp, squeeze, index):
        scene = _scene_for(asset, protocol)
        cm = contact_metrics(scene, g)
        out = simulate_grasp(scene, p, g, s, branching=branching)
        rows.append({"index": int(i), **asdict(cm), **asdict(out)})
        if progress is not None:
            progress(1)
    return rows


def _pool_rows(pool: Executor, payloads: list[tuple], progress: Progress | None) -> list[dict]:
    """Every chunk's rows from `pool`, reporting each chunk as it finishes (rows are sorted later)."""
    rows: list[dict] = []
    for fut in as_completed([pool.submit(_evaluate_chunk, pl) for pl in payloads]):
        chunk = fut.result()
        rows.extend(chunk)
        if progress is not None:
            progress(len(chunk))
    return rows


def _chunks(grasps: GraspSet, assets: list[ObjectAsset], n_chunks: int, protocol, branching) -> list[tuple]:
    order = np.argsort(np.array(grasps.scene_ids()), kind="stable")
    parts = np.array_split(order, max(1, min(n_chunks, len(order))))
    return [([assets[i] for i in idx], grasps.pregrasp[idx], grasps.grasp[idx], grasps.squeeze[idx], idx,
             protocol, branching) for idx in parts if len(idx)]  # fmt: skip


def evaluate_grasp_set(
    grasps: GraspSet,
    objects: ObjectLookup,
    protocol: EvalProtocol | None = None,
    *,
    workers: int = 2,
    branching: bool = True,
    chunks_per_worker: int = 4,
    executor: Executor | None = None,
    progress: Progress | None = None,
) -> pa.Table:
    """Evaluate every grasp; unknown objects fail fast (before any simulation) naming the record.

    `executor` lets a caller keep one warm process pool across calls (benchmarks, long flows);
    otherwise a spawn-context pool of `workers` processes lives for this call only. `progress`
    (e.g. a tqdm bar's ``update``) is called with counts of finished grasps, in the caller's process.
    """
    protocol = protocol or EvalProtocol()
    assets: list[ObjectAsset] = []
    for rid, oid, scale in zip(grasps.record_ids, grasps.object_ids, grasps.scales):
        try:
            assets.append(objects(str(oid), float(scale)))
        except UnknownObjectError as exc:
            raise UnknownObjectError(f"grasp record {str(rid)!r}: {exc}") from None
    payloads = _chunks(grasps, assets, workers * chunks_per_worker if workers > 1 else 1, protocol, branching)
    if executor is not None:
        rows = _pool_rows(executor, payloads, progress)
    elif workers <= 1:
        rows = [r for pl in payloads for r in _evaluate_chunk(pl, progress)]
    else:
        with worker_pool(workers) as pool:
            rows = _pool_rows(pool, payloads, progress)
    rows.sort(key=lambda r: r["index"])
    return _to_table(grasps, rows, protocol)


def _to_table(grasps: GraspSet, rows: list[dict], protocol: EvalProtocol) -> pa.Table:
    col = lambda k: [r[k] for r in rows]  # noqa: E731
    table = pa.table({
        "record_id": grasps.record_ids, "object_id": grasps.object_ids, "scale": grasps.scales,
        "scene_id": grasps.scene_ids(), "success": col("success"), "fail_stage": col("fail_stage"),
        "delta_pos": col("delta_pos"), "delta_angle": col("delta_angle"), "max_delta_pos": col("max_delta_pos"),
        "pd": col("pd"), "spd": col("spd"), "contact_num": pa.array(col("contact_num"), pa.int32()),
        "contact_dist": col("contact_dist"), "cdc": col("cdc"), "steps": pa.array(col("steps"), pa.int64()),
    })  # fmt: skip
    flat = pa.array(grasps.grasp.ravel(), type=pa.float64())
    table = table.append_column("grasp", pa.FixedSizeListArray.from_arrays(flat, POSE_DIM))
    return table.replace_schema_metadata({"protocol_hash": protocol.version_hash(),
                                          "protocol": protocol.model_dump_json()})  # fmt: skip
