"""Importers for DexGraspBench, Dexonomy and BODex grasp files into the dataset store.

Every importer walks a folder, converts each record to ragrasp's canonical 29-vector and writes
one store shard per object x scale with source ``import:<format>``. Conventions (eval_protocol.md
section 3, ragrasp.hand.constants):

- Joints: DexGraspBench (DGB) / Dexonomy MJCF order equals our order, mapped 1:1 by position
  (OURS_TO_DGB); BODex URDF order has the 5 thumb joints first, moved to the end here (or the
  file's own ``joint_names`` are used when present). Joints whose axes are flipped between the
  Menagerie and gymnasium-robotics models change sign (`DGB_JOINT_SIGNS`: FFJ4, MFJ4, THJ2,
  THJ1); the gymnasium-robotics ranges we simulate with also differ from Menagerie's (e.g. our THJ1 is
  [-0.524, 0.524] where Menagerie's THJ2 is [-0.698, 0.698], our J2 starts at 0 where Menagerie's
  J3 starts at -0.262). Records outside our joint limits
  (ragrasp.hand.kinematics.joint_limits) at the pre-grasp or grasp are rejected with reason
  ``joint_limits``, unless ``clip=True`` clips them. The squeeze pose is a control target (DGB's
  BODex squeeze is 2 grasp - pregrasp, Dexonomy's is grasp + J^T f / kp), so it may lie past the
  limits and is not checked.
- Wrist: DGB / Dexonomy roots sit 0.034 m below the palm (`from_dgb_pose` shifts them and
  applies the joint signs). BODex raw roots
  are URDF roots; DGB's converter maps them to its MJCF root with t - R [0, 0, 0.034], and we then
  apply `from_dgb_pose`, i.e. the BODex translation is (to rounding) already our palm frame.
- Object frame: the store keeps hands in the object frame (object at the origin, identity
  rotation), so a non-identity ``obj_pose`` [x, y, z, qw, qx, qy, qz] is composed out.
- Object ids are deterministic names from ``obj_path`` / ``scene_path`` (their object folder's
  basename, sanitised to letters, digits, '_', '-', '.').

Malformed files (unreadable, missing keys, wrong shapes, NaN) raise `RecordFormatError` (a
GraspRecordError naming file and key) from the per-file readers; the importers catch it per file
(per record in batched files), list it in the ImportReport and go on, so one bad file loses
nothing else. ``strict=True`` re-raises the first problem instead.

Security: these formats are pickled numpy dicts; loading a pickle can run code, so import only
files from a source you trust.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
from scipy.spatial.transform import Rotation

from ragrasp.errors import GraspRecordError
from ragrasp.hand.constants import BODEX_URDF_ORDER, DGB_JOINT_NAMES, JOINT_NAMES, PALM_OFFSET, POSE_DIM
from ragrasp.hand.pose import from_dgb_pose
from ragrasp.objects.asset import scene_id as make_scene_id
from ragrasp.dataset.manifest import build_manifest
from ragrasp.dataset.schema import UNTYPED, parse_type
from ragrasp.dataset.store import ShardData, make_shard, read_shard, write_shard

FORMATS = ("dgb", "dexonomy", "bodex")
_STAGES = ("pregrasp", "grasp", "squeeze")
_SCALE_TAG = re.compile(r"^scale(\d+)")
_SKIP_DIRS = {"floating", "tabletop", "mesh", "urdf", "coacd", "info", "scene_cfg"}
_IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
_SUCCESS_DIRS = {"succ_collect", "succ_grasp", "succgrasp"}  # Dexonomy / DGB folders of validated grasps


class RecordFormatError(GraspRecordError):
    """A malformed grasp file or record. `reason` is a short code for reports and yield tables."""

    def __init__(self, file: str | os.PathLike, key: str | None, reason: str, message: str, index: int | None = None):
        self.file, self.key, self.reason, self.index = str(file), key, reason, index
        where = f"{file}" + (f", key '{key}'" if key else "") + (f", record {index}" if index is not None else "")
        super().__init__(f"{where}: {message}")


@dataclass
class RejectedRecord:
    """One file or record that was not imported, and why."""

    file: str
    reason: str  # 'unreadable', 'missing_key', 'bad_shape', 'non_finite', 'bad_value', 'joint_limits', ...
    key: str | None = None
    index: int | None = None
    detail: str = ""


@dataclass
class ImportReport:
    """What an import did: counts, the rejected records with reasons, and the shards it touched."""

    format: str
    src: Path
    root: Path
    n_files: int = 0
    converted: int = 0
    rejected: list[RejectedRecord] = field(default_factory=list)
    written: list[str] = field(default_factory=list)  # scene ids written now
    skipped: list[str] = field(default_factory=list)  # scene ids already complete (left alone)

    @property
    def shards(self) -> list[str]:
        return sorted(self.written + self.skipped)

    def reasons(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.rejected:
            out[r.reason] = out.get(r.reason, 0) + 1
        return dict(sorted(out.items()))

    def summary(self) -> str:
        return (f"import:{self.format} {self.src}: {self.n_files} files, {self.converted} grasps converted, "
                f"{len(self.rejected)} rejected {self.reasons()}; shards written {len(self.written)}, "
                f"already complete {len(self.skipped)} under {self.root}")  # fmt: skip


@dataclass
class ConvertedFile:
    """The records of one source file in ragrasp's layout (object frame, palm wrist, our order)."""

    file: str
    record_ids: list[str]
    object_ids: list[str]
    scales: np.ndarray  # (N,)
    pregrasp: np.ndarray  # (N, 29)
    grasp: np.ndarray
    squeeze: np.ndarray
    type_id: int
    source_success: np.ndarray  # (N,) int8
    obj_path: str = ""
    bad: list[RecordFormatError] = field(default_factory=list)  # records dropped inside the file


