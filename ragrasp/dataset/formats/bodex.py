"""BODex's raw output (`**/*_grasp.npy`): robot_pose (1, N, 3, 29), stages [pregrasp, grasp, squeeze].

URDF joint order (thumb first, or the file's own `joint_names`) and URDF root; converted to
DexGraspBench's MJCF convention first (as DGB's own converter does), then to ours.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ragrasp.dataset.formats._common import (
    ConvertedFile, array_of, bodex_to_dgb, dgb_to_ours, joint_order, load_dict, obj_pose_of, object_id_from_path,
    record_problem, scale_from_tag, text_of,
)  # fmt: skip
from ragrasp.dataset.schema import UNTYPED
from ragrasp.errors import RecordFormatError
from ragrasp.hand.constants import DGB_JOINT_NAMES, POSE_DIM

PATTERN = "*_grasp.npy"


def _bodex_scale(data: dict, path: Path) -> float:
    if "obj_scale" in data:
        scale = array_of(data, path, "obj_scale", [(), (None,), (None, None)]).reshape(-1)
        if scale.size == 0:
            raise RecordFormatError(path, "obj_scale", "bad_shape", "is empty")
        return float(scale[0])
    world = data.get("world_cfg")
    world = world.item() if isinstance(world, np.ndarray) and world.dtype == object and world.ndim == 0 else world
    if isinstance(world, dict) and isinstance(world.get("mesh"), dict) and world["mesh"]:
        first = next(iter(world["mesh"].values()))
        if isinstance(first, dict) and "scale" in first:
            return float(np.asarray(first["scale"], dtype=float).reshape(-1)[0])
    tag = scale_from_tag(text_of(data.get("scene_path", "")))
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
    data = load_dict(path)
    robot = array_of(data, path, "robot_pose", [(1, None, 3, POSE_DIM)])[0]
    order = joint_order(data, path)
    scale = _bodex_scale(data, path)
    if not (np.isfinite(scale) and scale > 0):
        raise RecordFormatError(path, "obj_scale", "bad_value", f"scale {scale} is not positive")
    scene_path = text_of(data.get("scene_path", ""))
    try:
        object_id = object_id_from_path(scene_path) if scene_path else object_id_from_path(path.parent.name)
    except ValueError as exc:
        raise RecordFormatError(path, "scene_path", "bad_value", str(exc)) from None
    obj_pose = obj_pose_of(data, path)
    urdf_names = [DGB_JOINT_NAMES[order.index(k)] for k in range(22)]  # name of each file column
    keep, bad = [], []
    for i in range(len(robot)):
        problem = record_problem(path, "robot_pose", robot[i], i, urdf_names)
        if problem:
            bad.append(problem)
        else:
            keep.append(i)
    keep = np.array(keep, dtype=int)
    ours = dgb_to_ours(bodex_to_dgb(robot[keep], order), obj_pose) if len(keep) else robot[:0]
    return ConvertedFile(str(path), [f"{rel.as_posix()}#{i}" for i in keep], [object_id] * len(keep),
                         np.full(len(keep), scale), ours[:, 0], ours[:, 1], ours[:, 2], type_id,
                         np.full(len(keep), -1, np.int8), scene_path, bad)  # fmt: skip


def read(path: Path, rel: Path, *, type_id: int | None = None, **_: object) -> ConvertedFile:
    """The format table's entry point (untyped unless `type_id` is given)."""
    return read_bodex_file(path, rel, UNTYPED if type_id is None else type_id)
