"""A content fingerprint of a grasp store's valid grasps, read straight from the shards.

Why: the learning flow keys its training cache on the data a model would train on. It used to build
a whole `TrajectoryDataset` (every shard read twice, a views callback, balancing groups) only to
hash its arrays. `valid_grasps_fingerprint` reads just the pose / type / verdict arrays once and
hashes the same bytes in the same order, so it equals `TrajectoryDataset(...).fingerprint()` for the
same root, scenes and types (a test holds the two together) and existing cache keys stay valid.
Imports only the store; must not import torch or the models.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable

import numpy as np

from ragrasp.dataset.shard import VERDICT_ARRAYS, training_rows
from ragrasp.dataset.store import list_shards, shard_dir
from ragrasp.dataset.zarr_io import read_arrays

__all__ = ["valid_grasps_fingerprint"]

_ARRAYS = ("pregrasp", "grasp", "squeeze", "type_id", *VERDICT_ARRAYS)


def valid_grasps_fingerprint(root: str | os.PathLike, scene_ids: Iterable[str] | None = None,
                             types: Iterable[int] | None = None) -> str:  # fmt: skip
    """16 hex digits over (scene ids with valid grasps, their pre-grasp / grasp / squeeze poses as
    float32, their type ids as int64): valid = passed our evaluator, or the source's flag if not
    evaluated; `types` keeps only those grasp types; `scene_ids` defaults to every complete shard."""
    sids = list_shards(root) if scene_ids is None else list(scene_ids)
    kept_ids: list[str] = []
    parts: dict[str, list[np.ndarray]] = {"pregrasp": [], "grasp": [], "squeeze": [], "type_id": []}
    for sid in sids:
        a, _ = read_arrays(shard_dir(root, sid), _ARRAYS)
        keep = training_rows(a, types=types)
        if not keep.any():
            continue
        kept_ids.append(sid)
        for name in ("pregrasp", "grasp", "squeeze"):
            parts[name].append(np.ascontiguousarray(a[name][keep].astype(np.float32)))
        parts["type_id"].append(np.ascontiguousarray(a["type_id"][keep].astype(np.int64)))
    h = hashlib.sha256(json.dumps(kept_ids).encode())
    for name in ("pregrasp", "grasp", "squeeze", "type_id"):
        for arr in parts[name]:
            h.update(arr.tobytes())
    return h.hexdigest()[:16]
