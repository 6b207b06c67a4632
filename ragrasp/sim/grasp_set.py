"""A batch of grasps to evaluate, and its on-disk forms (.npz or Parquet).

Each record: object_id, scale, and three 29-vectors (pre-grasp, grasp, squeeze) in ragrasp's
canonical layout. Parquet files use fixed-size list columns so pyarrow/duckdb read them directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ragrasp.atomic import atomic_path, write_parquet
from ragrasp.errors import GraspRecordError, InvalidPoseError
from ragrasp.hand.constants import POSE_DIM
from ragrasp.hand.pose import validate_poses
from ragrasp.objects.asset import scene_id

POSE_KEYS = ("pregrasp", "grasp", "squeeze")


@dataclass
class GraspSet:
    """N grasps; poses are validated (finite, unit quaternions) on construction."""

    object_ids: np.ndarray  # (N,) str
    scales: np.ndarray  # (N,) float
    pregrasp: np.ndarray  # (N, 29)
    grasp: np.ndarray  # (N, 29)
    squeeze: np.ndarray  # (N, 29)
    record_ids: np.ndarray | None = None  # (N,) str, defaults to "0".."N-1"
    source: str = ""

    def __post_init__(self) -> None:
        self.object_ids = np.asarray(self.object_ids, dtype=str)
        n = len(self.object_ids)
        if self.record_ids is None:
            self.record_ids = np.array([str(i) for i in range(n)])
        self.record_ids = np.asarray(self.record_ids, dtype=str)
        self.scales = np.asarray(self.scales, dtype=np.float64).reshape(-1)
        where = f" in {self.source}" if self.source else ""
        if len(self.scales) != n or len(self.record_ids) != n:
            raise GraspRecordError(f"grasp set{where}: object_ids, scales and record_ids lengths differ "
                                   f"({n}, {len(self.scales)}, {len(self.record_ids)})")  # fmt: skip
        for key in POSE_KEYS:
            arr = np.asarray(getattr(self, key), dtype=np.float64)
            if arr.shape != (n, POSE_DIM):
                raise GraspRecordError(f"grasp set{where}: field '{key}' has shape {arr.shape}, expected ({n}, {POSE_DIM})")
            try:
                setattr(self, key, validate_poses(arr, what=f"grasp set{where}, field '{key}'",
                                                  record_ids=self.record_ids.tolist()))  # fmt: skip
            except InvalidPoseError as exc:
                raise GraspRecordError(str(exc)) from None
        bad = ~np.isfinite(self.scales) | (self.scales <= 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise GraspRecordError(f"grasp set{where}: record {self.record_ids[i]!r} has invalid scale {self.scales[i]}")

    def __len__(self) -> int:
        return len(self.object_ids)

    def scene_ids(self) -> list[str]:
        return [scene_id(o, s) for o, s in zip(self.object_ids, self.scales)]

    def subset(self, index: np.ndarray) -> "GraspSet":
        return GraspSet(self.object_ids[index], self.scales[index], self.pregrasp[index], self.grasp[index],
                        self.squeeze[index], self.record_ids[index], self.source)  # fmt: skip

    @classmethod
    def concatenate(cls, sets: list["GraspSet"]) -> "GraspSet":
        cat = lambda k: np.concatenate([getattr(s, k) for s in sets])  # noqa: E731
        return cls(cat("object_ids"), cat("scales"), cat("pregrasp"), cat("grasp"), cat("squeeze"), cat("record_ids"))

    def to_table(self) -> pa.Table:
        cols = {"record_id": self.record_ids, "object_id": self.object_ids, "scale": self.scales}
        table = pa.table(cols)
        for key in POSE_KEYS:
            flat = pa.array(getattr(self, key).ravel(), type=pa.float64())
            table = table.append_column(key, pa.FixedSizeListArray.from_arrays(flat, POSE_DIM))
        return table


def save_grasp_set(grasps: GraspSet, path: str | Path) -> Path:
    """Write as .parquet or .npz (by suffix), atomically."""
    path = Path(path)
    if path.suffix == ".parquet":
        return write_parquet(grasps.to_table(), path)
    if path.suffix == ".npz":
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, record_id=grasps.record_ids, object_id=grasps.object_ids, scale=grasps.scales,
                         pregrasp=grasps.pregrasp, grasp=grasps.grasp, squeeze=grasps.squeeze)  # fmt: skip
        return path
    raise GraspRecordError(f"{path}: unsupported grasp file type {path.suffix!r} (expected .parquet or .npz)")


def load_grasp_set(path: str | Path) -> GraspSet:
    """Read a .parquet/.npz grasp file, or every such file in a folder (sorted, concatenated)."""
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix in (".parquet", ".npz"))
        if not files:
            raise GraspRecordError(f"{path}: folder has no .parquet or .npz grasp files")
        return GraspSet.concatenate([load_grasp_set(f) for f in files])
    if not path.exists():
        raise GraspRecordError(f"{path}: grasp file does not exist")
    if path.suffix == ".parquet":
        cols = _parquet_columns(path)
    elif path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            cols = {k: z[k] for k in z.files}
    else:
        raise GraspRecordError(f"{path}: unsupported grasp file type {path.suffix!r} (expected .parquet or .npz)")
    missing = [k for k in ("object_id", "scale", *POSE_KEYS) if k not in cols]
    if missing:
        raise GraspRecordError(f"{path}: missing key(s) {missing}; expected object_id, scale, {', '.join(POSE_KEYS)}")
    rec = cols.get("record_id")
    return GraspSet(cols["object_id"], cols["scale"], cols["pregrasp"], cols["grasp"], cols["squeeze"],
                    None if rec is None else rec, source=str(path))  # fmt: skip


def _parquet_columns(path: Path) -> dict[str, np.ndarray]:
    try:
        table = pq.read_table(path)
    except Exception as exc:  # pyarrow raises several types for corrupt files
        raise GraspRecordError(f"{path}: not a readable Parquet file ({exc})") from None
    cols: dict[str, np.ndarray] = {}
    for name in table.column_names:
        col = table.column(name).combine_chunks()
        if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
            values = col.flatten().to_numpy(zero_copy_only=False)
            width = col.type.list_size if pa.types.is_fixed_size_list(col.type) else None
            if width is None:
                lengths = set(col.value_lengths().to_pylist())
                if len(lengths) != 1:
                    raise GraspRecordError(f"{path}: column '{name}' has rows of different lengths {sorted(lengths)}")
                width = lengths.pop()
            cols[name] = values.reshape(len(col), width)
        else:
            cols[name] = col.to_numpy(zero_copy_only=False)
    return cols
