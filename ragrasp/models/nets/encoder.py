"""Object encoder: one global feature f per point cloud (flow conditioning, retrieval, DAS).

Deviation from the paper. RAGrasp/DexLearn encode the cloud with a MinkowskiEngine MinkUNet14
(sparse 3-D convolutions on 5 mm voxels, 1024-d output, mean-pooled; spec §3.1). MinkowskiEngine
(and the other sparse-conv libraries: torchsparse, spconv) are compiled CUDA/C++ extensions with
no CPU wheel on PyPI; building one needs a CUDA toolchain that this CPU-only project does not
have. So this is a plain-torch PointNet++-style encoder ("PointNet++-lite") instead:

- set abstraction 1: farthest-point sampling (FPS) of `n_centres[0]` centres from the input, k
  nearest neighbours (`k_neighbours[0]`) of each centre, a shared MLP on the neighbours' offsets
  from their centre, max-pooled per centre;
- set abstraction 2: the same on the level-1 centres, with [offset, level-1 feature] as input;
- global: a shared MLP on [absolute level-2 centre, level-2 feature], max-pooled over centres,
  then Linear → `out_dim`, then (default) a LayerNorm without affine parameters.

k-NN grouping instead of PointNet++'s ball query: it needs no radius tuned to the object scale
and every group has exactly k members (no padding), which keeps it simple on CPU. Like PointNet
(not like a voxel CNN) it is exactly invariant to the order of the input points, up to
float-rounding: FPS starts from the point with the largest score x + π·y + e·z (an order-free
choice; duplicated points tie only with themselves), and every pooling is a max.

Input and centring convention: points (B, N, 3) in metres in the **world frame, not centred** (as
DexLearn: no centring for floating objects). With the object at the origin, the absolute position
of the cloud is information the flow needs (its translations live in the same world frame), and
it enters through the global MLP's absolute centre coordinates. `center=True` subtracts each
cloud's own mean first (a translation-invariant descriptor; the mean is then lost). Coordinates
are multiplied by `input_scale` (10) inside, so 0.06–0.12 m objects are of order 1. N may be any
size ≥ 1 (centres and neighbours are capped at N).

Output f (B, out_dim). With `normalize=True` (default) f is layer-normalised without affine
parameters, so ‖f‖² ≈ out_dim for every cloud: ranking by the squared L2 distance of the paper's
retrieval (Eq. 9) is then equivalent to ranking by cosine similarity, which is what the
contrastive objective below trains.

Training for retrieval (`supcon_loss` here; the run, `train_contrastive`, in
`ragrasp.models.contrastive`): a supervised-contrastive (SupCon) objective on training objects,
positives = other clouds of the same scene (object × scale), with point resampling and 1 mm
jitter as augmentation. The encoder has no batch statistics (no BatchNorm),
so a cloud's feature does not depend on the rest of its batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

__all__ = [
    "EncoderConfig",
    "ObjectEncoder",
    "encode_points",
    "farthest_point_sample",
    "gather_points",
    "knn_indices",
    "nearest_neighbour",
    "retrieval_hits",
    "retrieval_rate",
    "squared_l2",
    "supcon_loss",
]

_FPS_WEIGHTS = (1.0, math.pi, math.e)
#: distance entries per coordinate computed at once by `knn_indices` (256 Ki floats: 1 MiB, cache-sized)
_KNN_CHUNK = 1 << 18


def gather_points(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B,N,C), idx (B,...) long -> (B,...,C)."""
    b, c = x.shape[0], x.shape[-1]
    flat = idx.reshape(b, -1)
    out = torch.gather(x, 1, flat[..., None].expand(-1, -1, c))
    return out.reshape(*idx.shape, c)


