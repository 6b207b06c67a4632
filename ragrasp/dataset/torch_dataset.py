"""A torch Dataset over the grasp store: (partial point cloud, grasp, type) training samples.

Following DexLearn's recipe (eval_protocol.md section 3): each sample picks one of the scene's
partial views and resamples it to 1024 points with replacement. The choice is seeded by
(seed, epoch, index), so a run is reproducible, every epoch sees other views/points
(`set_epoch`), and DataLoader workers need no shared random state.

Point clouds come from a callable ``views_for(scene_id) -> (V, N, 3)`` array (or an object with a
``.points`` array, e.g. `ragrasp.perception.store.read_views` bound to a root), so this module
does not depend on how the perception stage stores them. With DataLoader workers started by
"spawn", pass a picklable callable (e.g. ``functools.partial(read_views, root / "pointclouds")``).
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from ragrasp.errors import StoreError
from ragrasp.dataset.shard import VERDICT_ARRAYS, training_rows
from ragrasp.dataset.store import list_shards, shard_dir
from ragrasp.dataset.zarr_io import read_arrays

N_POINTS = 1024
ViewsFor = Callable[[str], object]


class GraspDataset(Dataset):
    """Samples ``(points (n_points, 3) float32, grasp (29,) float32, type_id int64)``.

    root: dataset root holding ``shards/``; views_for: scene id -> partial views (V, N, 3);
    only_valid: keep grasps that passed our evaluator (or, if not evaluated, the source's flag);
    types: keep only these type ids; scene_ids: restrict to these scenes (default: all complete);
    cache_scenes: how many scenes' views to keep in memory (per worker process).
    """

    #: further pose arrays to keep per grasp (a subclass's; read in the same pass over the shards)
    _extra_poses: tuple[str, ...] = ()

    def __init__(
        self,
        root: str | os.PathLike,
        views_for: ViewsFor,
        *,
        n_points: int = N_POINTS,
        seed: int = 0,
        only_valid: bool = True,
        types: Iterable[int] | None = None,
        scene_ids: Iterable[str] | None = None,
        cache_scenes: int = 16,
    ) -> None:
        self.root, self.views_for, self.n_points, self.seed = Path(root), views_for, int(n_points), int(seed)
        self.epoch, self._cache_size = 0, int(cache_scenes)
        self._cache: OrderedDict[str, np.ndarray] = OrderedDict()
        sids = list_shards(self.root) if scene_ids is None else list(scene_ids)
        poses = ("grasp", *self._extra_poses)
        kept: dict[str, list[np.ndarray]] = {k: [] for k in (*poses, "type_id")}
        scene_index: list[np.ndarray] = []
        self.scene_ids: list[str] = []
        for sid in sids:
            a, _ = read_arrays(shard_dir(self.root, sid), (*poses, "type_id", *VERDICT_ARRAYS))
            keep = training_rows(a, only_valid=only_valid, types=types)
            if keep.any():
                scene_index.append(np.full(int(keep.sum()), len(self.scene_ids)))
                self.scene_ids.append(sid)
                for k, parts in kept.items():
                    parts.append(a[k][keep])
        pose = lambda k: np.concatenate(kept[k]).astype(np.float32) if kept[k] else np.zeros((0, 29), np.float32)  # noqa: E731
        self.grasps = pose("grasp")
        #: the other poses of the same grasps (`_extra_poses`), row-aligned with `grasps`
        self.extra_poses: dict[str, np.ndarray] = {k: pose(k) for k in self._extra_poses}
        self.type_ids = np.concatenate(kept["type_id"]).astype(np.int64) if kept["type_id"] else np.zeros(0, np.int64)
        self.scene_of = np.concatenate(scene_index) if scene_index else np.zeros(0, np.int64)

    def __len__(self) -> int:
        return len(self.grasps)

    def set_epoch(self, epoch: int) -> None:
        """Draw other views and points from now on (call once per epoch)."""
        self.epoch = int(epoch)

    def _views(self, sid: str) -> np.ndarray:
        if sid in self._cache:
            self._cache.move_to_end(sid)
            return self._cache[sid]
        raw = self.views_for(sid)
        views = np.asarray(getattr(raw, "points", raw), dtype=np.float32)
        if views.ndim != 3 or views.shape[2] != 3 or views.shape[0] == 0 or views.shape[1] == 0:
            raise StoreError(f"views_for({sid!r}) gave an array of shape {views.shape}, expected (V, N, 3), V, N > 0")
        self._cache[sid] = views
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return views

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        index = int(index)
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} grasps")
        views = self._views(self.scene_ids[self.scene_of[index]])
        rng = np.random.default_rng((self.seed, self.epoch, index))
        view = views[rng.integers(len(views))]
        points = view[rng.integers(len(view), size=self.n_points)]
        return torch.from_numpy(points), torch.from_numpy(self.grasps[index].copy()), torch.tensor(self.type_ids[index])
