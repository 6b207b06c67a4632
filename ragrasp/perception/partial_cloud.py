"""Single-view partial point clouds of an object: V seeded floating cameras, 4096 points each.

`render_partial_views(asset, ...)` samples the cameras (`cameras.sample_cameras`), casts every
pixel ray of each view's virtual crop with one backend (`backends`), and subsamples the hits to
exactly `n_points` per view. Points are float32 in the world frame, which is the object frame (the
object sits at the origin with identity pose, as in the grasp scene).

Exactly `n_points`: a view's crop starts at `grid` pixels on its longer side; if it yields fewer
hits than `n_points` (thin objects seen edge-on), the grid is refined
(``grid · sqrt(1.25 · n_points / hits)``, up to `MAX_GRID`) and the view is re-cast with the same
pose. The hits are then subsampled *without* replacement (seeded random per-pixel keys, smallest
keys first, so any prefix of a view is itself a uniform subsample, and backends that agree on the
hit pixels agree on the selection). Only if even `MAX_GRID` gives fewer hits than
`n_points` are they sampled *with* replacement (duplicated points; `PartialViews.n_hits` tells).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from ragrasp.errors import ObjectError
from ragrasp.objects.asset import ObjectAsset
from ragrasp.perception.cameras import (
    DEFAULT_GRID,
    MAX_GRID,
    Camera,
    Intrinsics,
    refit_grid,
    sample_cameras,
    view_seed_sequences,
)

log = logging.getLogger(__name__)

N_VIEWS = 4
N_POINTS = 4096


@dataclass(eq=False)
class PartialViews:
    """V partial views of one scene.

    points: (V, N, 3) float32, world frame [m].
    extrinsics: (V, 4, 4) float64 camera-from-world (`Camera.extrinsic_matrix`).
    intrinsics: (V, 3, 3) float64 K of each view's virtual crop.
    image_sizes: (V, 2) int64 (width, height) of each crop.
    backend: the backend that produced the points ("egl" | "multiray" | "embree").
    seed: the camera/subsample seed.
    n_hits: (V,) int64 pixel hits before subsampling (< N means points were duplicated).
    scene_id: '<object_id>/scaleSSS' when known.
    """

    points: np.ndarray
    extrinsics: np.ndarray
    intrinsics: np.ndarray
    image_sizes: np.ndarray
    backend: str
    seed: int
    n_hits: np.ndarray
    scene_id: str | None = None
    timings_ms: list[float] = field(default_factory=list)

    @property
    def n_views(self) -> int:
        return int(self.points.shape[0])

    @property
    def n_points(self) -> int:
        return int(self.points.shape[1])

    @property
    def camera_positions(self) -> np.ndarray:
        """(V, 3) camera centres in the world frame."""
        rot_t = self.extrinsics[:, :3, :3]  # camera-from-world rotation = Rᵀ
        t = self.extrinsics[:, :3, 3]
        return -np.einsum("vji,vj->vi", rot_t, t)

    def cameras(self) -> list[Camera]:
        return [
            Camera.from_extrinsic(e, Intrinsics.from_matrix(k, int(s[0]), int(s[1])))
            for e, k, s in zip(self.extrinsics, self.intrinsics, self.image_sizes)
        ]


def _cast_view(backend, camera: Camera, asset: ObjectAsset, n_points: int, grid: int):
    idx, pts = backend.cast(camera)
    while len(idx) < n_points and max(camera.intrinsics.width, camera.intrinsics.height) < MAX_GRID:
        hits = max(len(idx), 1)
        new_grid = min(MAX_GRID, int(np.ceil(grid * np.sqrt(1.25 * n_points / hits))) + 1)
        grid = max(new_grid, grid + 1)
        camera = refit_grid(camera, asset, grid)
        idx, pts = backend.cast(camera)
    return camera, idx, pts


def _subsample(hits: np.ndarray, pix: np.ndarray, camera: Camera, n_points: int, rng) -> np.ndarray:
    """Exactly `n_points` of `hits` (float32). Every pixel of the crop gets a seeded random key
    and the hit pixels with the smallest keys are kept, in key order: a uniform subsample without
    replacement that depends on *which* pixels were hit, not on how many, so two backends that
    disagree on a few silhouette pixels still pick (almost) the same pixels. Fewer hits than
    `n_points`: all hits (key order) plus a seeded draw *with* replacement for the rest."""
    keys = rng.random(camera.intrinsics.width * camera.intrinsics.height)[pix]
    order = np.argsort(keys, kind="stable")
    if len(order) < n_points:
        extra = rng.choice(len(order), size=n_points - len(order), replace=True)
        order = np.concatenate([order, order[extra]])
    return hits[order[:n_points]].astype(np.float32)


def render_partial_views(
    asset: ObjectAsset,
    n_views: int = N_VIEWS,
    n_points: int = N_POINTS,
    seed: int = 0,
    backend: str = "auto",
    *,
    grid: int = DEFAULT_GRID,
) -> PartialViews:
    """Render `n_views` seeded partial views of `asset`, exactly `n_points` float32 points each.

    Same (asset, seed, n_points, grid, backend) -> bitwise identical points. View k depends only
    on (seed, k), not on `n_views`. Raises ObjectError if a view sees no surface at all.
    `backend="auto"`: EGL if available; if EGL is unavailable, or fails while rendering, every
    view is (re-)rendered with the no-GL fallback, so one result never mixes backends.
    """
    if n_points < 1:
        raise ValueError(f"n_points must be >= 1, got {n_points}")
    if backend == "auto":
        try:
            return _render(asset, n_views, n_points, seed, "auto", grid)
        except ObjectError:
            raise
        except Exception as exc:  # noqa: BLE001 - a GL failure mid-render: redo all views without GL
            from ragrasp.perception.backends import AUTO_FALLBACK

            log.warning("EGL rendering failed for %s (%s: %s); re-rendering with %s",
                        asset.scene_id, type(exc).__name__, exc, AUTO_FALLBACK)
            return _render(asset, n_views, n_points, seed, AUTO_FALLBACK, grid)
    return _render(asset, n_views, n_points, seed, backend, grid)


def _render(asset, n_views, n_points, seed, backend, grid) -> PartialViews:
    # the renderers (MuJoCo, OpenGL, embree) load here, not with the module: readers of stored views
    # (`perception.store.read_views`, `ragrasp grasp`'s main process) need PartialViews, not a renderer
    from ragrasp.perception.backends import make_backend

    cameras = sample_cameras(asset, n_views, seed, grid=grid)
    _, sub_seqs = view_seed_sequences(seed, n_views)
    points = np.empty((n_views, n_points, 3), dtype=np.float32)
    extr = np.empty((n_views, 4, 4))
    intr = np.empty((n_views, 3, 3))
    sizes = np.empty((n_views, 2), dtype=np.int64)
    n_hits = np.empty(n_views, dtype=np.int64)
    timings = []
    with make_backend(backend, asset) as be:
        for v, (cam, ss) in enumerate(zip(cameras, sub_seqs)):
            t0 = time.perf_counter()
            cam, pix, hits = _cast_view(be, cam, asset, n_points, grid)
            if len(hits) == 0:
                raise ObjectError(
                    f"{asset.object_id}: view {v} (camera at {np.round(cam.position, 3).tolist()}) "
                    "sees no surface; the object mesh is empty or degenerate"
                )
            points[v] = _subsample(hits, pix, cam, n_points, np.random.default_rng(ss))
            timings.append((time.perf_counter() - t0) * 1e3)
            extr[v] = cam.extrinsic_matrix()
            intr[v] = cam.intrinsics.matrix()
            sizes[v] = (cam.intrinsics.width, cam.intrinsics.height)
            n_hits[v] = len(hits)
        used = be.name
    return PartialViews(
        points=points,
        extrinsics=extr,
        intrinsics=intr,
        image_sizes=sizes,
        backend=used,
        seed=int(seed),
        n_hits=n_hits,
        scene_id=asset.scene_id,
        timings_ms=timings,
    )