def farthest_point_sample(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """Indices (B, m) of `m` farthest-point-sampled points of xyz (B,N,3), m <= N.

    Starts from the point with the largest x + π·y + e·z (independent of the point order);
    distances are computed elementwise (no matrix formula) so they do not depend on the order either.
    """
    b, n, _ = xyz.shape
    if not 1 <= m <= n:
        raise ValueError(f"cannot sample {m} of {n} points")
    with torch.no_grad():  # indices only: nothing to differentiate
        w = torch.tensor(_FPS_WEIGHTS, dtype=xyz.dtype, device=xyz.device)
        cur = (xyz * w).sum(-1).argmax(-1)  # (B,)
        ar = torch.arange(b, device=xyz.device)
        idx = torch.empty(b, m, dtype=torch.long, device=xyz.device)
        dist = torch.full((b, n), float("inf"), dtype=xyz.dtype, device=xyz.device)
        coords = xyz.unbind(-1)  # x, y, z (B, N) views
        d, tmp = torch.empty_like(dist), torch.empty_like(dist)
        for i in range(m):
            idx[:, i] = cur
            _squared_distance(coords, xyz[ar, cur][:, None, :].unbind(-1), d, tmp)
            torch.minimum(dist, d, out=dist)
            cur = dist.argmax(-1)
    return idx


def _squared_distance(a: tuple[torch.Tensor, ...], b: tuple[torch.Tensor, ...], out: torch.Tensor,
                      tmp: torch.Tensor) -> torch.Tensor:  # fmt: skip
    """``out`` = ((ax - bx)² + (ay - by)²) + (az - bz)², per coordinate (broadcast), in place.

    Why per coordinate: the same floats as ``((a - b) ** 2).sum(-1)`` -- a 3-term sum is added in
    that order, checked bitwise in tests/test_encoder_speed.py -- without materialising the
    (..., 3) difference, which made k-NN grouping the largest part of a demo training step."""
    torch.sub(a[0], b[0], out=out)
    out.mul_(out)
    for ac, bc in zip(a[1:], b[1:]):
        torch.sub(ac, bc, out=tmp)
        out.add_(tmp.mul_(tmp))  # square then add (no fused multiply-add: that would round differently)
    return out


def knn_indices(query: torch.Tensor, points: torch.Tensor, k: int) -> torch.Tensor:
    """Indices (B,M,k) of the k nearest points (B,N,3) of every query (B,M,3), nearest first.

    Computed a few batch rows at a time (``_KNN_CHUNK`` distance entries per coordinate): the (B,M,N)
    distance block of a demo batch (128 x 64 x 1024) does not fit a CPU cache; row by row it does,
    with the same floats (`_squared_distance`) and the same top-k per row (3-4x faster on one core)."""
    b, m, n = query.shape[0], query.shape[1], points.shape[1]
    rows = max(1, _KNN_CHUNK // max(m * n, 1))
    out = torch.empty((b, m, k), dtype=torch.long, device=query.device)
    with torch.no_grad():  # indices only: nothing to differentiate
        d = torch.empty((min(rows, b), m, n), dtype=query.dtype, device=query.device)
        tmp = torch.empty_like(d)
        for lo in range(0, b, rows):
            hi = min(lo + rows, b)
            q = query[lo:hi, :, None, :].unbind(-1)
            p = points[lo:hi, None, :, :].unbind(-1)
            dd, tt = d[: hi - lo], tmp[: hi - lo]
            out[lo:hi] = _squared_distance(q, p, dd, tt).topk(k, dim=-1, largest=False, sorted=True).indices
    return out


def _mlp(widths: tuple[int, ...], final_act: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:])):
        layers.append(nn.Linear(a, b))
        if final_act or i < len(widths) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class SetAbstraction(nn.Module):
    """FPS centres, k-NN groups, shared MLP on [offset, feature], max over each group."""

    def __init__(self, n_centres: int, k: int, in_feat: int, widths: tuple[int, ...]):
        super().__init__()
        self.n_centres, self.k = n_centres, k
        self.mlp = _mlp((3 + in_feat, *widths))
        self.out_dim = widths[-1]

    def forward(self, xyz: torch.Tensor, feat: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        n = xyz.shape[1]
        centres = gather_points(xyz, farthest_point_sample(xyz, min(self.n_centres, n)))
        nbr = knn_indices(centres, xyz, min(self.k, n))  # (B,M,k)
        rel = gather_points(xyz, nbr) - centres[:, :, None, :]
        inp = rel if feat is None else torch.cat([rel, gather_points(feat, nbr)], -1)
        return centres, self.mlp(inp).max(dim=2).values


@dataclass(frozen=True)
class EncoderConfig:
    """Architecture of `ObjectEncoder` (see the module docstring)."""

    out_dim: int = 256
    n_centres: tuple[int, int] = (128, 32)
    k_neighbours: tuple[int, int] = (32, 16)
    sa1_widths: tuple[int, ...] = (32, 64)
    sa2_widths: tuple[int, ...] = (128, 128)
    global_widths: tuple[int, ...] = (256,)
    input_scale: float = 10.0
    center: bool = False
    normalize: bool = True


class ObjectEncoder(nn.Module):
    """Point cloud (B, N, 3) metres, world frame -> global feature f (B, out_dim)."""

    def __init__(self, cfg: EncoderConfig | None = None):
        super().__init__()
        self.cfg = cfg = cfg or EncoderConfig()
        self.sa1 = SetAbstraction(cfg.n_centres[0], cfg.k_neighbours[0], 0, cfg.sa1_widths)
        self.sa2 = SetAbstraction(cfg.n_centres[1], cfg.k_neighbours[1], self.sa1.out_dim, cfg.sa2_widths)
        self.global_mlp = _mlp((3 + self.sa2.out_dim, *cfg.global_widths))
        self.out = nn.Linear(cfg.global_widths[-1], cfg.out_dim)
        self.norm = nn.LayerNorm(cfg.out_dim, elementwise_affine=False) if cfg.normalize else nn.Identity()

    @property
    def out_dim(self) -> int:
        return self.cfg.out_dim

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        if points.ndim != 3 or points.shape[-1] != 3 or points.shape[1] < 1:
            raise ValueError(f"points must have shape (B, N>=1, 3), got {tuple(points.shape)}")
        x = points
        if self.cfg.center:
            x = x - x.mean(dim=1, keepdim=True)
        x = x * self.cfg.input_scale
        c1, f1 = self.sa1(x, None)
        c2, f2 = self.sa2(c1, f1)
        g = self.global_mlp(torch.cat([c2, f2], -1)).max(dim=1).values
        return self.norm(self.out(g))


@torch.no_grad()
def encode_points(encoder: nn.Module, points: np.ndarray | torch.Tensor, batch_size: int = 64) -> np.ndarray:
    """Features (P, D) float32 of clouds (P, N, 3), in eval mode, batched."""
    was_training = encoder.training
    encoder.eval()
    try:
        pts = torch.as_tensor(np.asarray(points, dtype=np.float32))
        out = [encoder(pts[s : s + batch_size]) for s in range(0, len(pts), batch_size)]
        return torch.cat(out).numpy()
    finally:
        encoder.train(was_training)


# ---------------------------------------------------------------------------------------------
# retrieval (squared L2 on global features, RAGrasp Eq. 9)


def squared_l2(query: np.ndarray, gallery: np.ndarray) -> np.ndarray:
    """M[i, j] = ‖query_i − gallery_j‖² (float64), query (Q,D), gallery (G,D)."""
    q = np.asarray(query, dtype=np.float64)
    g = np.asarray(gallery, dtype=np.float64)
    return np.maximum((q * q).sum(1)[:, None] + (g * g).sum(1)[None, :] - 2.0 * q @ g.T, 0.0)


def nearest_neighbour(features: np.ndarray, query_idx: np.ndarray) -> np.ndarray:
    """For each query row index, the index of its nearest *other* row of `features` (squared L2;
    ties broken by the lower index)."""
    f = np.asarray(features)
    q = np.asarray(query_idx, dtype=np.int64)
    d = squared_l2(f[q], f)
    d[np.arange(len(q)), q] = np.inf
    return d.argmin(axis=1)


def retrieval_hits(features: np.ndarray, labels: np.ndarray, query_idx: np.ndarray) -> np.ndarray:
    """(Q,) bool: does each query's nearest other cloud (all rows of `features` are the gallery)
    carry the query's label?"""
    labels = np.asarray(labels)
    q = np.asarray(query_idx, dtype=np.int64)
    if len(q) == 0:
        return np.zeros(0, dtype=bool)
    return labels[nearest_neighbour(features, q)] == labels[q]


def retrieval_rate(features: np.ndarray, labels: np.ndarray, query_idx: np.ndarray) -> float:
    """Fraction of `retrieval_hits` (NaN without queries)."""
    hits = retrieval_hits(features, labels, query_idx)
    return float(hits.mean()) if len(hits) else float("nan")


# ---------------------------------------------------------------------------------------------
# contrastive training


def supcon_loss(features: torch.Tensor, labels: torch.Tensor, temperature: float = 0.1) -> torch.Tensor:
    """Supervised-contrastive loss (Khosla et al. 2020, the L_out form) on L2-normalised features.
    Every anchor needs at least one positive (another row with its label)."""
    z = nn.functional.normalize(features, dim=-1)
    sim = z @ z.T / temperature
    n = len(z)
    eye = torch.eye(n, dtype=torch.bool, device=z.device)
    sim = sim.masked_fill(eye, float("-inf"))
    log_prob = sim - torch.logsumexp(sim, dim=1, keepdim=True)
    pos = (labels[:, None] == labels[None, :]) & ~eye
    n_pos = pos.sum(1)
    if bool((n_pos == 0).any()):
        raise ValueError("every anchor needs a positive in the batch")
    return -(log_prob.masked_fill(~pos, 0.0).sum(1) / n_pos).mean()
