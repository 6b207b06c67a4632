"""Export store shards to the DexGraspBench layout, so DGB's tools can evaluate our grasps.

Layout: ``<out>/graspdata/<object_id>/scaleXXX_pose000/<i>.npy``, one pickled dict per grasp with
DGB's input keys (eval_protocol.md section 3): ``obj_path``, ``obj_scale``, ``obj_pose`` (identity:
the store keeps hands in the object frame), ``pregrasp_qpos`` / ``grasp_qpos`` / ``squeeze_qpos``
(29,) with the root moved back 0.034 m below the palm and the flipped-axis joints negated
(`to_dgb_pose`), joints in the same (MJCF) order. Extra keys DGB ignores: ``tmpl_name`` ('1_Large_Diameter') for typed grasps,
``succ_flag`` when our evaluator ran, ``ragrasp_record_id``. `import_dgb` reads all of these
back, so an export -> import round trip is exact (to float rounding, 1e-15).

XXX follows DGB's tag (scale in cm, 'scale006' = 0.06 m); scales that are not whole centimetres
get a 'p' decimal ('scale8p5' = 0.085 m), the exact value always being the dict's obj_scale.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ragrasp.atomic import atomic_path
from ragrasp.errors import StoreError
from ragrasp.hand.pose import to_dgb_pose
from ragrasp.dataset.schema import UNTYPED, type_folder
from ragrasp.dataset.shard import ShardData
from ragrasp.dataset.store import list_shards, read_shard
from ragrasp.dataset.zarr_io import read_shard_dir

_IDENTITY_POSE = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


def dgb_scale_dir(scale: float) -> str:
    """'scale006_pose000' for 0.06 (DGB's centimetre tag); 'scale8p5_pose000' for 0.085."""
    cm = float(scale) * 100.0
    if abs(cm - round(cm)) < 1e-6:
        return f"scale{int(round(cm)):03d}_pose000"
    return f"scale{f'{cm:.4f}'.rstrip('0').replace('.', 'p')}_pose000"


def _obj_path(data: ShardData, obj_path: str | Callable[[str], str] | None) -> str:
    if callable(obj_path):
        return str(obj_path(data.object_id))
    if obj_path is not None:
        return str(obj_path)
    paths = [p for p in data.attrs.get("obj_paths", []) if p]
    return paths[0] if len(paths) == 1 else data.object_id


def export_shard_dgb(
    shard: ShardData | str | os.PathLike,
    out: str | os.PathLike,
    *,
    obj_path: str | Callable[[str], str] | None = None,
    only_valid: bool = False,
) -> list[Path]:
    """Write one shard (a ShardData or a shard directory) as DGB per-grasp files; returns the paths.

    `obj_path`: the DGB object folder to record (default: the imported obj_path when the shard
    has exactly one, else the object id). Stale numbered files from an earlier export are removed."""
    data = shard if isinstance(shard, ShardData) else read_shard_dir(shard)
    folder = Path(out) / "graspdata" / data.object_id / dgb_scale_dir(data.scale)
    idx = np.flatnonzero(data.valid_mask()) if only_valid else np.arange(len(data))
    roots = {k: to_dgb_pose(getattr(data, k)[idx]) if len(idx) else getattr(data, k)[:0]
             for k in ("pregrasp", "grasp", "squeeze")}  # fmt: skip
    path_value = _obj_path(data, obj_path)
    written = []
    for k, i in enumerate(idx):
        record = {
            "obj_path": path_value, "obj_scale": data.scale, "obj_pose": _IDENTITY_POSE.copy(),
            "pregrasp_qpos": roots["pregrasp"][k], "grasp_qpos": roots["grasp"][k], "squeeze_qpos": roots["squeeze"][k],
            "ragrasp_record_id": str(data.record_id[i]),
        }  # fmt: skip
        if data.type_id[i] != UNTYPED:
            record["tmpl_name"] = type_folder(int(data.type_id[i]))
        if data.evaluated[i]:
            record["succ_flag"] = bool(data.success[i])
        target = folder / f"{k}.npy"
        with atomic_path(target) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, np.array(record, dtype=object), allow_pickle=True)
        written.append(target)
    if folder.is_dir():
        keep = {p.name for p in written}
        for stale in folder.glob("*.npy"):
            if stale.stem.isdigit() and stale.name not in keep:
                stale.unlink()
    return written


def export_dgb(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    scene_ids: list[str] | None = None,
    obj_path: str | Callable[[str], str] | None = None,
    only_valid: bool = False,
) -> dict[str, list[Path]]:
    """Export every complete shard under the dataset `root` (or `scene_ids`) to DGB's layout.

    A `root` that does not exist, is not a directory or holds no complete shard raises StoreError
    (before anything is written): an empty export would look like a dataset with no grasps."""
    root = Path(root)
    if not root.is_dir():
        raise StoreError(f"{root}: no dataset root to export ({'not a directory' if root.exists() else 'does not exist'})")
    sids = list_shards(root) if scene_ids is None else scene_ids
    if not sids:
        raise StoreError(f"{root}: no complete grasp shard under {root / 'shards'} to export")
    return {sid: export_shard_dgb(read_shard(root, sid), out, obj_path=obj_path, only_valid=only_valid)
            for sid in sids}  # fmt: skip
