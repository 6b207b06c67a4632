"""Retrieval of successful grasps (paper eq. 11): S^retr for a test scene and a grasp type.

A `GraspBank` is a grasp store restricted to the indexed training scenes: its *valid* grasps (our
evaluator's verdict where evaluated, else the source's flag) per scene, in stored order (D^succ shards
store the model's likelihood rank order). Two banks matter: D^succ (RAGrasp's GAI) and the Stage 0
dataset itself (the paper's "ground-truth grasps retrieved" ablation row). `retrieve` walks the test
feature's ranking pi_i over the training scenes and takes that type's grasps until ``n_retr`` are found.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ragrasp.dataset.shard import VERDICT_ARRAYS, valid_mask
from ragrasp.dataset.store import is_complete, shard_dir
from ragrasp.dataset.zarr_io import read_arrays
from ragrasp.errors import StoreError
from ragrasp.retrieval.index import RetrievalIndex

__all__ = ["GraspBank", "Retrieved", "retrieve"]


@dataclass(frozen=True)
class Retrieved:
    """Retrieved successes, nearest training scene first: squeeze poses (k, 29), the training scene
    each came from (k,), its distance to the query (k,), the type id."""

    type_id: int
    squeeze: np.ndarray
    scene_ids: np.ndarray
    distances: np.ndarray

    def __len__(self) -> int:
        return len(self.scene_ids)


class GraspBank:
    """Valid grasps of ``root`` for the scenes of ``index`` (read lazily, cached per scene)."""

    def __init__(self, root: str | os.PathLike, index: RetrievalIndex):
        self.root, self.index = Path(root), index
        self._cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def grasps(self, scene_id: str) -> tuple[np.ndarray, np.ndarray]:
        """(squeeze (n, 29), type_id (n,)) of a scene's valid grasps; empty when it has no shard."""
        if scene_id not in self._cache:
            try:  # only the arrays retrieval uses: a fifth of a full read, the shard opened once
                a, _ = read_arrays(shard_dir(self.root, scene_id), ("squeeze", "type_id", *VERDICT_ARRAYS))
            except StoreError:
                if is_complete(self.root, scene_id):
                    raise  # a complete shard that cannot be read is an error, not "no grasps"
                a = None
            if a is None:
                self._cache[scene_id] = (np.zeros((0, 29)), np.zeros(0, np.int64))
            else:
                valid = valid_mask(*(a[k] for k in VERDICT_ARRAYS))
                self._cache[scene_id] = (a["squeeze"][valid], a["type_id"][valid].astype(np.int64))
        return self._cache[scene_id]

    def count(self) -> int:
        return sum(len(self.grasps(s)[1]) for s in self.index.scene_ids)


def retrieve(bank: GraspBank, query_feature: np.ndarray, type_id: int, n_retr: int,
             exclude_objects: tuple[str, ...] = ()) -> Retrieved:  # fmt: skip
    """The ``n_retr`` successful grasps of ``type_id`` from the nearest training scenes, in pi order."""
    index = bank.index
    dist = index.distances(np.asarray(query_feature).reshape(-1))
    poses, scenes, dists, need = [], [], [], int(n_retr)
    for i in index.ranking(query_feature, exclude_objects):
        if need <= 0:
            break
        sid = index.scene_ids[i]
        squeeze, types = bank.grasps(sid)
        rows = np.flatnonzero(types == int(type_id))[:need]
        if len(rows):
            poses.append(squeeze[rows])
            scenes += [sid] * len(rows)
            dists += [float(dist[i])] * len(rows)
            need -= len(rows)
    return Retrieved(int(type_id), np.concatenate(poses) if poses else np.zeros((0, 29)), np.asarray(scenes, dtype=str),
                     np.asarray(dists, dtype=np.float64))  # fmt: skip
