"""Cross products and Euclidean norms of 3-vectors without numpy's per-call overhead.

Why: Stage 0's fit, SDF queries and force-closure QPs call `np.cross` and `np.linalg.norm` some
100,000 times per scene on small arrays, and most of their cost is argument handling (axis
normalisation, `moveaxis`), not arithmetic (cProfile, Dec 23: 4.4 s of a 47 s four-scene run in
`np.cross` alone). These run the very same floating-point operations in the same order -- `cross3`
is numpy's `a1*b2 - a2*b1, ...`, `norm` is numpy's `sqrt(add.reduce(x*x))` -- so results are
bit-identical (tests/test_synthesis_engine.py compares them on random input).
"""

from __future__ import annotations

import numpy as np

__all__ = ["cross3", "norm"]


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """`np.cross(a, b)` for 3-vectors along the last axis (broadcasting like numpy)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def norm(x: np.ndarray, axis: int = -1, keepdims: bool = False) -> np.ndarray:
    """`np.linalg.norm(x, axis=axis, keepdims=keepdims)` of a real float array."""
    return np.sqrt(np.add.reduce(x * x, axis=axis, keepdims=keepdims))
