"""The grasp dataset store: one Zarr v3 group ("shard") per object x scale.

Layout under a dataset root (see storage/README.md)::

    <root>/shards/<object_id>/scaleSSS.zarr     (SSS = scale in mm, as `scene_id`)

Each shard holds, for its N grasps, the arrays named in `ragrasp.dataset.schema` (poses (N, 29)
float64, type_id int16, record_id / source / fail_stage vlen strings, evaluated / success bool,
source_success int8, the evaluator metrics) and a ``rejected`` sub-group (record_id, type_id,
stage, reason, detail) of the records that did not make it. Group attributes: ``schema_version``,
``complete``, ``object_id``, ``scale``, ``scene_id``, ``n_grasps``, ``n_rejected``, ``sources``,
``pose_layout``, ``pose_dtype`` and ``extra`` (free-form provenance).

Why this shape: a shard is the unit of work of Stage 0 (one Prefect task per object x scale), so
one shard = one atomic write, and a crashed or re-run task can never corrupt another scene.
Writes build the group in a hidden temporary sibling, set ``complete=True`` last and rename it
into place. A complete shard is left alone unless ``overwrite=True``; a directory without the
marker is never read as valid (StoreError naming the path) and is replaced by the next write;
hidden ``.tmp-`` leftovers of crashed writers are ignored by listing and refused by reading.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import zarr
from zarr.storage import LocalStore

from ragrasp.atomic import open_group_readonly, publish_dir
from ragrasp.errors import GraspRecordError, InvalidPoseError, StoreError
from ragrasp.hand.constants import POSE_DIM
from ragrasp.hand.pose import validate_poses
from ragrasp.objects.asset import scene_id as make_scene_id
from ragrasp.dataset.schema import (
    METRIC_FIELDS,
    POSE_DTYPE,
    POSE_FIELDS,
    POSE_LAYOUT,
    RECORD_FIELDS,
    REJECTED_FIELDS,
    SCHEMA_VERSION,
    SOURCE_PATTERN,
    check_type_ids,
)

SHARDS_DIR = "shards"
SUFFIX = ".zarr"
REJECTED_GROUP = "rejected"
_SAFE = re.compile(r"^[A-Za-z0-9_\-][A-Za-z0-9_.\-]*$")
_CHUNK_ROWS = 8192


def _strings(values, n: int | None = None) -> np.ndarray:
    arr = np.asarray(values, dtype=object).reshape(-1)
    if n is not None and arr.size == 1 and n != 1:
        arr = np.repeat(arr, n)
    return np.array([str(v) for v in arr], dtype=str) if arr.size else np.zeros(0, dtype="<U1")


@dataclass
class Rejections:
    """Records that did not become stored grasps, with the stage and reason (feeds yield tables)."""

    record_id: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U1"))
    type_id: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int16))
    stage: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U1"))
    reason: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U1"))
    detail: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype="<U1"))

    def __post_init__(self) -> None:
        n = len(np.asarray(self.record_id).reshape(-1))
        self.record_id = _strings(self.record_id)
        self.type_id = check_type_ids(np.broadcast_to(np.asarray(self.type_id), (n,)), "rejected records")
        self.stage, self.reason = _strings(self.stage, n), _strings(self.reason, n)
        self.detail = _strings(self.detail, n) if np.size(self.detail) else _strings([""] * n)
        if not all(len(a) == n for a in (self.stage, self.reason, self.detail)):
            raise GraspRecordError(f"rejected records: record_id, stage, reason and detail lengths differ "
                                   f"({n}, {len(self.stage)}, {len(self.reason)}, {len(self.detail)})")  # fmt: skip

    @classmethod
    def from_rows(cls, rows: Iterable[dict]) -> "Rejections":
        """From dicts with keys record_id, stage, reason and optionally type_id, detail."""
        rows = list(rows)
        if not rows:
            return cls()
        return cls(
            [r["record_id"] for r in rows], [int(r.get("type_id", 0)) for r in rows], [r["stage"] for r in rows],
            [r["reason"] for r in rows], [str(r.get("detail", "")) for r in rows],
        )  # fmt: skip

    def __len__(self) -> int:
        return len(self.record_id)

    def to_table(self) -> pa.Table:
        return pa.table({k: getattr(self, k) for k in REJECTED_FIELDS})


@dataclass
class ShardData:
    """All grasps of one object x scale, as numpy arrays (what `read_shard` returns and
    `write_shard` takes). Use `make_shard` to build one with defaults for the optional arrays."""

    object_id: str
    scale: float
    pregrasp: np.ndarray  # (N, 29) float64, ragrasp layout (palm-frame wrist)
    grasp: np.ndarray
    squeeze: np.ndarray
    type_id: np.ndarray  # (N,) int16
    record_id: np.ndarray  # (N,) str
    source: np.ndarray  # (N,) str
    evaluated: np.ndarray  # (N,) bool
    success: np.ndarray  # (N,) bool
    source_success: np.ndarray  # (N,) int8: 1 / 0 / -1 unknown
    fail_stage: np.ndarray  # (N,) str
    metrics: dict[str, np.ndarray]  # METRIC_FIELDS -> (N,)
    rejected: Rejections = field(default_factory=Rejections)
    attrs: dict = field(default_factory=dict)  # JSON-serialisable provenance (stored as 'extra')

    def __post_init__(self) -> None:
        self.object_id, self.scale = str(self.object_id), float(self.scale)
        where = f"shard {self.object_id!r} at scale {self.scale:g}"
        if not _SAFE.match(self.object_id):
            raise GraspRecordError(f"{where}: object id must be letters, digits, '_', '-', '.' (not hidden)")
        if not np.isfinite(self.scale) or self.scale <= 0:
            raise GraspRecordError(f"{where}: scale must be a positive number")
        shape = np.shape(self.grasp)
        n = int(shape[0]) if len(shape) == 2 else 0
        if len(shape) != 2 and np.size(self.grasp):
            raise GraspRecordError(f"{where}: 'grasp' has shape {shape}, expected (N, {POSE_DIM})")
        self.record_id = _strings(self.record_id)
        for key in POSE_FIELDS:
            arr = np.asarray(getattr(self, key), dtype=POSE_DTYPE)
            arr = arr.reshape(0, POSE_DIM) if arr.size == 0 else arr
            if arr.shape != (n, POSE_DIM):
                raise GraspRecordError(f"{where}: '{key}' has shape {arr.shape}, expected ({n}, {POSE_DIM})")
            if n:
                try:
                    unit = validate_poses(arr, what=f"{where}, '{key}'", record_ids=self.record_id.tolist())
                except InvalidPoseError as exc:
                    raise GraspRecordError(str(exc)) from None
                # normalise only quaternions that need it, so a stored shard reads back bit-exact
                off = np.abs(np.linalg.norm(arr[:, 3:7], axis=1) - 1.0) > 1e-12
                arr = np.where(off[:, None], unit, arr)
            setattr(self, key, arr)
        self.type_id = check_type_ids(np.broadcast_to(np.asarray(self.type_id), (n,)), where)
        self.source = _strings(self.source, n)
        bad = [s for s in set(self.source.tolist()) if not SOURCE_PATTERN.match(s)]
        if bad:
            raise GraspRecordError(f"{where}: unknown source {bad[0]!r} (expected 'synth', 'model' or 'import:<format>')")
        self.evaluated = np.broadcast_to(np.asarray(self.evaluated, dtype=bool), (n,)).copy()
        self.success = np.broadcast_to(np.asarray(self.success, dtype=bool), (n,)).copy() & self.evaluated
        self.source_success = np.broadcast_to(np.asarray(self.source_success, dtype=np.int8), (n,)).copy()
        self.fail_stage = _strings(self.fail_stage, n)
        metrics = {}
        for name, (dtype, fill) in METRIC_FIELDS.items():
            value = self.metrics.get(name, fill)
            metrics[name] = np.broadcast_to(np.asarray(value, dtype=dtype), (n,)).copy()
        self.metrics = metrics
        lengths = {k: len(getattr(self, k)) for k in ("record_id", "source", "fail_stage")}
        if any(v != n for v in lengths.values()):
            raise GraspRecordError(f"{where}: array lengths {lengths} differ from the {n} poses")

    def __len__(self) -> int:
        return len(self.grasp)

    @property
    def scene_id(self) -> str:
        return make_scene_id(self.object_id, self.scale)

    def valid_mask(self) -> np.ndarray:
        """Grasps fit for training: our verdict where evaluated, else the source's own success flag."""
        return np.where(self.evaluated, self.success, self.source_success == 1)

    def to_grasp_set(self, index: np.ndarray | None = None):
        """The evaluator's input batch (ragrasp.sim.grasp_set.GraspSet) for these grasps."""
        from ragrasp.sim.grasp_set import GraspSet

        idx = np.arange(len(self)) if index is None else np.asarray(index)
        n = len(idx)
        return GraspSet(np.repeat(self.object_id, n), np.full(n, self.scale), self.pregrasp[idx], self.grasp[idx],
                        self.squeeze[idx], self.record_id[idx], source=self.scene_id)  # fmt: skip


