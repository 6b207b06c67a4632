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


# A file's wrist quaternions must be unit to this tolerance: normalising a near-zero one would
# invent a rotation. Joints may exceed the hand's limits by at most this much [rad]: the simulator's
# limit constraint pulls a pose slightly outside back in, but a pose far outside becomes another
# pose, and the verdict would be about that one. Peer data and the ground-truth fixtures sit up to
# 0.15 rad outside the gymnasium model's ranges (their hands use the real Shadow Hand's).
QUAT_NORM_TOLERANCE = 0.1
JOINT_LIMIT_TOLERANCE = 0.2


def load_grasp_set(path: str | Path) -> GraspSet:
    """Read a .parquet/.npz grasp file, or every such file in a folder (sorted, concatenated).

    Files are checked as input, beyond what `GraspSet` checks: at least one record, unique record
    ids (across a folder too; a file without a record_id column gets '<file stem>/<row>' ids),
    unit wrist quaternions, joints within the hand's limits (± JOINT_LIMIT_TOLERANCE).
    """
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix in (".parquet", ".npz") and not p.name.startswith("."))
        if not files:
            raise GraspRecordError(f"{path}: folder has no .parquet or .npz grasp files")
        sets = [_load_file(f, default_ids=f.stem) for f in files]
        _check_unique_ids(sets)
        return GraspSet.concatenate(sets)
    if path.exists() and not path.is_file():
        raise GraspRecordError(f"{path}: not a grasp file or folder")
    return _load_file(path, default_ids=None)


def _load_file(path: Path, default_ids: str | None) -> GraspSet:
    if not path.exists():
        raise GraspRecordError(f"{path}: grasp file does not exist")
    if path.suffix == ".parquet":
        cols = _parquet_columns(path)
    elif path.suffix == ".npz":
        cols = _npz_columns(path)
    else:
        raise GraspRecordError(f"{path}: unsupported grasp file type {path.suffix!r} (expected .parquet or .npz)")
    missing = [k for k in ("object_id", "scale", *POSE_KEYS) if k not in cols]
    if missing:
        raise GraspRecordError(f"{path}: missing key(s) {missing}; expected object_id, scale, {', '.join(POSE_KEYS)}")
    n = len(cols["object_id"])
    if n == 0:
        raise GraspRecordError(f"{path}: no grasp records (0 rows)")
    rec = cols.get("record_id")
    if rec is None and default_ids is not None:
        rec = np.array([f"{default_ids}/{i}" for i in range(n)])
    _check_file_poses(path, cols, rec)
    grasps = GraspSet(cols["object_id"], cols["scale"], cols["pregrasp"], cols["grasp"], cols["squeeze"],
                      None if rec is None else rec, source=str(path))  # fmt: skip
    _check_unique_ids([grasps])
    return grasps


def _check_file_poses(path: Path, cols: dict[str, np.ndarray], rec: np.ndarray | None) -> None:
    """Near-zero/non-unit quaternions and joints far outside the limits, named by record and field."""
    from ragrasp.hand.constants import JOINT_NAMES
    from ragrasp.hand.limits import joint_limits

    lo, hi = joint_limits()
    name = lambda i: repr(str(rec[i])) if rec is not None else f"at row {i}"  # noqa: E731
    for key in POSE_KEYS:
        arr = np.asarray(cols[key], dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != POSE_DIM or not np.isfinite(arr).all():
            continue  # GraspSet names the shape / non-finite problem
        norms = np.linalg.norm(arr[:, 3:7], axis=1)
        bad = np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE
        if bad.any():
            i = int(np.argmax(bad))
            raise GraspRecordError(f"{path}: record {name(i)}, field '{key}': wrist quaternion has norm {norms[i]:.3g}, "
                                   f"expected a unit quaternion (±{QUAT_NORM_TOLERANCE})")  # fmt: skip
        joints = arr[:, 7:]
        over = np.maximum(lo - joints, joints - hi)
        if (over > JOINT_LIMIT_TOLERANCE).any():
            i, j = map(int, np.unravel_index(np.argmax(over), over.shape))
            raise GraspRecordError(f"{path}: record {name(i)}, field '{key}': joint {JOINT_NAMES[j]} = "
                                   f"{joints[i, j]:.4g} rad is outside the hand's limits [{lo[j]:.4g}, {hi[j]:.4g}] "
                                   f"by more than {JOINT_LIMIT_TOLERANCE} rad")  # fmt: skip


def _check_unique_ids(sets: list[GraspSet]) -> None:
    first: dict[str, str] = {}
    for s in sets:
        ids, counts = np.unique(s.record_ids, return_counts=True)
        if (counts > 1).any():
            raise GraspRecordError(f"{s.source}: duplicate record id {str(ids[np.argmax(counts > 1)])!r} "
                                   f"({int(counts.max())} records); record ids must be unique")  # fmt: skip
        for rid in s.record_ids.tolist():
            if rid in first:
                raise GraspRecordError(f"{s.source}: record id {rid!r} also appears in {first[rid]}; "
                                       "record ids must be unique across the folder")  # fmt: skip
            first[rid] = s.source


def _npz_columns(path: Path) -> dict[str, np.ndarray]:
    try:
        z = np.load(path, allow_pickle=False)
    except Exception as exc:  # not a zip / truncated: numpy raises several types
        raise GraspRecordError(f"{path}: not a readable .npz file ({type(exc).__name__}: {exc})") from None
    cols: dict[str, np.ndarray] = {}
    with z:
        for key in z.files:
            try:
                cols[key] = z[key]
            except ValueError as exc:
                if "allow_pickle" in str(exc):
                    raise GraspRecordError(f"{path}: field '{key}' holds Python objects (a pickled object array); "
                                           "expected numeric or string arrays") from None  # fmt: skip
                raise GraspRecordError(f"{path}: field '{key}' is unreadable ({exc})") from None
            except Exception as exc:  # noqa: BLE001 - a corrupt member
                raise GraspRecordError(f"{path}: field '{key}' is unreadable ({type(exc).__name__}: {exc})") from None
    return cols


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