# --- small helpers -----------------------------------------------------------------------------


def object_id_from_path(path: str) -> str:
    """Deterministic object id from an obj_path / scene_path: the object folder's basename.

    'assets/DGNObj/core-mug-8f55' -> 'core-mug-8f55'; '.../scene_cfg/mug_1/floating/scale006.npy'
    -> 'mug_1' (scale tags and floating/tabletop/mesh-like folders are skipped)."""
    parts = [p for p in re.split(r"[\\/]+", str(path).strip()) if p not in ("", ".", "..")]
    if parts and re.search(r"\.(npy|npz|xml|urdf|obj|stl|yaml|json)$", parts[-1], re.I):
        parts[-1] = parts[-1].rsplit(".", 1)[0]
    while parts and (_SCALE_TAG.match(parts[-1]) or parts[-1].lower() in _SKIP_DIRS):
        parts.pop()
    if not parts:
        raise ValueError(f"no object name in path {path!r}")
    name = re.sub(r"[^A-Za-z0-9_.\-]", "_", parts[-1])
    return "_" + name[1:] if name.startswith(".") else name


def scale_from_tag(path: str) -> float | None:
    """Scale of a DGB / MeshProcess scene tag ('scale006' = 0.06 m, i.e. centimetres) or None."""
    stem = re.split(r"[\\/]+", str(path).rstrip("/\\"))[-1].split(".")[0]
    m = _SCALE_TAG.match(stem)
    return int(m.group(1)) / 100.0 if m else None


def _load_dict(path: Path) -> dict:
    try:
        raw = np.load(path, allow_pickle=True)
        data = raw.item() if isinstance(raw, np.ndarray) and raw.dtype == object and raw.ndim == 0 else None
        if data is None and hasattr(raw, "files"):  # an .npz archive
            data = {k: raw[k] for k in raw.files}
    except Exception as exc:  # noqa: BLE001 - corrupt pickles raise many types
        raise RecordFormatError(path, None, "unreadable", f"not a readable .npy file ({type(exc).__name__}: {exc})")
    if not isinstance(data, dict):
        raise RecordFormatError(path, None, "unreadable", f"expected a pickled dict, got {type(raw).__name__}")
    return data


def _get(data: dict, path: Path, key: str) -> object:
    if key not in data:
        keys = ", ".join(sorted(map(str, data)))[:200]
        raise RecordFormatError(path, key, "missing_key", f"missing key (the file has: {keys})")
    return data[key]


