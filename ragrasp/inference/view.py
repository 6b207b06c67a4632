"""The user's object as an `ObjectAsset` to look at, and its rendered partial view.

Its own module, free of torch, because `ragrasp grasp`'s companion process (`ragrasp.inference.companion`)
renders the view and the contact sheet from it while the main process imports torch and loads the run.
"""

from __future__ import annotations

import re
import time

import numpy as np

from ragrasp.inference.inputs import UserObject

__all__ = ["object_id", "render_view", "view_asset"]


def object_id(name: str) -> str:
    """The object id of a user's file name (a store-safe name: letters, digits, ``_ . -``)."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name) or "object"


def view_asset(obj: UserObject, points: np.ndarray | None = None):
    """An ObjectAsset of the user's object for rendering and ray casting: the mesh itself (one part;
    ray casting and pictures do not need convex parts), or for a cloud the convex hull of ``points``
    (its completion), which is all we know of the shape."""
    from ragrasp.objects.asset import ConvexPart, ObjectAsset

    mesh = obj.mesh
    if mesh is None:
        import trimesh

        mesh = trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64))
    lo, hi = mesh.bounds
    return ObjectAsset(object_id(obj.name), "user", 0.5 * float(np.linalg.norm(hi - lo)),
                       (ConvexPart(np.asarray(mesh.vertices), np.asarray(mesh.faces)),), 0.1,
                       {"kind": obj.kind, "path": str(obj.path)})  # fmt: skip


def render_view(obj: UserObject, n_points: int, seed: int) -> None:
    """Render the mesh's seeded partial view into ``obj.points`` (object frame), noting the backend and
    the seconds it took (`view_backend`, `view_seconds`)."""
    from ragrasp.perception.partial_cloud import render_partial_views

    t0 = time.perf_counter()
    views = render_partial_views(view_asset(obj), n_views=1, n_points=n_points, seed=seed)
    obj.points, obj.view_backend = views.points[0], views.backend
    obj.view_seconds = time.perf_counter() - t0
