"""The retrieval index: one global feature per *training* scene, searched by squared L2 (eq. 10).

Why a plain (n, F) matrix and brute force: the indexed sets are training scenes (hundreds to a few
thousand), a full (m, n) distance matrix is microseconds to milliseconds on CPU, and exact ranks keep
retrieval deterministic (an approximate index could reorder near-ties between runs).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ragrasp.atomic import atomic_path, write_text

__all__ = ["RetrievalIndex"]

_FEATURES = "features.npy"
_META = "index.json"


@dataclass(frozen=True)
class RetrievalIndex:
    """Training scenes and their global features (float32, one row per scene, same order)."""

    scene_ids: tuple[str, ...]
    object_ids: tuple[str, ...]
    features: np.ndarray

    def __post_init__(self) -> None:
        feats = np.asarray(self.features, dtype=np.float32)
        if feats.ndim != 2 or feats.shape[0] != len(self.scene_ids) or len(self.object_ids) != len(self.scene_ids):
            raise ValueError(f"RetrievalIndex: features {feats.shape} must be (n, F) with n = {len(self.scene_ids)} "
                             f"scene ids and {len(self.object_ids)} object ids")  # fmt: skip
        if not np.isfinite(feats).all():
            raise ValueError("RetrievalIndex: features contain NaN or inf")
        if len(set(self.scene_ids)) != len(self.scene_ids):
            raise ValueError("RetrievalIndex: duplicate scene ids")
        object.__setattr__(self, "scene_ids", tuple(self.scene_ids))
        object.__setattr__(self, "object_ids", tuple(self.object_ids))
        object.__setattr__(self, "features", feats)

    def __len__(self) -> int:
        return len(self.scene_ids)

    @property
    def dim(self) -> int:
        return int(self.features.shape[1])

    def distances(self, query: np.ndarray) -> np.ndarray:
        """M_ij = ||q_i - f_j||^2 for queries (m, F) (or one (F,)) -> (m, n) (or (n,)), float64."""
        q = np.asarray(query, dtype=np.float64)
        single = q.ndim == 1
        q = np.atleast_2d(q)
        if q.shape[1] != self.dim:
            raise ValueError(f"query features have dimension {q.shape[1]}, the index has {self.dim}")
        f = self.features.astype(np.float64)
        d = (q * q).sum(1)[:, None] + (f * f).sum(1)[None, :] - 2.0 * q @ f.T
        d = np.maximum(d, 0.0)
        return d[0] if single else d

    def ranking(self, query: np.ndarray, exclude_objects: Iterable[str] = ()) -> np.ndarray:
        """pi_i: indices into `scene_ids` by ascending distance (stable: ties keep index order), without
        any scene of an excluded object (leave-self-out excludes the query's own object, all scales)."""
        d = self.distances(np.asarray(query).reshape(-1))
        order = np.argsort(d, kind="stable")
        excluded = set(exclude_objects)
        if excluded:
            order = order[[self.object_ids[i] not in excluded for i in order]]
        return order

    def save(self, directory: str | os.PathLike) -> Path:
        """``features.npy`` + ``index.json`` in ``directory``, each written atomically."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        with atomic_path(directory / _FEATURES) as tmp:
            with open(tmp, "wb") as fh:
                np.save(fh, self.features)
        meta = {"scene_ids": list(self.scene_ids), "object_ids": list(self.object_ids), "dim": self.dim}
        write_text(json.dumps(meta, indent=1), directory / _META)
        return directory

    @classmethod
    def load(cls, directory: str | os.PathLike) -> "RetrievalIndex":
        directory = Path(directory)
        try:
            meta = json.loads((directory / _META).read_text())
            feats = np.load(directory / _FEATURES, allow_pickle=False)
        except FileNotFoundError as exc:
            raise FileNotFoundError(f"{directory}: not a retrieval index ({exc.filename} missing)") from None
        return cls(tuple(meta["scene_ids"]), tuple(meta["object_ids"]), feats)
