"""DexGraspBench's per-grasp files (`graspdata/<object>/scaleXXX_pose000/<i>.npy`).

One pickled dict per grasp: pregrasp/grasp/squeeze_qpos (29,) in DGB's MJCF root frame and joint
order, obj_scale, obj_pose (7) and obj_path; optional succ_flag (the source's verdict) and
tmpl_name (a Dexonomy type folder, which our exporter writes); ragrasp_record_id (the store's record id,
which our exporter writes so that an export -> import round trip keeps every grasp's identity).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ragrasp.dataset.formats._common import (
    STAGES, ConvertedFile, array_of, dgb_to_ours, get_key, load_dict, obj_pose_of, object_id_from_path, record_problem,
    text_of,
)  # fmt: skip
from ragrasp.dataset.schema import UNTYPED, parse_type
from ragrasp.errors import RecordFormatError
from ragrasp.hand.constants import DGB_JOINT_NAMES, POSE_DIM

PATTERN = "*.npy"


def read_dgb_file(path: str | os.PathLike, record_id: str | None = None, type_id: int = UNTYPED) -> ConvertedFile:
    """One DexGraspBench record (pickled dict with pregrasp/grasp/squeeze_qpos (29,), obj_scale,
    obj_pose (7), obj_path; optional succ_flag, tmpl_name, ragrasp_record_id). The record id is the
    file's ``ragrasp_record_id`` when it has one, else `record_id` (the path under the source). 22-joint `*_qpos` with a separate
    `*_pose` (7) (older DGB converter output) are accepted too. Raises RecordFormatError."""
    path = Path(path)
    data = load_dict(path)
    poses = {}
    for stage in STAGES:
        key = f"{stage}_qpos"
        arr = array_of(data, path, key, [(POSE_DIM,), (1, POSE_DIM), (22,)]).reshape(-1)
        if arr.shape == (22,):
            if f"{stage}_pose" not in data:
                raise RecordFormatError(path, key, "bad_shape", f"has 22 joints but there is no '{stage}_pose' (7)")
            arr = np.concatenate([array_of(data, path, f"{stage}_pose", [(7,)]), arr])
        problem = record_problem(path, key, arr, None, DGB_JOINT_NAMES)
        if problem:
            raise problem
        poses[stage] = arr
    scale_arr = array_of(data, path, "obj_scale", [(), (1,), (3,)]).reshape(-1)
    if not np.isfinite(scale_arr).all() or (scale_arr <= 0).any() or np.ptp(scale_arr) > 1e-9 * scale_arr[0]:
        raise RecordFormatError(path, "obj_scale", "bad_value", f"expected one positive finite scale, got {scale_arr}")
    obj_path = text_of(get_key(data, path, "obj_path"))
    try:
        object_id = object_id_from_path(obj_path)
    except ValueError as exc:
        raise RecordFormatError(path, "obj_path", "bad_value", str(exc)) from None
    obj_pose = obj_pose_of(data, path)
    tid = parse_type(text_of(data["tmpl_name"])) if "tmpl_name" in data else None
    rid = text_of(data["ragrasp_record_id"]) if "ragrasp_record_id" in data else ""
    flag = data.get("succ_flag")
    success = -1 if flag is None else int(bool(np.asarray(flag).reshape(-1)[0]))
    conv = {k: dgb_to_ours(v[None], obj_pose) for k, v in poses.items()}
    return ConvertedFile(str(path), [rid or record_id or path.name], [object_id], scale_arr[:1].copy(), conv["pregrasp"],
                         conv["grasp"], conv["squeeze"], tid if tid is not None else type_id,
                         np.array([success], np.int8), obj_path)  # fmt: skip


def read(path: Path, rel: Path, *, type_id: int | None = None, **_: object) -> ConvertedFile:
    """The format table's entry point (untyped unless the file or `type_id` says otherwise)."""
    return read_dgb_file(path, rel.as_posix(), UNTYPED if type_id is None else type_id)
