"""Zarr v3 I/O of one shard directory: `ShardData` -> group (`write_group`) and back
(`read_shard_dir`, `read_arrays` for a cheap partial read), with the validity checks of `open_shard`.

A shard group holds, for its N grasps, the arrays named in `ragrasp.dataset.schema` (poses (N, 29)
float64, type_id int16, record_id / source / fail_stage vlen strings, evaluated / success bool,
source_success int8, the evaluator metrics) and a ``rejected`` sub-group (record_id, type_id,
stage, reason, detail). Group attributes: ``schema_version``, ``complete``, ``object_id``,
``scale``, ``scene_id``, ``n_grasps``, ``n_rejected``, ``sources``, ``pose_layout``, ``pose_dtype``
and ``extra`` (free-form provenance).

Why the ``complete`` marker: `write_group` sets it last, so a group cut off mid-write (crash, kill)
is never read as valid: `open_shard` refuses it with a StoreError naming the path. `write_group`
writes wherever it is told; atomic placement (temporary sibling, then rename) is the caller's job
(`ragrasp.dataset.store.write_shard` via `ragrasp.atomic.publish_dir`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import zarr
from zarr.storage import LocalStore

from ragrasp.atomic import open_group_readonly
from ragrasp.dataset.schema import (
    METRIC_FIELDS,
    POSE_DTYPE,
    POSE_FIELDS,
    POSE_LAYOUT,
    RECORD_FIELDS,
    REJECTED_FIELDS,
    SCHEMA_VERSION,
)
from ragrasp.dataset.shard import Rejections, ShardData, as_strings
from ragrasp.errors import GraspRecordError, StoreError
from ragrasp.hand.constants import POSE_DIM

__all__ = ["REJECTED_GROUP", "open_shard", "read_arrays", "read_shard_dir", "write_group"]

REJECTED_GROUP = "rejected"
_CHUNK_ROWS = 8192


# --- reading ---------------------------------------------------------------------------------


def open_shard(path: str | os.PathLike) -> tuple[zarr.Group, dict]:
    """Open a shard directory read-only after checking it is complete and of our schema version."""
    path = Path(path)
    if path.name.startswith("."):
        raise StoreError(f"{path} is a temporary directory of an unfinished write, not a shard")
    if not path.is_dir():
        raise StoreError(f"no grasp shard at {path}")
    group, attrs = open_group_readonly(path, "grasp shard")
    version = attrs.get("schema_version")
    if version is None:
        raise StoreError(f"grasp shard at {path} has no schema_version attribute: half-written or not a ragrasp shard")
    if version != SCHEMA_VERSION:
        raise StoreError(f"grasp shard at {path} has schema_version={version!r}; this ragrasp reads "
                         f"schema_version={SCHEMA_VERSION} only (rebuild the shard or upgrade ragrasp)")  # fmt: skip
    if attrs.get("complete") is not True:
        raise StoreError(f"grasp shard at {path} is incomplete (no complete=True marker): a write was "
                         "interrupted; re-run the stage that writes it")  # fmt: skip
    return group, attrs


def _read(group: zarr.Group, path: Path, name: str, n: int, sub: str | None = None) -> np.ndarray:
    try:
        arr = np.asarray((group[sub] if sub else group)[name][...])
    except Exception as exc:  # noqa: BLE001
        where = f"{sub}/{name}" if sub else name
        raise StoreError(f"grasp shard at {path} lacks array '{where}': {type(exc).__name__}: {exc}") from exc
    if arr.shape[:1] != (n,):
        raise StoreError(f"grasp shard at {path}: array '{name}' has shape {arr.shape}, expected {n} rows")
    return as_strings(arr.astype(object)) if arr.dtype.kind in "TOU" else arr


def read_arrays(path: str | os.PathLike, names: Iterable[str]) -> tuple[dict[str, np.ndarray], dict]:
    """Selected per-grasp arrays of a complete shard, and its attributes (cheap partial read)."""
    path = Path(path)
    group, attrs = open_shard(path)
    n = int(attrs.get("n_grasps", -1))
    return {k: _read(group, path, k, n) for k in names}, attrs


def read_shard_dir(path: str | os.PathLike) -> ShardData:
    """Read a complete shard directory; StoreError (naming the path) when missing, incomplete,
    of another schema version or inconsistent."""
    path = Path(path)
    group, attrs = open_shard(path)
    n, n_rej = int(attrs.get("n_grasps", -1)), int(attrs.get("n_rejected", -1))
    a = {k: _read(group, path, k, n) for k in (*POSE_FIELDS, *RECORD_FIELDS, *METRIC_FIELDS)}
    for key in POSE_FIELDS:
        if a[key].shape != (n, POSE_DIM) or a[key].dtype != POSE_DTYPE:
            raise StoreError(f"grasp shard at {path}: '{key}' is {a[key].shape} {a[key].dtype}, "
                             f"expected ({n}, {POSE_DIM}) {POSE_DTYPE}")  # fmt: skip
    rej = {k: _read(group, path, k, n_rej, REJECTED_GROUP) for k in REJECTED_FIELDS}
    try:
        return ShardData(attrs["object_id"], attrs["scale"], a["pregrasp"], a["grasp"], a["squeeze"], a["type_id"],
                         a["record_id"], a["source"], a["evaluated"], a["success"], a["source_success"],
                         a["fail_stage"], {k: a[k] for k in METRIC_FIELDS}, Rejections(**rej),
                         dict(attrs.get("extra", {})))  # fmt: skip
    except (KeyError, GraspRecordError) as exc:
        raise StoreError(f"grasp shard at {path} is inconsistent: {exc}") from exc


# --- writing ---------------------------------------------------------------------------------


def _put(group: zarr.Group, name: str, arr: np.ndarray, kind) -> None:
    arr = np.asarray(arr)
    rows = max(1, min(len(arr), _CHUNK_ROWS))
    if kind == "str":
        za = group.create_array(name, shape=arr.shape, dtype=str, chunks=(rows,))
    else:
        za = group.create_array(name, shape=arr.shape, dtype=arr.dtype, chunks=(rows, *arr.shape[1:]))
    if len(arr):
        za[...] = arr


def write_group(path: Path, data: ShardData) -> None:
    """Write every array, then the attributes, with the complete marker last."""
    group = zarr.open_group(store=LocalStore(path), mode="w", zarr_format=3)
    group.attrs.update({"schema_version": SCHEMA_VERSION, "complete": False})
    for key in POSE_FIELDS:
        _put(group, key, getattr(data, key), POSE_DTYPE)
    for key, kind in RECORD_FIELDS.items():
        _put(group, key, getattr(data, key), kind)
    for key in METRIC_FIELDS:
        _put(group, key, data.metrics[key], None)
    rej = group.create_group(REJECTED_GROUP)
    for key, kind in REJECTED_FIELDS.items():
        _put(rej, key, getattr(data.rejected, key), kind)
    group.attrs.update({
        "object_id": data.object_id, "scale": data.scale, "scene_id": data.scene_id,
        "n_grasps": len(data), "n_rejected": len(data.rejected), "sources": sorted(set(data.source.tolist())),
        "pose_layout": POSE_LAYOUT, "pose_dtype": str(POSE_DTYPE), "extra": data.attrs,
    })  # fmt: skip
    group.attrs["complete"] = True  # the marker goes last
