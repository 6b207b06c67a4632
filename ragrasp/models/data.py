"""Training data of the grasp generators: the object split, the trajectory data set, balanced
batches as a pure function of (seed, step), and the cache key of a training run.

Data (spec §6): every batch item picks a grasp type uniformly, then a scene (object x scale) among
those holding valid grasps of that type, then one of those grasps (``balance="type_object"``; or
uniformly over all grasps, ``"grasp"``), then one of the scene's partial views, resampled to
``n_points`` with replacement. The draws come from ``numpy.random.default_rng([seed, stream,
step])`` (stream 0: training, 1: the fixed validation batches), so a batch is a pure function of
its key: a resumed run sees exactly the batches it would have seen. Training data = the store's
*valid* grasps (evaluator verdict, else the source's flag).

Must not import the training loop or the generators beyond `GraspBatch`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Iterable
from functools import partial
from pathlib import Path

import numpy as np
import torch

from ragrasp.dataset.fingerprint import valid_grasps_fingerprint
from ragrasp.dataset.store import list_shards
from ragrasp.dataset.torch_dataset import GraspDataset
from ragrasp.models.generators.base import GraspBatch
from ragrasp.models.train_config import TrainConfig

__all__ = ["GraspBatches", "TrajectoryDataset", "batch_indices", "split_scenes", "training_cache_key", "views_reader"]


def _scene_object(scene_id: str) -> str:
    return scene_id.split("/")[0]


def split_scenes(
    dataset_root: str | os.PathLike, held_out_fraction: float = 0.25, seed: int = 0, scene_ids: Iterable[str] | None = None
) -> tuple[list[str], list[str]]:
    """(train scene ids, held-out scene ids), split by *object* (all scales of an object together).

    Uses `ragrasp.models.pairs.split_object_ids` (stratified by object kind, seeded hash order, the
    same split as the completion network's). When stratification holds out nothing (every kind has
    a single object) but there are >= 2 objects, the first ceil(fraction x n) objects in seeded hash
    order are held out instead.
    """
    from ragrasp.models.pairs import split_object_ids

    scenes = sorted(scene_ids) if scene_ids is not None else list_shards(dataset_root)
    objects = sorted({_scene_object(s) for s in scenes})
    _, held = split_object_ids(objects, held_out_fraction, seed)
    if not held and held_out_fraction > 0 and len(objects) >= 2:
        order = sorted(objects, key=lambda o: hashlib.sha256(f"{int(seed)}:{o}".encode()).hexdigest())
        held = order[: max(1, min(len(objects) - 1, math.ceil(held_out_fraction * len(objects))))]
    held_set = set(held)
    return [s for s in scenes if _scene_object(s) not in held_set], [s for s in scenes if _scene_object(s) in held_set]


def views_reader(pointcloud_root: str | os.PathLike) -> Callable[[str], np.ndarray]:
    from ragrasp.perception.store import read_views

    return partial(read_views, Path(pointcloud_root))


class TrajectoryDataset(GraspDataset):
    """`GraspDataset` with all three poses: items are dicts with points (n_points, 3) float32,
    pregrasp / grasp / squeeze (29,) float32 and type_id (int64); `batch` assembles a GraspBatch.

    The same filtering as GraspDataset (valid grasps, ``types``, ``scene_ids``); all scenes' views
    are cached by default (``cache_scenes``). The pre-grasp and squeeze poses are read in the same
    pass over the shards as the grasps (`GraspDataset._extra_poses`)."""

    _extra_poses = ("pregrasp", "squeeze")

    def __init__(
        self,
        root: str | os.PathLike,
        views_for,
        *,
        n_points: int = 1024,
        seed: int = 0,
        only_valid: bool = True,
        types: Iterable[int] | None = None,
        scene_ids: Iterable[str] | None = None,
        cache_scenes: int = 100_000,
    ) -> None:
        types = None if types is None else sorted({int(t) for t in types})
        super().__init__(root, views_for, n_points=n_points, seed=seed, only_valid=only_valid, types=types,
                         scene_ids=scene_ids, cache_scenes=cache_scenes)  # fmt: skip
        self.pregrasps, self.squeezes = self.extra_poses["pregrasp"], self.extra_poses["squeeze"]
        # (type, scene) -> item indices, for type/object-balanced batches
        self.groups: dict[int, dict[int, np.ndarray]] = {}
        for t in np.unique(self.type_ids):
            rows_t = np.flatnonzero(self.type_ids == t)
            self.groups[int(t)] = {int(s): rows_t[self.scene_of[rows_t] == s] for s in np.unique(self.scene_of[rows_t])}

    def fingerprint(self) -> str:
        h = hashlib.sha256()
        h.update(json.dumps(self.scene_ids).encode())
        for arr in (self.pregrasps, self.grasps, self.squeezes, self.type_ids):
            h.update(np.ascontiguousarray(arr).tobytes())
        return h.hexdigest()[:16]

    def __getitem__(self, index: int) -> dict:
        points, grasp, type_id = super().__getitem__(index)
        return {"points": points, "pregrasp": torch.from_numpy(self.pregrasps[index].copy()), "grasp": grasp,
                "squeeze": torch.from_numpy(self.squeezes[index].copy()), "type_id": type_id}  # fmt: skip

    def batch(self, indices: np.ndarray, rng: np.random.Generator) -> GraspBatch:
        """Items `indices`, each with a view and points drawn from `rng`."""
        idx = np.asarray(indices, dtype=np.int64)
        pts = np.empty((len(idx), self.n_points, 3), np.float32)
        for k, i in enumerate(idx):
            views = self._views(self.scene_ids[self.scene_of[i]])
            view = views[rng.integers(len(views))]
            pts[k] = view[rng.integers(len(view), size=self.n_points)]
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a[idx]))  # noqa: E731
        return GraspBatch(torch.from_numpy(pts), t(self.pregrasps), t(self.grasps), t(self.squeezes), t(self.type_ids))


def batch_indices(data: TrajectoryDataset, batch_size: int, rng: np.random.Generator, balance: str = "type_object") -> np.ndarray:
    """Item indices of one batch (with replacement): type-then-object balanced, or uniform."""
    if len(data) == 0:
        raise ValueError("no grasps to draw a batch from")
    if balance == "grasp":
        return rng.integers(len(data), size=batch_size)
    types = sorted(data.groups)
    out = np.empty(batch_size, np.int64)
    for k in range(batch_size):
        by_scene = data.groups[types[rng.integers(len(types))]]
        scenes = sorted(by_scene)
        rows = by_scene[scenes[rng.integers(len(scenes))]]
        out[k] = rows[rng.integers(len(rows))]
    return out


class GraspBatches:
    """`fit` data: ``batch(step)`` = the balanced batch of key (seed, stream, step) of a data set."""

    def __init__(self, data: TrajectoryDataset, batch_size: int, seed: int, balance: str = "type_object", stream: int = 0):
        self.data, self.batch_size, self.seed, self.balance, self.stream = data, batch_size, seed, balance, stream

    def batch(self, step: int) -> GraspBatch:
        rng = np.random.default_rng([int(self.seed), int(self.stream), int(step)])
        return self.data.batch(batch_indices(self.data, self.batch_size, rng, self.balance), rng)


def training_cache_key(cfg: TrainConfig, dataset_root: str | os.PathLike, scene_ids: Iterable[str] | None = None) -> str:
    """A key for caching a training run on (config, dataset version): the config hash and a hash of
    the valid grasps (poses, types, scene ids) of the store, without reading any point cloud.

    The data part is `ragrasp.dataset.fingerprint.valid_grasps_fingerprint` (one definition, also
    used by the learning flow); it equals ``TrajectoryDataset(...).fingerprint()`` for the same
    root, scenes and types, so keys made by either way match."""
    return f"{cfg.version_hash()}-{valid_grasps_fingerprint(dataset_root, scene_ids, cfg.types)}"
