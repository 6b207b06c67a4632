"""Aggregate metrics over evaluated grasps: GSR, OSR, means and diversity D.

Definitions follow DexGraspBench `statistic.py` / `get_diversity` (specs/eval_protocol.md §2):
means are over *all* evaluated grasps (failures included); OSR counts object x scale scenes;
D is the PC1 explained-variance ratio of the pooled 28-D [translation, axis-angle, 22 joints]
grasp features in the object frame (lower = more diverse).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from scipy.spatial.transform import Rotation
from sklearn.decomposition import PCA

MEAN_COLUMNS = ("pd", "spd", "contact_num", "contact_dist", "cdc", "delta_pos", "delta_angle")


def diversity_features(grasp_poses: np.ndarray) -> np.ndarray:
    """(N, 28) features; objects sit at the identity, so the object frame is the world frame."""
    poses = np.asarray(grasp_poses, dtype=np.float64)
    quats = poses[:, 3:7].copy()
    quats[quats[:, 0] < 0] *= -1.0  # standardise w >= 0 so the angle lies in [0, pi]
    rotvec = Rotation.from_quat(quats, scalar_first=True).as_rotvec()
    return np.concatenate([poses[:, :3], rotvec, poses[:, 7:]], axis=1)


def diversity(grasp_poses: np.ndarray, k: int = 5) -> np.ndarray:
    """Cumulative explained-variance ratios for k = 1..5 (entry 0 is D). NaN if < 2 grasps."""
    feats = diversity_features(grasp_poses)
    if len(feats) < 2 or np.allclose(feats, feats[0]):
        return np.full(k, np.nan)
    ratios = PCA().fit(feats).explained_variance_ratio_
    return np.cumsum(ratios)[:k]


def aggregate(results: pa.Table) -> dict[str, float]:
    """GSR, OSR, number of grasps/scenes, the metric means and D for one results table."""
    n = results.num_rows
    if n == 0:
        return {"n_grasps": 0, "n_scenes": 0, "gsr": float("nan"), "osr": float("nan"), "diversity": float("nan")}
    success = results.column("success").to_numpy(zero_copy_only=False).astype(bool)
    scenes = np.asarray(results.column("scene_id").to_pylist())
    uniq = np.unique(scenes)
    ok_scenes = np.unique(scenes[success])
    out: dict[str, float] = {"n_grasps": n, "n_scenes": len(uniq), "gsr": float(success.mean()),
                             "osr": float(len(ok_scenes) / len(uniq))}  # fmt: skip
    for name in MEAN_COLUMNS:
        out[f"mean_{name}"] = float(pc.mean(results.column(name)).as_py())
    grasp = np.asarray(results.column("grasp").to_pylist())
    out["diversity"] = float(diversity(grasp)[0])
    return out


def per_scene(results: pa.Table) -> pa.Table:
    """Per object x scale: grasps, successes, success rate (the OSR numerator and yield table)."""
    grouped = results.group_by(["scene_id", "object_id", "scale"]).aggregate([("success", "count"), ("success", "sum")])
    grouped = grouped.rename_columns(["scene_id", "object_id", "scale", "n_grasps", "n_success"])
    rate = pc.divide(pc.cast(grouped.column("n_success"), pa.float64()), pc.cast(grouped.column("n_grasps"), pa.float64()))
    return grouped.append_column("success_rate", rate).sort_by("scene_id")
