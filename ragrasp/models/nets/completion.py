"""PCN-style point-cloud completion (partial view -> complete surface), Chamfer distance in plain torch.

RAGrasp (§3.3) completes every partial observation before encoding it, so that the global
feature used for retrieval (nearest training objects by squared L2) is more view-invariant. The
paper cites PCN; this is a small CPU-sized PCN:

- encoder: PCN's two-stage PointNet, narrower than PCN's (3→128→256, 512→512→1024) to fit a CPU.
  Shared per-point MLP 3→64→128, max-pool → g₁; the per-point features concatenated with g₁
  (256) → 128 → 256, max-pool → Linear → global feature (`feat_dim`).
- coarse decoder: MLP feat → 512 → 512 → 3·`n_coarse` (the coarse, sparse complete cloud).
- folding decoder: every coarse point is copied `fold_grid`² times; each copy gets a 2-D grid offset
  u ∈ [−`grid_size`, `grid_size`]², and a shared MLP on [u, coarse xyz, Linear(feat → `fold_dim`)]
  predicts a residual added to the coarse point. Dense output: `n_coarse`·`fold_grid`² points
  (256·2² = 1024 by default, the same size as the network input so the same 1024-point encoder
  can read partial and completed clouds).

Frames and units: input and output are in the *world frame in metres* (the object frame: the
object's AABB centre is the origin), not centred: the network has to infer where the unseen side
is. Internally coordinates are multiplied by `input_scale` (10, so objects of 0.06–0.12 m
half-diagonal are of order 1) and divided back on output.

Chamfer distance (`chamfer_distance`): symmetric, the average of the two directed mean
nearest-neighbour distances, CD(A,B) = ½(mean_a min_b d(a,b) + mean_b min_a d(a,b)), with d the
Euclidean distance (the "CD-ℓ1" of PoinTr/PCN papers; `squared=True` gives the CD-ℓ2 variant with
d²). Nearest neighbours are searched with a chunked matrix formula under no_grad, then the
distances are recomputed exactly from the gathered neighbours, so the value is exactly 0 for
identical sets and gradients flow to both inputs (no compiled extension).

The trainer is `ragrasp.models.completion`; must not import the generators or the training loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

__all__ = [
    "CompletionConfig",
    "CompletionNet",
    "CompletionOutput",
    "chamfer_distance",
    "complete_points",
    "nearest_sq_dist",
]


# ---------------------------------------------------------------------------------------------
# Chamfer distance


def nearest_sq_dist(a: torch.Tensor, b: torch.Tensor, chunk: int = 1024) -> torch.Tensor:
    """Squared distance from every point of `a` (B,N,3) to its nearest point of `b` (B,M,3) -> (B,N).

    The argmin is found with ‖b‖² − 2a·b (no_grad, `chunk` rows of `a` at a time); the value
    is then recomputed as ‖a − b[argmin]‖², exact and differentiable w.r.t. `a` and `b`.
    """
    if a.ndim != 3 or b.ndim != 3 or a.shape[-1] != b.shape[-1] or a.shape[0] != b.shape[0]:
        raise ValueError(f"expected (B,N,D) and (B,M,D) with equal B and D, got {tuple(a.shape)} and {tuple(b.shape)}")
    if a.shape[1] == 0 or b.shape[1] == 0:
        raise ValueError("Chamfer distance of an empty point set is undefined")
    with torch.no_grad():
        bd = b.detach()
        bt = bd.transpose(1, 2)
        b2 = (bd * bd).sum(-1)[:, None, :]  # (B,1,M); ‖a‖² is constant per row: not needed for argmin
        idx = []
        for s in range(0, a.shape[1], chunk):
            d = torch.baddbmm(b2, a[:, s : s + chunk].detach(), bt, beta=1.0, alpha=-2.0)
            idx.append(d.argmin(-1))
        idx = torch.cat(idx, dim=1)  # (B,N)
    nb = torch.gather(b, 1, idx[..., None].expand(-1, -1, b.shape[-1]))
    return ((a - nb) ** 2).sum(-1)


def _safe_sqrt(x: torch.Tensor) -> torch.Tensor:
    """sqrt with value 0 and gradient 0 at x = 0 (plain sqrt has an infinite gradient there)."""
    pos = x > 0
    return torch.where(pos, torch.sqrt(torch.where(pos, x, torch.ones_like(x))), torch.zeros_like(x))


def chamfer_distance(
    a: torch.Tensor, b: torch.Tensor, *, squared: bool = False, reduction: str = "mean"
) -> torch.Tensor:
    """Symmetric Chamfer distance ½(mean_a min_b d + mean_b min_a d) between point sets.

    a: (N,3) or (B,N,3); b: (M,3) or (B,M,3). squared: use d² instead of the Euclidean d.
    reduction: "mean" (scalar, mean over the batch), "sum" or "none" ((B,) per pair).
    Same units as the points. Zero iff every point of each set is also in the other set.
    """
    if a.ndim == 2 and b.ndim == 2:
        a, b = a[None], b[None]
    d_ab = nearest_sq_dist(a, b)
    d_ba = nearest_sq_dist(b, a)
    if not squared:
        d_ab, d_ba = _safe_sqrt(d_ab), _safe_sqrt(d_ba)
    cd = 0.5 * (d_ab.mean(-1) + d_ba.mean(-1))
    if reduction == "none":
        return cd
    if reduction == "sum":
        return cd.sum()
    if reduction == "mean":
        return cd.mean()
    raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}")


# ---------------------------------------------------------------------------------------------
# network


@dataclass(frozen=True)
class CompletionConfig:
    """Architecture of `CompletionNet` (see the module docstring)."""

    n_coarse: int = 256
    fold_grid: int = 2
    feat_dim: int = 512
    fold_dim: int = 128
    grid_size: float = 0.05  # half-extent of the folding grid, network units (×input_scale) = 5 mm
    input_scale: float = 10.0

    @property
    def n_dense(self) -> int:
        return self.n_coarse * self.fold_grid**2


@dataclass
class CompletionOutput:
    coarse: torch.Tensor  # (B, n_coarse, 3) metres
    dense: torch.Tensor  # (B, n_dense, 3) metres
    feature: torch.Tensor  # (B, feat_dim) the encoder's global feature


class CompletionNet(nn.Module):
    """Partial cloud (B,N,3) in metres -> coarse (B,n_coarse,3) and dense (B,n_dense,3) in metres."""

    def __init__(self, cfg: CompletionConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or CompletionConfig()
        if cfg.n_coarse < 1 or cfg.fold_grid < 1:
            raise ValueError(f"n_coarse and fold_grid must be >= 1, got {cfg.n_coarse}, {cfg.fold_grid}")
        self.enc1 = nn.Sequential(nn.Linear(3, 64), nn.ReLU(), nn.Linear(64, 128))
        self.enc2 = nn.Sequential(nn.Linear(256, 128), nn.ReLU(), nn.Linear(128, 256))
        self.enc_out = nn.Linear(256, cfg.feat_dim)
        self.coarse_mlp = nn.Sequential(
            nn.Linear(cfg.feat_dim, 512), nn.ReLU(), nn.Linear(512, 512), nn.ReLU(), nn.Linear(512, 3 * cfg.n_coarse)
        )
        self.fold_feat = nn.Linear(cfg.feat_dim, cfg.fold_dim)
        self.fold_mlp = nn.Sequential(
            nn.Linear(cfg.fold_dim + 5, cfg.fold_dim), nn.ReLU(),
            nn.Linear(cfg.fold_dim, cfg.fold_dim), nn.ReLU(),
            nn.Linear(cfg.fold_dim, 3),
        )  # fmt: skip
        g = cfg.fold_grid
        lin = torch.linspace(-cfg.grid_size, cfg.grid_size, g) if g > 1 else torch.zeros(1)
        gu, gv = torch.meshgrid(lin, lin, indexing="ij")
        self.register_buffer("grid", torch.stack([gu.reshape(-1), gv.reshape(-1)], -1), persistent=False)

    def encode(self, points: torch.Tensor) -> torch.Tensor:
        """(B,N,3) metres -> (B, feat_dim) global feature."""
        if points.ndim != 3 or points.shape[-1] != 3:
            raise ValueError(f"points must have shape (B, N, 3), got {tuple(points.shape)}")
        x = points * self.cfg.input_scale
        h = self.enc1(x)  # (B,N,128)
        g1 = h.max(dim=1, keepdim=True).values.expand_as(h)
        h = self.enc2(torch.cat([h, g1], -1))
        return self.enc_out(h.max(dim=1).values)

    def forward(self, points: torch.Tensor) -> CompletionOutput:
        cfg = self.cfg
        feat = self.encode(points)
        b = feat.shape[0]
        coarse = self.coarse_mlp(feat).view(b, cfg.n_coarse, 3)  # network units
        g2 = self.grid.shape[0]
        centres = coarse[:, :, None, :].expand(b, cfg.n_coarse, g2, 3)
        grid = self.grid[None, None].expand(b, cfg.n_coarse, g2, 2)
        ff = self.fold_feat(feat)[:, None, None, :].expand(b, cfg.n_coarse, g2, cfg.fold_dim)
        dense = centres + self.fold_mlp(torch.cat([grid, centres, ff], -1))
        s = cfg.input_scale
        return CompletionOutput(coarse=coarse / s, dense=dense.reshape(b, -1, 3) / s, feature=feat)


    def loss(self, batch, generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        """Training loss CD(coarse, target) + fine_weight * CD(dense, target) in network units, and
        its parts in mm (batch: partial (B, N, 3), target (B, M, 3) metres, fine_weight)."""
        partial, target, alpha = batch[0], batch[1], float(batch[2])
        s = self.cfg.input_scale
        out = self(partial)
        cd_c = chamfer_distance(out.coarse * s, target * s)
        cd_d = chamfer_distance(out.dense * s, target * s)
        loss = cd_c + alpha * cd_d
        return loss, {"cd_coarse_mm": float(cd_c.detach()) / s * 1e3, "cd_dense_mm": float(cd_d.detach()) / s * 1e3,
                      "alpha": alpha}  # fmt: skip


@torch.no_grad()
def complete_points(model: CompletionNet, points: np.ndarray | torch.Tensor, batch_size: int = 64) -> np.ndarray:
    """Dense completions (P, n_dense, 3) float32 of partial clouds (P, N, 3), in eval mode, batched."""
    was_training = model.training
    model.eval()
    try:
        pts = torch.as_tensor(np.asarray(points, dtype=np.float32))
        out = [model(pts[s : s + batch_size]).dense for s in range(0, len(pts), batch_size)]
        return torch.cat(out).numpy() if out else np.zeros((0, model.cfg.n_dense, 3), np.float32)
    finally:
        model.train(was_training)
