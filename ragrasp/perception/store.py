"""Zarr v3 store of partial views: one self-contained Zarr group per scene.

Layout: ``<root>/<object_id>/scaleSSS.zarr`` (the scene id ``'<object_id>/scaleSSS'`` plus
``.zarr``), each opened through its own `zarr.storage.LocalStore`. Arrays:

- ``points``      (V, N, 3) float32, world frame [m], one chunk per view
- ``extrinsics``  (V, 4, 4) float64, camera-from-world
- ``intrinsics``  (V, 3, 3) float64, K of each virtual crop
- ``image_sizes`` (V, 2)    int64 (width, height)
- ``n_hits``      (V,)      int64 pixel hits before subsampling

Group attributes: ``schema_version`` (= 1), ``complete`` (= True), ``backend``, ``seed``,
``n_views``, ``n_points``, ``scene_id``.

Writes are atomic and idempotent: a scene is written into a hidden temporary sibling directory
(``.scaleSSS.zarr.tmp-<pid>-<rand>``), marked complete last, then renamed into place (a
directory rename within one parent is atomic on POSIX). An existing complete scene is left
untouched unless ``overwrite=True``. A directory without the complete marker (e.g. copied or
written by something else) is never read as valid: `read_views` raises `StoreError` naming the
path, and writers replace it. Crashed writers can leave hidden ``.tmp-`` directories behind;
listing and reading ignore them.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import zarr
from zarr.storage import LocalStore

from ragrasp.atomic import open_group_readonly, publish_dir
from ragrasp.errors import StoreError
from ragrasp.objects.asset import ObjectAsset
from ragrasp.perception.partial_cloud import N_POINTS, N_VIEWS, PartialViews, render_partial_views

SCHEMA_VERSION = 1
SUFFIX = ".zarr"
_COMPONENT = re.compile(r"^[A-Za-z0-9_\-][A-Za-z0-9_.\-]*$")


def scene_dir(root: str | os.PathLike, scene_id: str) -> Path:
    """``<root>/<scene_id>.zarr`` after validating `scene_id` (slash-separated safe names)."""
    parts = str(scene_id).split("/")
    if not scene_id or any(not _COMPONENT.match(p) or p in (".", "..") for p in parts):
        raise StoreError(
            f"invalid scene id {scene_id!r}: expected '<object_id>/scaleSSS' made of "
            "letters, digits, '_', '-', '.' (no empty, hidden or '..' components)"
        )
    return Path(root).joinpath(*parts[:-1], parts[-1] + SUFFIX)


def _open_attrs(path: Path) -> tuple[zarr.Group, dict]:
    if not path.is_dir():
        raise StoreError(f"no stored views at {path}")
    return open_group_readonly(path, "views store")


def _check_attrs(path: Path, attrs: dict) -> None:
    version = attrs.get("schema_version")
    if version != SCHEMA_VERSION:
        raise StoreError(
            f"views store at {path} has schema_version={version!r}; this reader supports "
            f"schema_version={SCHEMA_VERSION} only (re-render it or upgrade ragrasp)"
        )
    if attrs.get("complete") is not True:
        raise StoreError(f"views store at {path} is incomplete (no complete=True marker); re-render it")


def is_complete(root: str | os.PathLike, scene_id: str) -> bool:
    """True when a complete, readable scene of the current schema is stored (never raises StoreError
    for a missing or broken scene)."""
    path = scene_dir(root, scene_id)
    try:
        _check_attrs(path, _open_attrs(path)[1])
    except StoreError:
        return False
    return True


def read_views(root: str | os.PathLike, scene_id: str) -> PartialViews:
    """Read a complete scene. Raises StoreError (with the path) when it is missing, incomplete,
    of an unknown schema version, or inconsistent."""
    path = scene_dir(root, scene_id)
    group, attrs = _open_attrs(path)
    _check_attrs(path, attrs)
    try:
        arrays = {k: np.asarray(group[k][...]) for k in ("points", "extrinsics", "intrinsics", "image_sizes", "n_hits")}
    except Exception as exc:  # noqa: BLE001
        raise StoreError(f"views store at {path} is missing an array: {type(exc).__name__}: {exc}") from exc
    pts = arrays["points"]
    v = pts.shape[0] if pts.ndim == 3 else -1
    if (
        pts.ndim != 3
        or pts.shape[2] != 3
        or pts.dtype != np.float32
        or arrays["extrinsics"].shape != (v, 4, 4)
        or arrays["intrinsics"].shape != (v, 3, 3)
        or arrays["image_sizes"].shape != (v, 2)
        or arrays["n_hits"].shape != (v,)
        or attrs.get("n_views") != v
        or attrs.get("n_points") != pts.shape[1]
    ):
        raise StoreError(
            f"views store at {path} is inconsistent: points {pts.shape} {pts.dtype}, extrinsics "
            f"{arrays['extrinsics'].shape}, intrinsics {arrays['intrinsics'].shape}, attrs "
            f"n_views={attrs.get('n_views')} n_points={attrs.get('n_points')}"
        )
    return PartialViews(
        points=pts,
        extrinsics=arrays["extrinsics"].astype(np.float64),
        intrinsics=arrays["intrinsics"].astype(np.float64),
        image_sizes=arrays["image_sizes"].astype(np.int64),
        backend=str(attrs.get("backend")),
        seed=int(attrs.get("seed")),
        n_hits=arrays["n_hits"].astype(np.int64),
        scene_id=str(attrs.get("scene_id", scene_id)),
    )


def _write_group(path: Path, views: PartialViews, scene_id: str) -> None:
    group = zarr.open_group(store=LocalStore(path), mode="w", zarr_format=3)
    v, n, _ = views.points.shape
    data = {
        "points": (np.ascontiguousarray(views.points, dtype=np.float32), (1, n, 3)),
        "extrinsics": (np.asarray(views.extrinsics, dtype=np.float64), (v, 4, 4)),
        "intrinsics": (np.asarray(views.intrinsics, dtype=np.float64), (v, 3, 3)),
        "image_sizes": (np.asarray(views.image_sizes, dtype=np.int64), (v, 2)),
        "n_hits": (np.asarray(views.n_hits, dtype=np.int64), (v,)),
    }
    for name, (arr, chunks) in data.items():
        za = group.create_array(name, shape=arr.shape, dtype=arr.dtype, chunks=chunks)
        za[...] = arr
    group.attrs.update(
        {
            "schema_version": SCHEMA_VERSION,
            "scene_id": scene_id,
            "backend": views.backend,
            "seed": int(views.seed),
            "n_views": int(v),
            "n_points": int(n),
            "complete": False,
        }
    )
    group.attrs["complete"] = True  # the marker goes last


def write_views(
    root: str | os.PathLike,
    views: PartialViews,
    *,
    scene_id: str | None = None,
    overwrite: bool = False,
) -> bool:
    """Store `views` under `scene_id` (default `views.scene_id`). Returns True if written, False
    if a complete scene already existed (then nothing on disk changes) and `overwrite` is False.
    An incomplete or unreadable directory at the target is replaced."""
    sid = scene_id if scene_id is not None else views.scene_id
    if not sid:
        raise StoreError("write_views needs a scene_id (views.scene_id is empty)")
    pts = np.asarray(views.points)
    if pts.ndim != 3 or pts.shape[2] != 3:
        raise StoreError(f"views.points must be (V, N, 3), got {pts.shape} for scene {sid!r}")
    path = scene_dir(root, sid)
    return publish_dir(path, lambda tmp: _write_group(tmp, views, sid), overwrite=overwrite,
                       is_complete=lambda: is_complete(root, sid))  # fmt: skip


def list_scenes(root: str | os.PathLike, *, include_incomplete: bool = False) -> list[str]:
    """Sorted scene ids under `root` (complete ones only unless `include_incomplete`).
    Hidden temporary directories are never listed."""
    root = Path(root)
    out: list[str] = []
    if not root.is_dir():
        return out
    for dirpath, dirnames, _ in os.walk(root):
        keep = []
        for d in dirnames:
            if d.startswith("."):
                continue
            if d.endswith(SUFFIX):
                rel = Path(dirpath, d).relative_to(root).as_posix()[: -len(SUFFIX)]
                if include_incomplete or is_complete(root, rel):
                    out.append(rel)
            else:
                keep.append(d)
        dirnames[:] = keep  # never descend into a scene's own group
    return sorted(out)


def ensure_views(
    root: str | os.PathLike,
    asset: ObjectAsset,
    *,
    n_views: int = N_VIEWS,
    n_points: int = N_POINTS,
    seed: int = 0,
    backend: str = "auto",
    overwrite: bool = False,
) -> PartialViews:
    """Read `asset`'s stored views, or render and store them if missing or incomplete.

    A complete stored scene whose seed / n_views / n_points (or, for an explicit backend, the
    backend) differ from the request raises StoreError unless `overwrite` (then it is re-rendered).
    """
    sid = asset.scene_id
    if not overwrite and is_complete(root, sid):
        views = read_views(root, sid)
        mismatch = []
        if views.seed != int(seed):
            mismatch.append(f"seed {views.seed} != {seed}")
        if views.n_views != n_views:
            mismatch.append(f"n_views {views.n_views} != {n_views}")
        if views.n_points != n_points:
            mismatch.append(f"n_points {views.n_points} != {n_points}")
        if backend != "auto" and views.backend != backend:
            mismatch.append(f"backend {views.backend!r} != {backend!r}")
        if mismatch:
            raise StoreError(
                f"stored views at {scene_dir(root, sid)} do not match the request ({', '.join(mismatch)}); "
                "pass overwrite=True to re-render"
            )
        return views
    views = render_partial_views(asset, n_views=n_views, n_points=n_points, seed=seed, backend=backend)
    write_views(root, views, scene_id=sid, overwrite=True)
    return views


class ViewStore:
    """The view store under one root as a `ragrasp.store_api.SceneStore` of `PartialViews`
    (the functions above do the work; `MemoryStore(check_id=scene_dir-like)` is its in-memory twin).
    ``ViewStore(root).read`` is also the ``views_for`` callable the datasets take."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    def is_complete(self, scene_id: str) -> bool:
        return is_complete(self.root, scene_id)

    def list(self, *, include_incomplete: bool = False) -> list[str]:
        return list_scenes(self.root, include_incomplete=include_incomplete)

    def read(self, scene_id: str) -> PartialViews:
        return read_views(self.root, scene_id)

    def write(self, scene_id: str, item: PartialViews, *, overwrite: bool = False) -> bool:
        return write_views(self.root, item, scene_id=scene_id, overwrite=overwrite)
