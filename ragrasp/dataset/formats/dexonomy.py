"""Dexonomy's batched files (e.g. `succ_collect/<id>_<Type>/<object>/*.npy`), one type per folder.

grasp_qpos / squeeze_qpos (N, 29), pregrasp_qpos (N, 29) or (N, K, 29) keyframes far -> near,
scene_scale (N,) relative to scene_path's 'scaleXXX' tag; roots and joints as DexGraspBench's.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ragrasp.dataset.formats._common import (
    SUCCESS_DIRS, ConvertedFile, array_of, dgb_to_ours, get_key, load_dict, obj_pose_of, object_id_from_path,
    record_problem, scale_from_tag, text_of,
)  # fmt: skip
from ragrasp.dataset.schema import parse_type
from ragrasp.errors import RecordFormatError
from ragrasp.hand.constants import DGB_JOINT_NAMES, POSE_DIM

PATTERN = "*.npy"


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
    data = load_dict(path)
    grasp = array_of(data, path, "grasp_qpos", [(None, POSE_DIM)])
    n = len(grasp)
    squeeze = array_of(data, path, "squeeze_qpos", [(n, POSE_DIM)])
    pre = array_of(data, path, "pregrasp_qpos", [(n, POSE_DIM), (n, None, POSE_DIM), (None, POSE_DIM)])
    if pre.ndim == 3:
        if pre.shape[1] == 0:
            raise RecordFormatError(path, "pregrasp_qpos", "bad_shape", f"has shape {pre.shape}: no keyframe")
        pre = pre[:, -1]
    elif len(pre) != n:
        if n != 1:
            raise RecordFormatError(path, "pregrasp_qpos", "bad_shape", f"has shape {pre.shape} for {n} grasps")
        pre = pre[-1:]  # a single DX record: (K, 29) keyframes far -> near
    scene_path = text_of(get_key(data, path, "scene_path"))
    if "scene_scale" in data:
        rel_scale = array_of(data, path, "scene_scale", [(n,), (), (1,)]).reshape(-1)
        rel_scale = np.broadcast_to(rel_scale, (n,)) if rel_scale.size == 1 else rel_scale
        base = base_scale if base_scale is not None else scale_from_tag(scene_path)
        if base is None:
            raise RecordFormatError(path, "scene_path", "scale_unknown",
                                    f"no 'scaleXXX' tag in {scene_path!r}; pass base_scale")  # fmt: skip
        scales = base * rel_scale
    else:
        obj_scale = array_of(data, path, "obj_scale", [(), (1,), (3,)]).reshape(-1)
        scales = np.full(n, obj_scale[0])
    tid = type_id if type_id is not None else _type_from_folders(rel)
    if tid is None and "tmpl_name" in data:
        tid = parse_type(text_of(data["tmpl_name"]))
    if tid is None:
        raise RecordFormatError(path, "folder", "type_unknown",
                                f"no '<id>_<Type>' folder (e.g. '1_Large_Diameter') in {rel.as_posix()!r}")  # fmt: skip
    try:
        object_id = object_id_from_path(scene_path)
    except ValueError as exc:
        raise RecordFormatError(path, "scene_path", "bad_value", str(exc)) from None
    obj_pose = obj_pose_of(data, path)
    stages = {"pregrasp": pre, "grasp": grasp, "squeeze": squeeze}
    keep, bad = [], []
    for i in range(n):
        problems = [record_problem(path, f"{k}_qpos", v[i], i, DGB_JOINT_NAMES) for k, v in stages.items()]
        if not (np.isfinite(scales[i]) and scales[i] > 0):
            problems.append(RecordFormatError(path, "scene_scale", "bad_value", f"scale {scales[i]} is not positive", i))
        problems = [p for p in problems if p]
        if problems:
            bad.append(problems[0])
        else:
            keep.append(i)
    keep = np.array(keep, dtype=int)
    conv = {k: dgb_to_ours(v[keep], obj_pose) for k, v in stages.items()}
    succ = 1 if SUCCESS_DIRS & set(path.resolve().parent.parts) else -1
    return ConvertedFile(str(path), [f"{rel.as_posix()}#{i}" for i in keep], [object_id] * len(keep),
                         np.asarray(scales, float)[keep], conv["pregrasp"], conv["grasp"], conv["squeeze"], int(tid),
                         np.full(len(keep), succ, np.int8), scene_path, bad)  # fmt: skip


def read(path: Path, rel: Path, *, type_id: int | None = None, base_scale: float | None = None,
         **_: object) -> ConvertedFile:  # fmt: skip
    """The format table's entry point."""
    return read_dexonomy_file(path, rel, type_id, base_scale)