def _array(data: dict, path: Path, key: str, shapes: Sequence[tuple]) -> np.ndarray:
    """data[key] as float64 with one of `shapes` (None = any length)."""
    value = _get(data, path, key)
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise RecordFormatError(path, key, "bad_value", f"not numeric ({exc})") from None
    for shape in shapes:
        if arr.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, arr.shape)):
            return arr
    want = " or ".join(str(tuple("N" if s is None else s for s in sh)) for sh in shapes)
    raise RecordFormatError(path, key, "bad_shape", f"has shape {arr.shape}, expected {want}")


def _text(value: object) -> str:
    arr = np.asarray(value, dtype=object).reshape(-1)
    if not arr.size:
        return ""
    return arr[0].decode() if isinstance(arr[0], bytes) else str(arr[0])


def _field_name(col: int, joint_names: Sequence[str]) -> str:
    if col < 3:
        return f"root position [{col}]"
    if col < 7:
        return f"root quaternion [{col - 3}]"
    return f"joint {joint_names[col - 7]}"


def _record_problem(path: Path, key: str, pose: np.ndarray, index: int | None, joint_names) -> RecordFormatError | None:
    bad = ~np.isfinite(pose)
    if bad.any():
        col = int(np.argwhere(bad.reshape(-1, POSE_DIM))[0][1])
        return RecordFormatError(path, key, "non_finite", f"non-finite value in {_field_name(col, joint_names)}", index)
    if (np.linalg.norm(pose.reshape(-1, POSE_DIM)[:, 3:7], axis=1) < 1e-9).any():
        return RecordFormatError(path, key, "bad_value", "zero root quaternion (w-x-y-z)", index)
    return None


def _obj_pose(data: dict, path: Path) -> np.ndarray:
    if "obj_pose" not in data:
        return _IDENTITY_POSE.copy()
    pose = _array(data, path, "obj_pose", [(7,), (1, 7)]).reshape(7)
    if not np.isfinite(pose).all() or np.linalg.norm(pose[3:]) < 1e-9:
        raise RecordFormatError(path, "obj_pose", "bad_value", f"not a finite pose with a unit quaternion: {pose}")
    return pose


def to_object_frame(poses: np.ndarray, obj_pose: np.ndarray) -> np.ndarray:
    """Hand poses (..., 29) given in a world where the object sits at `obj_pose` -> object frame."""
    if np.array_equal(obj_pose, _IDENTITY_POSE):
        return np.array(poses, dtype=np.float64)
    out = np.array(poses, dtype=np.float64).reshape(-1, POSE_DIM)
    r_obj = Rotation.from_quat(obj_pose[3:], scalar_first=True).inv()
    out[:, :3] = r_obj.apply(out[:, :3] - obj_pose[:3])
    out[:, 3:7] = (r_obj * Rotation.from_quat(out[:, 3:7], scalar_first=True)).as_quat(scalar_first=True)
    return out.reshape(np.shape(poses))


def _dgb_to_ours(poses: np.ndarray, obj_pose: np.ndarray) -> np.ndarray:
    """DGB-root poses (N, ..., 29) -> ragrasp palm-frame poses in the object frame."""
    if not len(poses):
        return np.array(poses, dtype=np.float64)
    return to_object_frame(from_dgb_pose(poses), obj_pose)


def bodex_to_dgb(robot_pose: np.ndarray, order: Sequence[int]) -> np.ndarray:
    """BODex URDF (..., 29) -> DGB MJCF: joints reordered by `order`, t_mj = t_urdf - R [0, 0, 0.034]."""
    arr = np.array(robot_pose, dtype=np.float64)
    out = np.concatenate([arr[..., :7], arr[..., 7:][..., list(order)]], axis=-1)
    flat = out.reshape(-1, POSE_DIM)
    flat[:, :3] -= Rotation.from_quat(flat[:, 3:7], scalar_first=True).apply([0.0, 0.0, PALM_OFFSET])
    return out


def _joint_order(data: dict, path: Path) -> list[int]:
    """Index map file order -> DGB order, from the file's `joint_names` (default BODex URDF order)."""
    names = list(BODEX_URDF_ORDER)
    if "joint_names" in data:
        raw = [str(n) for n in np.asarray(data["joint_names"], dtype=object).reshape(-1)]
        names = [re.sub(r"^(rh_|lh_)", "", n) for n in raw]
        if sorted(names) != sorted(DGB_JOINT_NAMES):
            raise RecordFormatError(path, "joint_names", "bad_value", f"not the 22 Shadow Hand joints: {raw}")
    return [names.index(n) for n in DGB_JOINT_NAMES]


