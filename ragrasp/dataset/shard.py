"""One grasp shard in memory: `ShardData` (all grasps of one object x scale as numpy arrays) and
`Rejections` (the records that did not become grasps), with their checks and constructors.

Why apart from the I/O: building, checking and evaluating a shard (synthesis, importers, sampling)
needs no Zarr and no dataset root; `ragrasp.dataset.zarr_io` turns a `ShardData` into one Zarr group
and back, `ragrasp.dataset.store` places those groups under a dataset root. The checks here are the
single gate: anything that is a `ShardData` has consistent shapes, dtypes, unit quaternions, known
sources and type ids, so a shard that reads back is exactly one that could be written.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from ragrasp.dataset.schema import METRIC_FIELDS, POSE_DTYPE, POSE_FIELDS, REJECTED_FIELDS, SOURCE_PATTERN, check_type_ids
from ragrasp.errors import GraspRecordError, InvalidPoseError
from ragrasp.hand.constants import POSE_DIM
from ragrasp.hand.pose import validate_poses
from ragrasp.objects.asset import scene_id as make_scene_id

__all__ = ["SAFE_NAME", "VERDICT_ARRAYS", "Rejections", "ShardData", "as_strings", "make_shard", "training_rows",
           "valid_mask", "with_evaluation"]  # fmt: skip

#: An object id or scene-id part: no path separators, not hidden (no leading '.'), not empty.
SAFE_NAME = re.compile(r"^[A-Za-z0-9_\-][A-Za-z0-9_.\-]*$")


#: The per-grasp arrays that decide whether a stored grasp is training data (`valid_mask`).
VERDICT_ARRAYS: tuple[str, ...] = ("evaluated", "success", "source_success")


def valid_mask(evaluated: np.ndarray, success: np.ndarray, source_success: np.ndarray) -> np.ndarray:
    """Grasps fit for training: our evaluator's verdict where evaluated, else the source's own
    success flag (1). The one definition that datasets, fingerprints and cache keys share."""
    return np.where(evaluated, success, np.asarray(source_success) == 1)


def training_rows(arrays: dict[str, np.ndarray], *, only_valid: bool = True,
                  types: Iterable[int] | None = None) -> np.ndarray:  # fmt: skip
    """Boolean row mask over one shard's arrays (as `read_arrays` returns them: `VERDICT_ARRAYS`
    when `only_valid`, ``type_id`` when `types`): valid grasps of the wanted types."""
    keep = np.ones(len(arrays["type_id"]), bool)
    if only_valid:
        keep &= valid_mask(*(arrays[k] for k in VERDICT_ARRAYS))
    if types is not None:
        keep &= np.isin(arrays["type_id"], sorted({int(t) for t in types}))
    return keep


def as_strings(values, n: int | None = None) -> np.ndarray:
    """`values` as a numpy unicode array (a scalar repeats to `n` rows): the one string form that the
    shard arrays, their Zarr vlen-string columns and equality checks all agree on."""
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
        self.record_id = as_strings(self.record_id)
        self.type_id = check_type_ids(np.broadcast_to(np.asarray(self.type_id), (n,)), "rejected records")
        self.stage, self.reason = as_strings(self.stage, n), as_strings(self.reason, n)
        self.detail = as_strings(self.detail, n) if np.size(self.detail) else as_strings([""] * n)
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
        if not SAFE_NAME.match(self.object_id):
            raise GraspRecordError(f"{where}: object id must be letters, digits, '_', '-', '.' (not hidden)")
        if not np.isfinite(self.scale) or self.scale <= 0:
            raise GraspRecordError(f"{where}: scale must be a positive number")
        shape = np.shape(self.grasp)
        n = int(shape[0]) if len(shape) == 2 else 0
        if len(shape) != 2 and np.size(self.grasp):
            raise GraspRecordError(f"{where}: 'grasp' has shape {shape}, expected (N, {POSE_DIM})")
        self.record_id = as_strings(self.record_id)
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
        self.source = as_strings(self.source, n)
        bad = [s for s in set(self.source.tolist()) if not SOURCE_PATTERN.match(s)]
        if bad:
            raise GraspRecordError(f"{where}: unknown source {bad[0]!r} (expected 'synth', 'model' or 'import:<format>')")
        self.evaluated = np.broadcast_to(np.asarray(self.evaluated, dtype=bool), (n,)).copy()
        self.success = np.broadcast_to(np.asarray(self.success, dtype=bool), (n,)).copy() & self.evaluated
        self.source_success = np.broadcast_to(np.asarray(self.source_success, dtype=np.int8), (n,)).copy()
        self.fail_stage = as_strings(self.fail_stage, n)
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
        return valid_mask(self.evaluated, self.success, self.source_success)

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
