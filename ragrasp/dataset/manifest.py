"""The dataset manifest: per-object x per-type grasp counts and success rates, as Parquet.

This is the grasp-type success statistic that DAS (Stage II) takes as input, so it must be
readable without ragrasp (pyarrow or duckdb alone). It is derived data: always rebuilt by scanning
the complete shards, never edited in place, so it can not drift from the store. Two files:

- ``<root>/manifest.parquet``: one row per (object_id, type_id), summed over scales;
- ``<root>/manifest_scenes.parquet``: one row per (scene, type_id), with the shard's path.

Counts: ``n_grasps`` stored grasps; ``n_evaluated`` attempts our evaluator judged, i.e. the
evaluated stored grasps *plus* the rejected records whose stage is ``evaluator`` (Stage 0 and
Stage I keep only successes as grasps and file every evaluator failure as a rejection, so counting
stored grasps alone would make every success rate 1.0 or NaN); ``n_success`` evaluator successes;
``n_valid`` training-usable grasps (our verdict where evaluated, else the source's own flag);
``n_rejected`` rejected records of that type (any stage).
``success_rate = n_success / n_evaluated`` and ``yield_rate = n_valid / (n_grasps + n_rejected)``
(NaN when the denominator is 0). Type 0 means untyped (e.g. BODex imports).
"""

from __future__ import annotations

import json
import os
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from ragrasp.atomic import write_parquet
from ragrasp.errors import StoreError
from ragrasp.dataset.schema import SCHEMA_VERSION, type_name
from ragrasp.dataset.store import list_shards, shard_dir
from ragrasp.dataset.zarr_io import REJECTED_GROUP, open_shard

MANIFEST_FILE = "manifest.parquet"
SCENES_FILE = "manifest_scenes.parquet"
#: The `rejected.stage` of a record our evaluator ran on and failed (synthesizer / Stage I ledger).
EVALUATOR_STAGE = "evaluator"
_COUNTS = ("n_grasps", "n_evaluated", "n_success", "n_valid", "n_rejected")


@dataclass(frozen=True)
class Manifest:
    objects: pa.Table  # per object x type
    scenes: pa.Table  # per scene x type
    skipped: tuple[str, ...]  # incomplete shards that were left out


def _rate(num: int, den: int) -> float:
    return num / den if den else float("nan")


def _scene_rows(root: Path, sid: str) -> list[dict]:
    path = shard_dir(root, sid)
    group, attrs = open_shard(path)
    n, n_rej = int(attrs["n_grasps"]), int(attrs["n_rejected"])
    get = lambda name, g=group: np.asarray(g[name][...])  # noqa: E731
    try:
        types, evaluated, success = get("type_id"), get("evaluated"), get("success")
        valid = np.where(evaluated, success, get("source_success") == 1)
        rej_group = group[REJECTED_GROUP]
        rej_types = get("type_id", rej_group)
        rej_evaluated = np.array([str(s) == EVALUATOR_STAGE for s in get("stage", rej_group).tolist()], dtype=bool)
    except Exception as exc:  # noqa: BLE001
        raise StoreError(f"grasp shard at {path} lacks a counted array: {type(exc).__name__}: {exc}") from exc
    if len(types) != n or len(rej_types) != n_rej:
        raise StoreError(f"grasp shard at {path}: type_id arrays disagree with n_grasps/n_rejected attributes")
    base = {"object_id": attrs["object_id"], "scale": float(attrs["scale"]), "scene_id": sid,
            "shard": path.relative_to(root).as_posix(), "sources": ",".join(attrs.get("sources", []))}  # fmt: skip
    rows = []
    for tid in sorted(set(types.tolist()) | set(rej_types.tolist())) or [0]:
        m = types == tid
        n_eval = int(evaluated[m].sum()) + int((rej_evaluated & (rej_types == tid)).sum())
        counts = {"n_grasps": int(m.sum()), "n_evaluated": n_eval, "n_success": int(success[m].sum()),
                  "n_valid": int(valid[m].sum()), "n_rejected": int((rej_types == tid).sum())}  # fmt: skip
        rows.append({**base, "type_id": int(tid), "type_name": type_name(tid), **counts})
    return rows


