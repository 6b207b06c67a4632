"""(partial view -> complete surface sample) training pairs for the completion network.

For every scene (object × scale) of an object set:

- complete: `n_complete` (2048) points sampled uniformly on `asset.surface_mesh` with
  `trimesh.sample.sample_surface`, seeded per scene. The surface mesh is the *concatenation* of
  the convex parts (not a boolean union), so for compound objects (e.g. the procedural mallet)
  the faces of one part that lie inside another part are not object surface: samples strictly
  inside another part (by more than `interior_margin_m`) are dropped and replaced (oversampling).
  Faces where two parts only touch (e.g. CoACD cuts) are kept: they are not strictly inside.
- partial: `n_views` rendered views (`perception.render_partial_views`, `n_view_points` each),
  each resampled to `n_partial` (1024) points with replacement (`perception.resample`), seeded
  per (scene, view).

Everything is in the world frame (= object frame, object at the origin), metres, float32, not
centred. Seeds derive from `PairConfig.seed` and the scene id (`derive_seed`), so a scene's
pairs do not depend on which other scenes are in the set; cameras are also seeded per scene by
default (`per_scene_cameras`), so the view directions differ between objects. (The project's
view store `ensure_views` renders every scene with the same seed, i.e. the same camera
directions for all objects; pass `per_scene_cameras=False` to match it.)

Split: by object id, never by scene or view, so no object (at any scale) is in both the train
and the held-out part. Within every object "kind" (`asset.meta['kind']`, else the id without
its trailing _NNN) the ids are ordered by a seeded hash and the first round(fraction · n) go to
held-out (at least one when the kind has ≥ 2 objects and fraction > 0): deterministic, and
stratified so that held-out objects cover the kinds.
"""

from __future__ import annotations

import hashlib
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from ragrasp.objects.asset import ObjectAsset
from ragrasp.perception.partial_cloud import render_partial_views
from ragrasp.perception.resample import resample
from ragrasp.seeds import derive_seed

__all__ = [
    "CompletionPairs",
    "PairConfig",
    "build_pairs",
    "build_pairs_for",
    "object_kind",
    "sample_complete_surface",
    "split_object_ids",
]


@dataclass(frozen=True)
class PairConfig:
    """How pairs are made (see the module docstring); all point counts are per cloud."""

    n_views: int = 8
    n_view_points: int = 4096
    n_partial: int = 1024
    n_complete: int = 2048
    held_out_fraction: float = 0.25
    seed: int = 0
    view_seed: int = 0
    per_scene_cameras: bool = True
    backend: str = "multiray"  # deterministic on every machine ("auto" prefers EGL when present)
    interior_margin_m: float = 5e-4
    views_root: str | None = None  # if set, views are read from / written to this Zarr view store


@dataclass(eq=False)
class CompletionPairs:
    """Pairs of one split. Row i: partial[i] (N,3) -> complete[scene_index[i]] (M,3)."""

    partial: np.ndarray  # (P, n_partial, 3) float32
    complete: np.ndarray  # (S, n_complete, 3) float32, one per scene
    scene_index: np.ndarray  # (P,) int64 into complete / scene_ids
    view_index: np.ndarray  # (P,) int64 view number within its scene
    scene_ids: list[str] = field(default_factory=list)  # (S,)
    object_ids: list[str] = field(default_factory=list)  # (S,)
    split: str = ""

    def __len__(self) -> int:
        return len(self.partial)

    @property
    def targets(self) -> np.ndarray:
        """(P, n_complete, 3): the complete sample of every pair's scene."""
        return self.complete[self.scene_index]

    @property
    def pair_scene_ids(self) -> list[str]:
        return [self.scene_ids[i] for i in self.scene_index]

    @property
    def pair_object_ids(self) -> list[str]:
        return [self.object_ids[i] for i in self.scene_index]


def object_kind(asset_or_id: ObjectAsset | str) -> str:
    if isinstance(asset_or_id, ObjectAsset):
        kind = asset_or_id.meta.get("kind") if isinstance(asset_or_id.meta, dict) else None
        if kind:
            return str(kind)
        oid = asset_or_id.object_id
    else:
        oid = str(asset_or_id)
    return re.sub(r"_\d+$", "", oid)


def _hash_key(seed: int, oid: str) -> str:
    return hashlib.sha256(f"{int(seed)}:{oid}".encode()).hexdigest()


def split_object_ids(
    object_ids: list[str], held_out_fraction: float = 0.25, seed: int = 0, kinds: dict[str, str] | None = None
) -> tuple[list[str], list[str]]:
    """(train ids, held-out ids), disjoint, each sorted; stratified by kind (see module docstring).

    kinds: object id -> kind (default: the id without its trailing _NNN).
    """
    if not 0.0 <= held_out_fraction <= 1.0:
        raise ValueError(f"held_out_fraction must be in [0, 1], got {held_out_fraction}")
    ids = sorted(set(object_ids))
    by_kind: dict[str, list[str]] = defaultdict(list)
    for oid in ids:
        by_kind[(kinds or {}).get(oid) or object_kind(oid)].append(oid)
    held: list[str] = []
    for kind in sorted(by_kind):
        members = sorted(by_kind[kind], key=lambda o: _hash_key(seed, o))
        k = int(round(held_out_fraction * len(members)))
        if held_out_fraction > 0 and k == 0 and len(members) >= 2:
            k = 1
        if held_out_fraction < 1 and k == len(members) and len(members) >= 2:
            k = len(members) - 1
        held.extend(members[:k])
    held_set = set(held)
    return [o for o in ids if o not in held_set], sorted(held_set)


