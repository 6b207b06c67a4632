"""Rotation helpers for the SO(3) flow: quaternion/matrix conversions, uniform sampling, charts.

Conventions
-----------
* Quaternions are real-first (w, x, y, z); q and -q are the same rotation.
* A rotation matrix R (..., 3, 3) has columns c0, c1, c2 (right-handed: c0 x c1 = c2).
* **Measure.** Densities on SO(3) in this package are w.r.t. the Haar measure *normalised to total
  mass 1*, so the uniform distribution has log-density 0 (`uniform_log_prob`). The Riemannian volume
  of SO(3) under the metric in which the geodesic distance is the rotation angle (||w^|| = |w| in
  the chart R exp(w^)) is 8 pi^2; pass ``normalized=False`` to get densities w.r.t. that volume,
  i.e. log p_riemann = log p_haar - log(8 pi^2).

All functions are plain differentiable torch code and keep the input dtype (float32 or float64).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ragrasp.models.device import randn

#: log of the Riemannian volume of SO(3) (8 pi^2) under the angle metric.
LOG_SO3_VOLUME = math.log(8.0 * math.pi**2)


def quat_to_matrix(q: Tensor) -> Tensor:
    """(..., 4) quaternion (w, x, y, z), any non-zero norm -> (..., 3, 3) rotation matrix."""
    q = q / q.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    rows = (
        1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
        2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
        2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy),
    )  # fmt: skip
    return torch.stack(rows, dim=-1).reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: Tensor) -> Tensor:
    """(..., 3, 3) rotation matrix -> (..., 4) unit quaternion (w, x, y, z).

    Shepperd's method: of the four algebraically equivalent formulas, the one with the largest
    pivot (4w^2, 4x^2, 4y^2 or 4z^2) is used, so the result is accurate for every rotation,
    including half-turns. Differentiable (the unused branches are clamped, never NaN). The sign of
    the result is whatever the chosen branch gives; the caller must treat q and -q as equal.
    """
    m = R
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    pivots = torch.stack(
        (1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22), dim=-1
    )
    tiny = 1e-12 if R.dtype == torch.float64 else 1e-8
    root = torch.sqrt(pivots.clamp_min(tiny))  # = 2|w|, 2|x|, 2|y|, 2|z|
    r0, r1, r2, r3 = root.unbind(-1)
    a, b, c = m21 - m12, m02 - m20, m10 - m01  # 4w x, 4w y, 4w z
    d, e, f = m01 + m10, m02 + m20, m12 + m21  # 4xy, 4xz, 4yz
    cand = torch.stack(
        (
            torch.stack((r0 * r0, a, b, c), dim=-1) / (2 * r0[..., None]),
            torch.stack((a, r1 * r1, d, e), dim=-1) / (2 * r1[..., None]),
            torch.stack((b, d, r2 * r2, f), dim=-1) / (2 * r2[..., None]),
            torch.stack((c, e, f, r3 * r3), dim=-1) / (2 * r3[..., None]),
        ),
        dim=-2,
    )  # (..., 4 branches, 4)
    idx = pivots.argmax(dim=-1)
    q = torch.take_along_dim(cand, idx[..., None, None].expand(idx.shape + (1, 4)), dim=-2).squeeze(-2)
    return q / q.norm(dim=-1, keepdim=True)


def random_quaternion(
    shape: tuple[int, ...] | int,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Tensor:
    """Unit quaternions (*shape, 4), uniform on S^3 (normalised Gaussian), hence Haar on SO(3)."""
    if isinstance(shape, int):
        shape = (shape,)
    q = randn(tuple(shape) + (4,), generator, dtype, device)  # drawn on the generator's device, then moved
    # a Gaussian 4-vector of norm < 1e-6 has probability ~1e-25; guard anyway
    q = torch.where(q.norm(dim=-1, keepdim=True) < 1e-6, torch.ones_like(q), q)
    return q / q.norm(dim=-1, keepdim=True)


def random_rotation(
    shape: tuple[int, ...] | int,
    generator: torch.Generator | None = None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> Tensor:
    """Rotation matrices (*shape, 3, 3) drawn uniformly (Haar) on SO(3)."""
    return quat_to_matrix(random_quaternion(shape, generator, dtype, device))


def uniform_log_prob(R: Tensor, normalized: bool = True) -> Tensor:
    """Log-density (...,) of the uniform distribution on SO(3) at R (..., 3, 3).

    0 w.r.t. Haar measure of total mass 1 (the convention of this package); -log(8 pi^2)
    w.r.t. the Riemannian volume (``normalized=False``).
    """
    value = 0.0 if normalized else -LOG_SO3_VOLUME
    return torch.full(R.shape[:-2], value, dtype=R.dtype, device=R.device)


def hat(w: Tensor) -> Tensor:
    """(..., 3) -> (..., 3, 3) skew-symmetric matrix with hat(w) v = w x v."""
    x, y, z = w.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack((o, -z, y, z, o, -x, -y, x, o), dim=-1).reshape(w.shape[:-1] + (3, 3))


def vee(W: Tensor) -> Tensor:
    """Inverse of `hat` for the skew part: (..., 3, 3) -> (..., 3) from (W - W^T)/2."""
    a, b, c = W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]
    return 0.5 * torch.stack((a, b, c), dim=-1)


def exp_map(w: Tensor) -> Tensor:
    """Rodrigues: axis-angle vector (..., 3) -> rotation matrix exp(hat(w)) (..., 3, 3)."""
    theta2 = (w * w).sum(-1)
    theta = torch.sqrt(theta2.clamp_min(1e-300 if w.dtype == torch.float64 else 1e-30))
    small = theta2 < 1e-8
    a = torch.where(small, 1 - theta2 / 6, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24, (1 - torch.cos(theta)) / theta2.clamp_min(1e-30))
    K = hat(w)
    eye = torch.eye(3, dtype=w.dtype, device=w.device).expand(K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def rotation_angle(R: Tensor) -> Tensor:
    """Angle (...,) in [0, pi] of a rotation; accurate near 0 (atan2 of sin and cos parts)."""
    s = vee(R).norm(dim=-1)
    c = 0.5 * (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1)
    return torch.atan2(s, c)


def log_map(R: Tensor) -> Tensor:
    """Axis-angle vector (..., 3) of R (..., 3, 3); valid away from half-turns (angle < pi - 1e-3)."""
    theta = rotation_angle(R)
    v = vee(R)  # = sin(theta) * axis
    small = theta < 1e-4
    factor = torch.where(small, 1 + theta * theta / 6, theta / torch.sin(theta).clamp_min(1e-30))
    return factor[..., None] * v


def geodesic_angle(R1: Tensor, R2: Tensor) -> Tensor:
    """Geodesic distance (...,) in radians between rotations: the angle of R1^T R2."""
    return rotation_angle(R1.transpose(-1, -2) @ R2)


def orthonormality_error(R: Tensor) -> Tensor:
    """max |R^T R - I| per matrix (...,); a sanity check for drift."""
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    return (R.transpose(-1, -2) @ R - eye).abs().amax(dim=(-1, -2))