def _with_rates(rows: list[dict]) -> list[dict]:
    for r in rows:
        r["success_rate"] = _rate(r["n_success"], r["n_evaluated"])
        r["yield_rate"] = _rate(r["n_valid"], r["n_grasps"] + r["n_rejected"])
    return rows


_SCENE_SCHEMA = pa.schema([
    ("object_id", pa.string()), ("scale", pa.float64()), ("scene_id", pa.string()), ("shard", pa.string()),
    ("type_id", pa.int16()), ("type_name", pa.string()), *((c, pa.int64()) for c in _COUNTS),
    ("success_rate", pa.float64()), ("yield_rate", pa.float64()), ("sources", pa.string()),
])  # fmt: skip
_OBJECT_SCHEMA = pa.schema([
    ("object_id", pa.string()), ("type_id", pa.int16()), ("type_name", pa.string()), ("n_scenes", pa.int64()),
    *((c, pa.int64()) for c in _COUNTS), ("success_rate", pa.float64()), ("yield_rate", pa.float64()),
])  # fmt: skip


def _table(rows: list[dict], schema: pa.Schema, meta: dict) -> pa.Table:
    cols = {f.name: pa.array([r[f.name] for r in rows], type=f.type) for f in schema}
    return pa.table(cols, schema=schema).replace_schema_metadata(meta)


def build_manifest(root: str | os.PathLike, *, write: bool = True) -> Manifest:
    """Scan the complete shards under `root` and (by default) write both manifest files atomically."""
    root = Path(root)
    complete = list_shards(root)
    skipped = tuple(sorted(set(list_shards(root, include_incomplete=True)) - set(complete)))
    scenes = _with_rates([row for sid in complete for row in _scene_rows(root, sid)])
    per_obj: dict[tuple[str, int], dict] = defaultdict(lambda: dict.fromkeys(("n_scenes", *_COUNTS), 0))
    for r in scenes:
        acc = per_obj[(r["object_id"], r["type_id"])]
        acc["n_scenes"] += 1
        for c in _COUNTS:
            acc[c] += r[c]
    objects = _with_rates([{"object_id": o, "type_id": t, "type_name": type_name(t), **acc}
                           for (o, t), acc in sorted(per_obj.items())])  # fmt: skip
    meta = {"schema_version": str(SCHEMA_VERSION), "n_shards": str(len(complete)), "skipped": json.dumps(skipped)}
    out = Manifest(_table(objects, _OBJECT_SCHEMA, meta), _table(scenes, _SCENE_SCHEMA, meta), skipped)
    if write:
        # keep_identical: a rerun (write_description after every stage) leaves an unchanged store as it was
        write_parquet(out.scenes, root / SCENES_FILE, keep_identical=True)
        write_parquet(out.objects, root / MANIFEST_FILE, keep_identical=True)
    return out


def read_manifest(root: str | os.PathLike, *, scenes: bool = False) -> pa.Table:
    """The per-object x type manifest (or, with `scenes=True`, the per-scene one) of a dataset."""
    path = Path(root) / (SCENES_FILE if scenes else MANIFEST_FILE)
    if not path.exists():
        raise StoreError(f"no manifest at {path}; build it with ragrasp.dataset.build_manifest({str(root)!r})")
    table = pq.read_table(path)
    version = (table.schema.metadata or {}).get(b"schema_version", b"?").decode()
    if version != str(SCHEMA_VERSION):
        raise StoreError(f"manifest {path} has schema_version={version!r}; this ragrasp reads {SCHEMA_VERSION} "
                         "only (rebuild it with build_manifest)")  # fmt: skip
    return table


def type_success_rates(manifest: pa.Table, object_id: str) -> dict[int, float]:
    """{type_id: success_rate} of one object (the DAS prior), from a `read_manifest` table."""
    rows = manifest.filter(pc.equal(manifest.column("object_id"), object_id)).to_pylist()
    return {int(r["type_id"]): float(r["success_rate"]) for r in rows}
