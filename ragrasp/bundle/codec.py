"""Lossless, pickle-free packing of the training views a bundle carries (``views.npz``).

Why not plain float32: the views are the bulk of a bundle (the demo's 72 training scenes x 4 views x
4096 points are 14.2 MB, its +Comp model 11.6 MB: together over the 25 MB a shipped bundle may use), and
they must stay bit-exact (inverting a retrieved grasp conditions on them, so grasps from the bundle
equal the run's). Splitting the float32s into their four byte planes before deflate lets the
sign / exponent planes, nearly constant for points within a few centimetres of the origin, compress
to almost nothing: about 0.80 of the raw size, measured on demo-profile views (deflate alone: 0.86).
Read back with ``np.load(allow_pickle=False)``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["pack_views", "unpack_views"]


def pack_views(views: np.ndarray) -> dict[str, np.ndarray]:
    """(S, V, N, 3) float32 -> arrays for `np.savez_compressed`: byte planes (4, S*V*N*3) uint8, shape."""
    v = np.ascontiguousarray(views, dtype="<f4")
    return {"byte_planes": np.ascontiguousarray(v.view(np.uint8).reshape(-1, 4).T), "shape": np.asarray(v.shape, np.int64)}


def unpack_views(arrays) -> np.ndarray:
    """The exact (S, V, N, 3) float32 views from `pack_views`' arrays."""
    planes, shape = np.asarray(arrays["byte_planes"]), tuple(int(n) for n in arrays["shape"])
    if planes.dtype != np.uint8 or planes.ndim != 2 or planes.shape[0] != 4 or planes.shape[1] != int(np.prod(shape)):
        raise ValueError(f"byte planes {planes.shape} {planes.dtype} do not hold float32 views of shape {shape}")
    return np.ascontiguousarray(planes.T).view("<f4").reshape(shape)
