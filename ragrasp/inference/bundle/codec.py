"""Lossless, pickle-free packing of the training views a bundle carries (``views.xz``).

Why not plain float32: the views are the bulk of a bundle (the demo's 72 training scenes x 4 views x
4096 points are 14.2 MB, its +Comp model 11.6 MB and DAS selector about 1.4 MB: together over the 25 MB
a shipped bundle may use), and they must stay bit-exact (inverting a retrieved grasp conditions on
them, so grasps from the bundle equal the run's). The float32s are split per coordinate into their
four byte planes, then xz-compressed: the sign / exponent planes, nearly constant for points within
a few centimetres of the origin, shrink to almost nothing. Measured on rendered procedural views:
0.756 of the raw size (deflate of the same planes 0.784, deflate of the raw floats 0.859).
"""

from __future__ import annotations

import lzma

import numpy as np

__all__ = ["pack_views", "unpack_views"]


def pack_views(views: np.ndarray) -> bytes:
    """(S, V, N, 3) float32 -> xz bytes of its (coordinate, byte, point) planes (uint8)."""
    v = np.ascontiguousarray(views, dtype="<f4").reshape(-1, 3)
    planes = np.ascontiguousarray(v.T).view(np.uint8).reshape(3, -1, 4).transpose(0, 2, 1)
    return lzma.compress(np.ascontiguousarray(planes).tobytes(), preset=9)


def unpack_views(blob: bytes, shape: tuple[int, ...]) -> np.ndarray:
    """The exact (S, V, N, 3) float32 views from `pack_views`' bytes and the views' shape."""
    shape = tuple(int(n) for n in shape)
    if len(shape) != 4 or shape[3] != 3 or min(shape) < 0:
        raise ValueError(f"views shape {shape}: expected (scenes, views, points, 3)")
    raw = lzma.decompress(blob)
    m = int(np.prod(shape[:3]))
    if len(raw) != 12 * m:
        raise ValueError(f"{len(raw)} bytes of views for shape {shape}; expected {12 * m}")
    planes = np.frombuffer(raw, np.uint8).reshape(3, 4, m).transpose(0, 2, 1)
    return np.ascontiguousarray(np.ascontiguousarray(planes).view("<f4").reshape(3, m).T).reshape(shape)