# --- per-file readers --------------------------------------------------------------------------


def read_dgb_file(path: str | os.PathLike, record_id: str | None = None, type_id: int = UNTYPED) -> ConvertedFile:
    """One DexGraspBench record (pickled dict with pregrasp/grasp/squeeze_qpos (29,), obj_scale,
    obj_pose (7), obj_path; optional succ_flag, tmpl_name). 22-joint `*_qpos` with a separate
    `*_pose` (7) (older DGB converter output) are accepted too. Raises RecordFormatError."""
    path = Path(path)
    data = _load_dict(path)
    poses = {}
    for stage in _STAGES:
        key = f"{stage}_qpos"
        arr = _array(data, path, key, [(POSE_DIM,), (1, POSE_DIM), (22,)]).reshape(-1)
        if arr.shape == (22,):
            if f"{stage}_pose" not in data:
                raise RecordFormatError(path, key, "bad_shape", f"has 22 joints but there is no '{stage}_pose' (7)")
            arr = np.concatenate([_array(data, path, f"{stage}_pose", [(7,)]), arr])
        problem = _record_problem(path, key, arr, None, DGB_JOINT_NAMES)
        if problem:
            raise problem
        poses[stage] = arr
    scale_arr = _array(data, path, "obj_scale", [(), (1,), (3,)]).reshape(-1)
    if not np.isfinite(scale_arr).all() or (scale_arr <= 0).any() or np.ptp(scale_arr) > 1e-9 * scale_arr[0]:
        raise RecordFormatError(path, "obj_scale", "bad_value", f"expected one positive finite scale, got {scale_arr}")
    obj_path = _text(_get(data, path, "obj_path"))
    try:
        object_id = object_id_from_path(obj_path)
    except ValueError as exc:
        raise RecordFormatError(path, "obj_path", "bad_value", str(exc)) from None
    obj_pose = _obj_pose(data, path)
    tid = parse_type(_text(data["tmpl_name"])) if "tmpl_name" in data else None
    flag = data.get("succ_flag")
    success = -1 if flag is None else int(bool(np.asarray(flag).reshape(-1)[0]))
    conv = {k: _dgb_to_ours(v[None], obj_pose) for k, v in poses.items()}
    return ConvertedFile(str(path), [record_id or path.name], [object_id], scale_arr[:1].copy(), conv["pregrasp"],
                         conv["grasp"], conv["squeeze"], tid if tid is not None else type_id,
                         np.array([success], np.int8), obj_path)  # fmt: skip


def _type_from_folders(rel: Path) -> int | None:
    for part in reversed(rel.parent.parts):
        if re.match(r"^\d+_", part):
            return parse_type(part)
    return None