def make_shard(
    object_id: str,
    scale: float,
    pregrasp: np.ndarray,
    grasp: np.ndarray,
    squeeze: np.ndarray,
    type_id: int | np.ndarray,
    *,
    source: str | np.ndarray,
    record_id: np.ndarray | None = None,
    source_success: np.ndarray | int = -1,
    evaluation: pa.Table | None = None,
    rejected: Rejections | Iterable[dict] | None = None,
    attrs: dict | None = None,
) -> ShardData:
    """Build a ShardData; scalars broadcast, `evaluation` is an `evaluate_grasp_set` table (same order)."""
    n = len(np.asarray(grasp))
    rid = np.array([str(i) for i in range(n)]) if record_id is None else record_id
    rej = rejected if isinstance(rejected, Rejections) else Rejections.from_rows(rejected or [])
    data = ShardData(object_id, scale, pregrasp, grasp, squeeze, type_id, rid, source, False, False,
                     source_success, "", {}, rej, dict(attrs or {}))  # fmt: skip
    return with_evaluation(data, evaluation) if evaluation is not None else data


def with_evaluation(data: ShardData, table: pa.Table) -> ShardData:
    """A copy of `data` with the verdict and metrics of `evaluate_grasp_set(data.to_grasp_set())`."""
    if table.num_rows != len(data):
        raise GraspRecordError(f"shard {data.scene_id}: evaluation has {table.num_rows} rows for {len(data)} grasps")
    if "record_id" in table.column_names:
        rid = np.asarray(table.column("record_id").to_pylist(), dtype=str)
        if len(rid) and not np.array_equal(rid, data.record_id):
            raise GraspRecordError(f"shard {data.scene_id}: evaluation rows are not in the shard's record order")
    col = lambda k: table.column(k).to_numpy(zero_copy_only=False)  # noqa: E731
    metrics = {k: col(k) for k in METRIC_FIELDS}
    stage = [s or "" for s in table.column("fail_stage").to_pylist()] if "fail_stage" in table.column_names else ""
    meta = table.schema.metadata or {}
    attrs = dict(data.attrs)
    if b"protocol_hash" in meta:
        attrs["protocol_hash"] = meta[b"protocol_hash"].decode()
    return dataclasses.replace(data, evaluated=np.ones(len(data), bool), success=col("success").astype(bool),
                               fail_stage=stage, metrics=metrics, attrs=attrs)  # fmt: skip


