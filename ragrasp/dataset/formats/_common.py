"""Helpers every peer-format reader shares: loading pickled dicts, typed key access with errors
that name file and key, object ids and scales from paths, and the frame conversions to ragrasp's
canonical 29-vector (palm-frame wrist, our joint order and axes, object frame).

Security: these formats are pickled numpy dicts; loading a pickle can run code, so import only
files from a source you trust.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ragrasp.errors import RecordFormatError
from ragrasp.hand.constants import BODEX_URDF_ORDER, DGB_JOINT_NAMES, PALM_OFFSET, POSE_DIM
from ragrasp.hand.pose import from_dgb_pose

STAGES = ("pregrasp", "grasp", "squeeze")
_SCALE_TAG = re.compile(r"^scale(\d+)")
_SKIP_DIRS = {"floating", "tabletop", "mesh", "urdf", "coacd", "info", "scene_cfg"}
IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
SUCCESS_DIRS = {"succ_collect", "succ_grasp", "succgrasp"}  # Dexonomy / DGB folders of validated grasps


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


def load_dict(path: Path) -> dict:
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


def get_key(data: dict, path: Path, key: str) -> object:
    if key not in data:
        keys = ", ".join(sorted(map(str, data)))[:200]
        raise RecordFormatError(path, key, "missing_key", f"missing key (the file has: {keys})")
    return data[key]


def array_of(data: dict, path: Path, key: str, shapes: Sequence[tuple]) -> np.ndarray:
    """data[key] as float64 with one of `shapes` (None = any length)."""
    value = get_key(data, path, key)
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise RecordFormatError(path, key, "bad_value", f"not numeric ({exc})") from None
    for shape in shapes:
        if arr.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, arr.shape)):
            return arr
    want = " or ".join(str(tuple("N" if s is None else s for s in sh)) for sh in shapes)
    raise RecordFormatError(path, key, "bad_shape", f"has shape {arr.shape}, expected {want}")


def text_of(value: object) -> str:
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


def record_problem(path: Path, key: str, pose: np.ndarray, index: int | None, joint_names) -> RecordFormatError | None:
    bad = ~np.isfinite(pose)
    if bad.any():
        col = int(np.argwhere(bad.reshape(-1, POSE_DIM))[0][1])
        return RecordFormatError(path, key, "non_finite", f"non-finite value in {_field_name(col, joint_names)}", index)
    if (np.linalg.norm(pose.reshape(-1, POSE_DIM)[:, 3:7], axis=1) < 1e-9).any():
        return RecordFormatError(path, key, "bad_value", "zero root quaternion (w-x-y-z)", index)
    return None


def obj_pose_of(data: dict, path: Path) -> np.ndarray:
    if "obj_pose" not in data:
        return IDENTITY_POSE.copy()
    pose = array_of(data, path, "obj_pose", [(7,), (1, 7)]).reshape(7)
    if not np.isfinite(pose).all() or np.linalg.norm(pose[3:]) < 1e-9:
        raise RecordFormatError(path, "obj_pose", "bad_value", f"not a finite pose with a unit quaternion: {pose}")
    return pose


def to_object_frame(poses: np.ndarray, obj_pose: np.ndarray) -> np.ndarray:
    """Hand poses (..., 29) given in a world where the object sits at `obj_pose` -> object frame."""
    if np.array_equal(obj_pose, IDENTITY_POSE):
        return np.array(poses, dtype=np.float64)
    out = np.array(poses, dtype=np.float64).reshape(-1, POSE_DIM)
    r_obj = Rotation.from_quat(obj_pose[3:], scalar_first=True).inv()
    out[:, :3] = r_obj.apply(out[:, :3] - obj_pose[:3])
    out[:, 3:7] = (r_obj * Rotation.from_quat(out[:, 3:7], scalar_first=True)).as_quat(scalar_first=True)
    return out.reshape(np.shape(poses))


def dgb_to_ours(poses: np.ndarray, obj_pose: np.ndarray) -> np.ndarray:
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


def joint_order(data: dict, path: Path) -> list[int]:
    """Index map file order -> DGB order, from the file's `joint_names` (default BODex URDF order)."""
    names = list(BODEX_URDF_ORDER)
    if "joint_names" in data:
        raw = [str(n) for n in np.asarray(data["joint_names"], dtype=object).reshape(-1)]
        names = [re.sub(r"^(rh_|lh_)", "", n) for n in raw]
        if sorted(names) != sorted(DGB_JOINT_NAMES):
            raise RecordFormatError(path, "joint_names", "bad_value", f"not the 22 Shadow Hand joints: {raw}")
    return [names.index(n) for n in DGB_JOINT_NAMES]