def read_dexonomy_file(
    path: str | os.PathLike, rel: str | os.PathLike | None = None, type_id: int | None = None,
    base_scale: float | None = None,
) -> ConvertedFile:  # fmt: skip
    """A Dexonomy batched success file: grasp_qpos / squeeze_qpos (N, 29), pregrasp_qpos (N, 29)
    or (N, K, 29) far->near (the last, nearest keyframe is used), scene_scale (N,), scene_path.
    The type comes from the nearest '<id>_<Name>' folder of `rel` unless `type_id` is given; the
    scale is scene_path's tag ('scale006' = 0.06, or `base_scale`) x scene_scale[i]. Files under a
    succ_collect / succ_grasp / succgrasp folder are the source's successes (source_success = 1). Single DX records
    (grasp_qpos (1, 29), pregrasp_qpos (K, 29), obj_scale) are read as N = 1."""
    path = Path(path)
    rel = Path(rel) if rel is not None else Path(path.name)
    data = _load_dict(path)
    grasp = _array(data, path, "grasp_qpos", [(None, POSE_DIM)])
    n = len(grasp)
    squeeze = _array(data, path, "squeeze_qpos", [(n, POSE_DIM)])
    pre = _array(data, path, "pregrasp_qpos", [(n, POSE_DIM), (n, None, POSE_DIM), (None, POSE_DIM)])
    if pre.ndim == 3:
        if pre.shape[1] == 0:
            raise RecordFormatError(path, "pregrasp_qpos", "bad_shape", f"has shape {pre.shape}: no keyframe")
        pre = pre[:, -1]
    elif len(pre) != n:
        if n != 1:
            raise RecordFormatError(path, "pregrasp_qpos", "bad_shape", f"has shape {pre.shape} for {n} grasps")
        pre = pre[-1:]  # a single DX record: (K, 29) keyframes far -> near
    scene_path = _text(_get(data, path, "scene_path"))
    if "scene_scale" in data:
        rel_scale = _array(data, path, "scene_scale", [(n,), (), (1,)]).reshape(-1)
        rel_scale = np.broadcast_to(rel_scale, (n,)) if rel_scale.size == 1 else rel_scale
        base = base_scale if base_scale is not None else scale_from_tag(scene_path)
        if base is None:
            raise RecordFormatError(path, "scene_path", "scale_unknown",
                                    f"no 'scaleXXX' tag in {scene_path!r}; pass base_scale")  # fmt: skip
        scales = base * rel_scale
    else:
        obj_scale = _array(data, path, "obj_scale", [(), (1,), (3,)]).reshape(-1)
        scales = np.full(n, obj_scale[0])
    tid = type_id if type_id is not None else _type_from_folders(rel)
    if tid is None and "tmpl_name" in data:
        tid = parse_type(_text(data["tmpl_name"]))
    if tid is None:
        raise RecordFormatError(path, "folder", "type_unknown",
                                f"no '<id>_<Type>' folder (e.g. '1_Large_Diameter') in {rel.as_posix()!r}")  # fmt: skip
    try:
        object_id = object_id_from_path(scene_path)
    except ValueError as exc:
        raise RecordFormatError(path, "scene_path", "bad_value", str(exc)) from None
    obj_pose = _obj_pose(data, path)
    stages = {"pregrasp": pre, "grasp": grasp, "squeeze": squeeze}
    keep, bad = [], []
    for i in range(n):
        problems = [_record_problem(path, f"{k}_qpos", v[i], i, DGB_JOINT_NAMES) for k, v in stages.items()]
        if not (np.isfinite(scales[i]) and scales[i] > 0):
            problems.append(RecordFormatError(path, "scene_scale", "bad_value", f"scale {scales[i]} is not positive", i))
        problems = [p for p in problems if p]
        if problems:
            bad.append(problems[0])
        else:
            keep.append(i)
    keep = np.array(keep, dtype=int)
    conv = {k: _dgb_to_ours(v[keep], obj_pose) for k, v in stages.items()}
    succ = 1 if _SUCCESS_DIRS & set(path.resolve().parent.parts) else -1
    return ConvertedFile(str(path), [f"{rel.as_posix()}#{i}" for i in keep], [object_id] * len(keep),
                         np.asarray(scales, float)[keep], conv["pregrasp"], conv["grasp"], conv["squeeze"], int(tid),
                         np.full(len(keep), succ, np.int8), scene_path, bad)  # fmt: skip


def _bodex_scale(data: dict, path: Path) -> float:
    if "obj_scale" in data:
        scale = _array(data, path, "obj_scale", [(), (None,), (None, None)]).reshape(-1)
        if scale.size == 0:
            raise RecordFormatError(path, "obj_scale", "bad_shape", "is empty")
        return float(scale[0])
    world = data.get("world_cfg")
    world = world.item() if isinstance(world, np.ndarray) and world.dtype == object and world.ndim == 0 else world
    if isinstance(world, dict) and isinstance(world.get("mesh"), dict) and world["mesh"]:
        first = next(iter(world["mesh"].values()))
        if isinstance(first, dict) and "scale" in first:
            return float(np.asarray(first["scale"], dtype=float).reshape(-1)[0])
    tag = scale_from_tag(_text(data.get("scene_path", "")))
    if tag is None:
        raise RecordFormatError(path, "obj_scale", "scale_unknown",
                                "no obj_scale, world_cfg mesh scale or 'scaleXXX' scene_path tag")  # fmt: skip
    return tag