# --- paths -----------------------------------------------------------------------------------


def shard_dir(root: str | os.PathLike, scene_id: str) -> Path:
    """``<root>/shards/<object_id>/scaleSSS.zarr`` for a scene id ``'<object_id>/scaleSSS'``."""
    parts = str(scene_id).split("/")
    if len(parts) != 2 or any(not _SAFE.match(p) for p in parts):
        raise StoreError(f"invalid scene id {scene_id!r}: expected '<object_id>/scaleSSS' of letters, digits, "
                         "'_', '-', '.' (no empty or hidden parts)")  # fmt: skip
    return Path(root) / SHARDS_DIR / parts[0] / (parts[1] + SUFFIX)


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
    return _strings(arr.astype(object)) if arr.dtype.kind in "TOU" else arr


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


def read_shard(root: str | os.PathLike, scene_id: str) -> ShardData:
    """Read the shard of `scene_id` ('<object_id>/scaleSSS') under the dataset root."""
    return read_shard_dir(shard_dir(root, scene_id))


def is_complete(root: str | os.PathLike, scene_id: str) -> bool:
    """True when a complete shard of the current schema exists (never raises for a broken one)."""
    try:
        open_shard(shard_dir(root, scene_id))
    except StoreError:
        return False
    return True


def list_shards(root: str | os.PathLike, *, include_incomplete: bool = False) -> list[str]:
    """Sorted scene ids of the shards under `root` (complete ones only unless `include_incomplete`).
    Hidden temporary directories of interrupted writes are never listed."""
    base = Path(root) / SHARDS_DIR
    out: list[str] = []
    if not base.is_dir():
        return out
    for obj in sorted(p for p in base.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for shard in sorted(p for p in obj.iterdir() if p.is_dir() and p.name.endswith(SUFFIX)):
            if shard.name.startswith("."):
                continue
            sid = f"{obj.name}/{shard.name[: -len(SUFFIX)]}"
            if include_incomplete or is_complete(root, sid):
                out.append(sid)
    return out


def iter_shards(root: str | os.PathLike) -> Iterator[ShardData]:
    """Every complete shard under `root`, in scene-id order."""
    for sid in list_shards(root):
        yield read_shard(root, sid)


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


def _write_group(path: Path, data: ShardData) -> None:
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


def write_shard(root: str | os.PathLike, data: ShardData, *, overwrite: bool = False) -> bool:
    """Store `data` atomically. Returns True if written, False if a complete shard was already there
    (then nothing on disk changes) and `overwrite` is False. An incomplete directory is replaced."""
    path = shard_dir(root, data.scene_id)
    return publish_dir(path, lambda tmp: _write_group(tmp, data), overwrite=overwrite,
                       is_complete=lambda: is_complete(root, data.scene_id))  # fmt: skip


class GraspStore:
    """The grasp store under one dataset root as a `ragrasp.store_api.SceneStore` of `ShardData`
    (the functions above do the work; `MemoryStore(check_id=shard_dir)` is its in-memory twin)."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    def is_complete(self, scene_id: str) -> bool:
        return is_complete(self.root, scene_id)

    def list(self, *, include_incomplete: bool = False) -> list[str]:
        return list_shards(self.root, include_incomplete=include_incomplete)

    def read(self, scene_id: str) -> ShardData:
        return read_shard(self.root, scene_id)

    def write(self, scene_id: str, item: ShardData, *, overwrite: bool = False) -> bool:
        if shard_dir(self.root, scene_id) and item.scene_id != scene_id:  # an invalid id fails first
            raise StoreError(f"GraspStore.write: shard of {item.scene_id!r} given for scene {scene_id!r}")
        return write_shard(self.root, item, overwrite=overwrite)
