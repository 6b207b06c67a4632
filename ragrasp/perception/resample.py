"""Learning-input resampling of partial clouds (as DexLearn: pick a view, resample 1024 points
with replacement, optionally centre them)."""

from __future__ import annotations

import numpy as np


def _as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None:
        raise ValueError("resample needs an explicit rng (np.random.Generator or int seed) to stay reproducible")
    return np.random.default_rng(int(rng))


def resample(
    points: np.ndarray,
    n: int = 1024,
    rng: np.random.Generator | int | None = None,
    *,
    center: bool = False,
) -> np.ndarray:
    """Resample `points` (..., N, 3) to (..., n, 3) float32, uniformly *with* replacement.

    Leading axes (e.g. views) are resampled independently. `rng` is a Generator (advanced in
    place) or an int seed; the same seed gives the same result. `center=True` subtracts each
    output cloud's own mean (DexLearn's optional centring), see `center_points` to get the offset.
    """
    pts = np.asarray(points)
    if pts.ndim < 2 or pts.shape[-1] != 3 or pts.shape[-2] < 1:
        raise ValueError(f"points must have shape (..., N>=1, 3), got {pts.shape}")
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    gen = _as_rng(rng)
    lead = pts.shape[:-2]
    flat = pts.reshape(-1, pts.shape[-2], 3)
    idx = gen.integers(0, flat.shape[1], size=(flat.shape[0], n))
    out = np.take_along_axis(flat, idx[..., None], axis=1).astype(np.float32)
    out = out.reshape(*lead, n, 3)
    if center:
        out, _ = center_points(out)
    return out


def center_points(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(points − mean, mean) per cloud for (..., N, 3) input; float32 points, mean (..., 3)."""
    pts = np.asarray(points, dtype=np.float32)
    mean = pts.mean(axis=-2, dtype=np.float64)
    return (pts - mean[..., None, :]).astype(np.float32), mean


def sample_view(
    views_points: np.ndarray,
    n: int = 1024,
    rng: np.random.Generator | int | None = None,
    *,
    center: bool = False,
) -> tuple[np.ndarray, int]:
    """DexLearn's learning input: choose one of the V views at random, then `resample` it.
    Returns ((n, 3) float32, chosen view index)."""
    pts = np.asarray(views_points)
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise ValueError(f"views_points must have shape (V, N, 3), got {pts.shape}")
    gen = _as_rng(rng)
    view = int(gen.integers(0, pts.shape[0]))
    return resample(pts[view], n, gen, center=center), view