def read_bodex_file(
    path: str | os.PathLike, rel: str | os.PathLike | None = None, type_id: int = UNTYPED
) -> ConvertedFile:
    """A raw BODex `*_grasp.npy`: robot_pose (1, N, 3, 29) with stages [pregrasp, grasp, squeeze],
    URDF joint order (thumb first, or the file's `joint_names`), URDF root. The scale is
    `obj_scale[0]`, else the world_cfg mesh scale, else scene_path's tag; the object id comes from
    scene_path, else the file's folder (as DGB's converter does)."""
    path = Path(path)
    rel = Path(rel) if rel is not None else Path(path.name)
    data = _load_dict(path)
    robot = _array(data, path, "robot_pose", [(1, None, 3, POSE_DIM)])[0]
    order = _joint_order(data, path)
    scale = _bodex_scale(data, path)
    if not (np.isfinite(scale) and scale > 0):
        raise RecordFormatError(path, "obj_scale", "bad_value", f"scale {scale} is not positive")
    scene_path = _text(data.get("scene_path", ""))
    try:
        object_id = object_id_from_path(scene_path) if scene_path else object_id_from_path(path.parent.name)
    except ValueError as exc:
        raise RecordFormatError(path, "scene_path", "bad_value", str(exc)) from None
    obj_pose = _obj_pose(data, path)
    urdf_names = [DGB_JOINT_NAMES[order.index(k)] for k in range(22)]  # name of each file column
    keep, bad = [], []
    for i in range(len(robot)):
        problem = _record_problem(path, "robot_pose", robot[i], i, urdf_names)
        if problem:
            bad.append(problem)
        else:
            keep.append(i)
    keep = np.array(keep, dtype=int)
    ours = _dgb_to_ours(bodex_to_dgb(robot[keep], order), obj_pose) if len(keep) else robot[:0]
    return ConvertedFile(str(path), [f"{rel.as_posix()}#{i}" for i in keep], [object_id] * len(keep),
                         np.full(len(keep), scale), ours[:, 0], ours[:, 1], ours[:, 2], type_id,
                         np.full(len(keep), -1, np.int8), scene_path, bad)  # fmt: skip


# --- the import driver -------------------------------------------------------------------------


def _limit_problems(cf: ConvertedFile, clip: bool, tol: float) -> tuple[np.ndarray, list[tuple[int, str]]]:
    """Clip pre-grasp/grasp joints into our limits, or list the records outside them."""
    from ragrasp.hand.kinematics import joint_limits

    lo, hi = joint_limits()
    if clip:
        cf.pregrasp[:, 7:] = np.clip(cf.pregrasp[:, 7:], lo, hi)
        cf.grasp[:, 7:] = np.clip(cf.grasp[:, 7:], lo, hi)
        return np.ones(len(cf.grasp), bool), []
    ok = np.ones(len(cf.grasp), bool)
    out: list[tuple[int, str]] = []
    for i in range(len(cf.grasp)):
        for stage in ("pregrasp", "grasp"):
            q = getattr(cf, stage)[i, 7:]
            bad = (q < lo - tol) | (q > hi + tol)
            if bad.any():
                j = int(np.argmax(bad))
                out.append((i, f"{stage} joint {JOINT_NAMES[j]} = {q[j]:.4f} outside [{lo[j]:.3f}, {hi[j]:.3f}]"))
                ok[i] = False
                break
    return ok, out


@dataclass
class _Scene:
    object_id: str
    scale: float
    rows: list[tuple[ConvertedFile, int]] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)
    obj_paths: set[str] = field(default_factory=set)


def _files(src: Path, pattern: str) -> list[Path]:
    if src.is_file():
        return [src]
    if not src.is_dir():
        raise GraspRecordError(f"{src}: import source does not exist")
    return sorted(p for p in src.rglob(pattern) if p.is_file() and not any(s.startswith(".") for s in p.parts))


