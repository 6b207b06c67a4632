"""Test and smoke-run fixtures: a small synthetic grasp store with views (no simulation).

Owns fixture *data* only; must not import Prefect, the training loop or the generators.
"""

from __future__ import annotations

import os

import numpy as np

from ragrasp.hand.pose import rotation_facing

__all__ = ["synthetic_fixture"]


def synthetic_fixture(
    dataset_root: str | os.PathLike,
    pointcloud_root: str | os.PathLike,
    *,
    n_objects: int = 4,
    scales: tuple[float, ...] = (0.06,),
    type_ids: tuple[int, ...] = (1, 2),
    grasps_per_type: int = 8,
    n_views: int = 2,
    n_points_view: int = 512,
    seed: int = 0,
) -> list[str]:
    """Write a small *synthetic* grasp store and views (boxes ``synthbox_NNN``); returns the scene ids.

    Not physics: each grasp puts the palm against a face of the box (approach along a random signed
    axis, a roll that depends on the type, small noise), joints are a per-type pre-shape plus noise,
    the squeeze closes 0.1 rad further and the pre-grasp is retracted 2 cm with a more open hand.
    Views are random-camera-visible faces of the box surface. Grasps are flagged as source successes
    (source ``synth``), so they are all training data.
    """
    from ragrasp.dataset.shard import make_shard
    from ragrasp.dataset.store import write_shard
    from ragrasp.hand.limits import joint_limits
    from ragrasp.perception.partial_cloud import PartialViews
    from ragrasp.perception.store import write_views

    lo, hi = joint_limits()
    rng = np.random.default_rng(seed)
    scenes = []
    for i in range(n_objects):
        aspect = rng.uniform(0.4, 1.0, size=3)
        for scale in scales:
            half = aspect / np.linalg.norm(aspect) * scale
            oid = f"synthbox_{i:03d}"
            # views: uniform surface samples of the faces a random camera sees
            views = []
            for _ in range(n_views):
                cam = rng.normal(size=3)
                cam /= np.linalg.norm(cam)
                pts = []
                for ax in range(3):
                    for sgn in (-1.0, 1.0):
                        if sgn * cam[ax] <= 0:
                            continue
                        p = rng.uniform(-1, 1, size=(n_points_view, 3)) * half
                        p[:, ax] = sgn * half[ax]
                        pts.append(p)
                pts = np.concatenate(pts)
                views.append(pts[rng.integers(len(pts), size=n_points_view)])
            pv = PartialViews(points=np.asarray(views, np.float32), extrinsics=np.tile(np.eye(4), (n_views, 1, 1)),
                              intrinsics=np.tile(np.eye(3), (n_views, 1, 1)), image_sizes=np.full((n_views, 2), 64),
                              backend="multiray", seed=seed, n_hits=np.full(n_views, n_points_view))  # fmt: skip
            from ragrasp.objects.asset import scene_id as make_scene_id

            sid = make_scene_id(oid, scale)
            write_views(pointcloud_root, pv, scene_id=sid, overwrite=True)
            pre, grasp, squeeze, tids = [], [], [], []
            for t in type_ids:
                shape = np.clip(lo + (hi - lo) * (0.2 + 0.5 * ((t * 0.37) % 1.0)), lo, hi)
                for _ in range(grasps_per_type):
                    ax = rng.integers(3)
                    approach = np.zeros(3)
                    approach[ax] = rng.choice([-1.0, 1.0])
                    approach += rng.normal(scale=0.05, size=3)
                    approach /= np.linalg.norm(approach)
                    R = rotation_facing(approach, t * np.pi / 4 + rng.normal(scale=0.05))
                    reach = float(np.abs(half) @ np.abs(approach))
                    wrist_t = -R @ np.array([0.01, -(0.0111 + reach + 0.002), 0.07])
                    from scipy.spatial.transform import Rotation

                    q = Rotation.from_matrix(R).as_quat(scalar_first=True)
                    j = np.clip(shape + rng.normal(scale=0.05, size=len(lo)), lo, hi)
                    grasp.append(np.concatenate([wrist_t, q, j]))
                    squeeze.append(np.concatenate([wrist_t, q, np.clip(j + 0.1, lo, hi)]))
                    pre.append(np.concatenate([wrist_t - 0.02 * approach, q, np.clip(j - 0.3, lo, hi)]))
                    tids.append(t)
            shard = make_shard(oid, scale, np.array(pre), np.array(grasp), np.array(squeeze), np.array(tids),
                               source="synth", source_success=1)  # fmt: skip
            write_shard(dataset_root, shard, overwrite=True)
            scenes.append(sid)
    return scenes