def sample_complete_surface(asset: ObjectAsset, n: int = 2048, seed: int = 0, interior_margin_m: float = 5e-4) -> np.ndarray:
    """(n, 3) float32 uniform surface samples of `asset` (area-weighted), without the parts'
    faces that lie strictly inside another part. Deterministic in (asset, n, seed)."""
    mesh = asset.surface_mesh
    parts = list(asset.parts)
    if len(parts) <= 1:
        pts, _ = trimesh.sample.sample_surface(mesh, n, seed=np.random.default_rng(seed))
        return np.asarray(pts, dtype=np.float32)
    # which part each concatenated face came from
    face_part = np.concatenate([np.full(len(p.faces), i) for i, p in enumerate(parts)])
    hulls = [ConvexHull(np.asarray(p.vertices, dtype=np.float64)).equations for p in parts]
    rng = np.random.default_rng(seed)
    kept: list[np.ndarray] = []
    total = 0
    for _ in range(20):
        pts, fidx = trimesh.sample.sample_surface(mesh, 2 * n, seed=rng)
        src = face_part[fidx]
        interior = np.zeros(len(pts), dtype=bool)
        for j, eq in enumerate(hulls):
            inside_j = (pts @ eq[:, :3].T + eq[:, 3]).max(axis=1) < -interior_margin_m
            interior |= inside_j & (src != j)
        good = np.asarray(pts[~interior])
        kept.append(good)
        total += len(good)
        if total >= n:
            break
    out = np.concatenate(kept)[:n]
    if len(out) < n:
        raise ValueError(f"{asset.scene_id}: could not sample {n} exterior surface points")
    return out.astype(np.float32)


def _views(asset: ObjectAsset, cfg: PairConfig) -> np.ndarray:
    seed = derive_seed(cfg.view_seed, asset.scene_id) if cfg.per_scene_cameras else int(cfg.view_seed)
    if cfg.views_root is not None:
        from ragrasp.perception.store import ensure_views

        views = ensure_views(Path(cfg.views_root), asset, n_views=cfg.n_views, n_points=cfg.n_view_points,
                             seed=seed, backend=cfg.backend)  # fmt: skip
    else:
        views = render_partial_views(asset, n_views=cfg.n_views, n_points=cfg.n_view_points, seed=seed,
                                     backend=cfg.backend)  # fmt: skip
    return views.points


def _build(assets: list[ObjectAsset], cfg: PairConfig, split: str) -> CompletionPairs:
    partial, complete, scene_index, view_index = [], [], [], []
    for s, asset in enumerate(assets):
        sid = asset.scene_id
        complete.append(sample_complete_surface(asset, cfg.n_complete, derive_seed(cfg.seed, "complete:" + sid),
                                                cfg.interior_margin_m))  # fmt: skip
        views = _views(asset, cfg)
        for v in range(views.shape[0]):
            partial.append(resample(views[v], cfg.n_partial, derive_seed(cfg.seed, f"partial:{sid}:{v}")))
            scene_index.append(s)
            view_index.append(v)
    empty = np.zeros((0, cfg.n_partial, 3), np.float32)
    return CompletionPairs(
        partial=np.stack(partial) if partial else empty,
        complete=np.stack(complete) if complete else np.zeros((0, cfg.n_complete, 3), np.float32),
        scene_index=np.asarray(scene_index, dtype=np.int64),
        view_index=np.asarray(view_index, dtype=np.int64),
        scene_ids=[a.scene_id for a in assets],
        object_ids=[a.object_id for a in assets],
        split=split,
    )


def build_pairs(objects, cfg: PairConfig | None = None) -> tuple[CompletionPairs, CompletionPairs]:
    """(train pairs, held-out pairs) for every scene of `objects` (an ObjectSet or an iterable of
    ObjectAsset), split by object id (see the module docstring). Deterministic in (objects, cfg)."""
    cfg = cfg or PairConfig()
    assets = sorted(objects, key=lambda a: a.scene_id)
    kinds = {a.object_id: object_kind(a) for a in assets}
    train_ids, held_ids = split_object_ids(list(kinds), cfg.held_out_fraction, cfg.seed, kinds)
    train_set, held_set = set(train_ids), set(held_ids)
    return (
        _build([a for a in assets if a.object_id in train_set], cfg, "train"),
        _build([a for a in assets if a.object_id in held_set], cfg, "held_out"),
    )



def build_pairs_for(objects, scene_ids, cfg: PairConfig | None = None, split: str = "train") -> CompletionPairs:
    """Pairs of exactly the scenes ``scene_ids`` ('<object_id>/scaleSSS') of `objects`, e.g. the grasp
    model's training scenes, so the completion split equals the grasp split. Raises on an id that
    is not in `objects`. Deterministic in (objects, scene_ids, cfg), like `build_pairs`."""
    cfg = cfg or PairConfig()
    wanted = set(scene_ids)
    assets = sorted((a for a in objects if a.scene_id in wanted), key=lambda a: a.scene_id)
    missing = sorted(wanted - {a.scene_id for a in assets})
    if missing:
        raise ValueError(f"scene ids not in the object set: {missing[:5]}{' ...' if len(missing) > 5 else ''}")
    return _build(assets, cfg, split)