def _import(fmt: str, src: str | os.PathLike, root: str | os.PathLike, pattern: str,
            reader: Callable[[Path, Path], ConvertedFile], *, clip: bool, limit_tol: float, overwrite: bool,
            strict: bool, update_manifest: bool) -> ImportReport:  # fmt: skip
    src, root = Path(src), Path(root)
    report = ImportReport(fmt, src, root)
    scenes: dict[str, _Scene] = {}
    files = _files(src, pattern)
    report.n_files = len(files)
    base = src if src.is_dir() else src.parent
    for path in files:
        rel = path.relative_to(base)
        try:
            cf = reader(path, rel)
        except RecordFormatError as exc:
            if strict:
                raise
            report.rejected.append(RejectedRecord(str(path), exc.reason, exc.key, exc.index, str(exc)))
            continue
        if strict and cf.bad:
            raise cf.bad[0]
        ok, limit_bad = _limit_problems(cf, clip, limit_tol)
        if strict and limit_bad:
            raise RecordFormatError(path, None, "joint_limits", limit_bad[0][1], limit_bad[0][0])
        for i in range(len(cf.grasp)):
            sid = make_scene_id(cf.object_ids[i], cf.scales[i])
            scene = scenes.setdefault(sid, _Scene(cf.object_ids[i], float(cf.scales[i])))
            scene.obj_paths.add(cf.obj_path)
            if abs(scene.scale - cf.scales[i]) > 1e-9:
                detail = f"scale {cf.scales[i]:g} differs from {scene.scale:g} already stored as scene {sid}"
                report.rejected.append(RejectedRecord(str(path), "scale_conflict", None, i, detail))
            elif not ok[i]:
                detail = next(d for j, d in limit_bad if j == i)
                report.rejected.append(RejectedRecord(str(path), "joint_limits", None, i, detail))
                scene.rejected.append({"record_id": cf.record_ids[i], "type_id": cf.type_id, "stage": "import",
                                       "reason": "joint_limits", "detail": detail})  # fmt: skip
            else:
                scene.rows.append((cf, i))
        for exc in cf.bad:
            report.rejected.append(RejectedRecord(str(path), exc.reason, exc.key, exc.index, str(exc)))
    for sid, scene in sorted(scenes.items()):
        data = _scene_shard(fmt, src, scene)
        report.converted += len(data)
        if write_shard(root, data, overwrite=overwrite):
            report.written.append(sid)
        else:
            report.skipped.append(sid)
    if update_manifest:
        build_manifest(root)
    return report


def _scene_shard(fmt: str, src: Path, scene: _Scene) -> ShardData:
    def pick(attr: str) -> np.ndarray:
        return np.array([getattr(cf, attr)[i] for cf, i in scene.rows]).reshape(len(scene.rows), POSE_DIM)

    return make_shard(
        scene.object_id, scene.scale, pick("pregrasp"), pick("grasp"), pick("squeeze"),
        np.array([cf.type_id for cf, _ in scene.rows], dtype=np.int16), source=f"import:{fmt}",
        record_id=np.array([cf.record_ids[i] for cf, i in scene.rows], dtype=str),
        source_success=np.array([cf.source_success[i] for cf, i in scene.rows], dtype=np.int8),
        rejected=scene.rejected, attrs={"format": fmt, "import_src": str(src), "obj_paths": sorted(scene.obj_paths)},
    )  # fmt: skip


def import_dgb(src: str | os.PathLike, root: str | os.PathLike, *, type_id: int = UNTYPED, clip: bool = False,
               limit_tol: float = 1e-6, overwrite: bool = False, strict: bool = False,
               update_manifest: bool = True) -> ImportReport:  # fmt: skip
    """Import a DexGraspBench `graspdata/` folder (one `.npy` dict per grasp) into the store at `root`.
    Grasps are untyped (0) unless the file has a `tmpl_name` or `type_id` is given."""
    reader = lambda p, rel: read_dgb_file(p, rel.as_posix(), type_id)  # noqa: E731
    return _import("dgb", src, root, "*.npy", reader, clip=clip, limit_tol=limit_tol, overwrite=overwrite,
                   strict=strict, update_manifest=update_manifest)  # fmt: skip


def import_dexonomy(src: str | os.PathLike, root: str | os.PathLike, *, type_id: int | None = None,
                    base_scale: float | None = None, clip: bool = False, limit_tol: float = 1e-6,
                    overwrite: bool = False, strict: bool = False,
                    update_manifest: bool = True) -> ImportReport:  # fmt: skip
    """Import Dexonomy batched success files (e.g. `succ_collect/<id>_<Type>/<obj>/*.npy`)."""
    reader = lambda p, rel: read_dexonomy_file(p, rel, type_id, base_scale)  # noqa: E731
    return _import("dexonomy", src, root, "*.npy", reader, clip=clip, limit_tol=limit_tol, overwrite=overwrite,
                   strict=strict, update_manifest=update_manifest)  # fmt: skip


def import_bodex(src: str | os.PathLike, root: str | os.PathLike, *, type_id: int = UNTYPED, clip: bool = False,
                 limit_tol: float = 1e-6, overwrite: bool = False, strict: bool = False,
                 update_manifest: bool = True) -> ImportReport:  # fmt: skip
    """Import raw BODex output (`**/*_grasp.npy` with robot_pose (1, N, 3, 29)). Untyped by default."""
    reader = lambda p, rel: read_bodex_file(p, rel, type_id)  # noqa: E731
    return _import("bodex", src, root, "*_grasp.npy", reader, clip=clip, limit_tol=limit_tol, overwrite=overwrite,
                   strict=strict, update_manifest=update_manifest)  # fmt: skip


def import_dataset(fmt: str, src: str | os.PathLike, root: str | os.PathLike, **kwargs) -> ImportReport:
    """Dispatch on `fmt` in FORMATS ('dgb', 'dexonomy', 'bodex')."""
    funcs = {"dgb": import_dgb, "dexonomy": import_dexonomy, "bodex": import_bodex}
    if fmt not in funcs:
        raise GraspRecordError(f"unknown import format {fmt!r}; expected one of {FORMATS}")
    return funcs[fmt](src, root, **kwargs)


# --- re-validation in our evaluator ------------------------------------------------------------


@dataclass(frozen=True)
class Revalidation:
    """Our evaluator's verdict on a seeded sample, and its agreement with the source's own flags."""

    n_total: int
    n_sampled: int
    n_success: int
    n_flagged: int  # sampled grasps that carry a source success flag
    n_agree: int
    results: pa.Table  # evaluate_grasp_set output of the sample

    @property
    def agreement(self) -> float:
        return self.n_agree / self.n_flagged if self.n_flagged else float("nan")

    def line(self) -> str:
        agree = (f"agreement with the source's success flags {self.agreement:.1%} ({self.n_agree}/{self.n_flagged})"
                 if self.n_flagged else "no source success flags to compare")  # fmt: skip
        return (f"re-validated {self.n_sampled} of {self.n_total} grasps: {self.n_success} succeed in our "
                f"evaluator; {agree}")  # fmt: skip


def revalidate(
    source: ImportReport | ShardData | Iterable[ShardData] | object,
    lookup,
    n: int = 20,
    seed: int = 0,
    *,
    source_success: np.ndarray | None = None,
    protocol=None,
    workers: int = 1,
    verbose: bool = True,
) -> Revalidation:
    """Evaluate a seeded sample of `n` grasps with `evaluate_grasp_set` and compare with the source.

    `source`: an ImportReport (its shards are read from the store), one or more ShardData, or a
    GraspSet (then pass its flags as `source_success`: 1 / 0 / -1 per grasp, or None).
    `lookup(object_id, scale) -> ObjectAsset` as for the evaluator. Prints the summary line."""
    from ragrasp.sim.evaluator import evaluate_grasp_set
    from ragrasp.sim.grasp_set import GraspSet

    if isinstance(source, ImportReport):
        source = [read_shard(source.root, sid) for sid in source.shards]
    if isinstance(source, ShardData):
        source = [source]
    if isinstance(source, GraspSet):
        grasps = source
        flags = np.full(len(grasps), -1, np.int8) if source_success is None else np.asarray(source_success, np.int8)
    else:
        shards = [s for s in source if len(s)]
        if not shards:
            raise GraspRecordError("revalidate: no grasps to evaluate")
        grasps = GraspSet.concatenate([s.to_grasp_set() for s in shards])
        flags = np.concatenate([s.source_success for s in shards])
    if len(flags) != len(grasps):
        raise GraspRecordError(f"revalidate: {len(flags)} source flags for {len(grasps)} grasps")
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(len(grasps), size=min(n, len(grasps)), replace=False))
    table = evaluate_grasp_set(grasps.subset(idx), lookup, protocol, workers=workers)
    ours = np.asarray(table.column("success").to_pylist(), dtype=bool)
    flagged = flags[idx] >= 0
    agree = int((ours[flagged] == (flags[idx][flagged] == 1)).sum())
    out = Revalidation(len(grasps), len(idx), int(ours.sum()), int(flagged.sum()), agree, table)
    if verbose:
        print(out.line())
    return out
