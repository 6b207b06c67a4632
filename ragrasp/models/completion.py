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

Training (`train_completion`): loss = CD(coarse, gt) + α(step)·CD(dense, gt) in network units, with
α ramping linearly from 0.1 to 1 over the first half of training (PCN's schedule, simplified);
AdamW, cosine lr, gradient clipping. Each step compares against a random `target_points` (1024)
subset of every 2048-point target (half the Chamfer cost; the expectation is unchanged up to the
subsample's coverage). Batches and subsets are drawn from one seeded `torch.Generator`; a
checkpoint holds model, optimiser, generator state, step and history, so a resumed run continues
with bitwise-identical losses (same thread count, same torch build).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from ragrasp.atomic import atomic_path

__all__ = [
    "CompletionConfig",
    "CompletionNet",
    "CompletionOutput",
    "CompletionTrainConfig",
    "TrainResult",
    "chamfer_distance",
    "complete_points",
    "load_completion_checkpoint",
    "nearest_sq_dist",
    "save_completion_checkpoint",
    "train_completion",
]

CHECKPOINT_VERSION = 1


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


# ---------------------------------------------------------------------------------------------
# training


@dataclass(frozen=True)
class CompletionTrainConfig:
    """Training schedule. `time_budget_s` stops early (at a step boundary) once exceeded; a
    time-limited run is *not* reproducible in its step count, so tests leave it None."""

    steps: int = 2000
    batch_size: int = 8
    lr: float = 1e-3
    lr_min: float = 1e-4
    weight_decay: float = 0.01
    grad_clip: float = 10.0
    seed: int = 0
    fine_weight_min: float = 0.1
    target_points: int | None = 1024  # per step, a random subset of each target (with replacement); None: all
    checkpoint_every: int = 0  # 0: only at the end (and when stopped)
    time_budget_s: float | None = None


@dataclass
class TrainResult:
    history: list[dict] = field(default_factory=list)  # one row per step: step, loss, cd_*_mm, lr, alpha
    step: int = 0  # steps done in total (including resumed ones)
    resumed_from: int = 0
    stopped_early: bool = False
    wall_s: float = 0.0

    @property
    def losses(self) -> list[float]:
        return [h["loss"] for h in self.history]


def _lr_at(cfg: CompletionTrainConfig, step: int) -> float:
    t = min(step / max(cfg.steps, 1), 1.0)
    return cfg.lr_min + 0.5 * (cfg.lr - cfg.lr_min) * (1.0 + math.cos(math.pi * t))


def _alpha_at(cfg: CompletionTrainConfig, step: int) -> float:
    half = max(cfg.steps // 2, 1)
    return min(1.0, cfg.fine_weight_min + (1.0 - cfg.fine_weight_min) * step / half)


def make_optimizer(model: nn.Module, cfg: CompletionTrainConfig) -> torch.optim.AdamW:
    return torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)


def save_completion_checkpoint(
    path: str | os.PathLike,
    model: CompletionNet,
    optimizer: torch.optim.Optimizer | None = None,
    generator: torch.Generator | None = None,
    result: TrainResult | None = None,
    train_cfg: CompletionTrainConfig | None = None,
) -> Path:
    """Write model (+ optimiser, batch generator state, step, history) atomically to `path`."""
    state = {
        "version": CHECKPOINT_VERSION,
        "model_config": asdict(model.cfg),
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "generator": generator.get_state() if generator is not None else None,
        "step": result.step if result is not None else 0,
        "history": list(result.history) if result is not None else [],
        "train_config": asdict(train_cfg) if train_cfg is not None else None,
    }
    with atomic_path(path) as tmp:
        torch.save(state, tmp)
    return Path(path)


def load_completion_checkpoint(path: str | os.PathLike) -> tuple[CompletionNet, dict]:
    """(model in eval mode, raw checkpoint dict) from a checkpoint written by this module."""
    state = torch.load(Path(path), map_location="cpu", weights_only=True)
    if state.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path}: completion checkpoint version {state.get('version')!r}, expected {CHECKPOINT_VERSION}")
    model = CompletionNet(CompletionConfig(**state["model_config"]))
    model.load_state_dict(state["model"])
    model.eval()
    return model, state


def train_completion(
    model: CompletionNet,
    partial: np.ndarray | torch.Tensor,
    complete: np.ndarray | torch.Tensor,
    cfg: CompletionTrainConfig | None = None,
    *,
    target_index: np.ndarray | torch.Tensor | None = None,
    checkpoint_path: str | os.PathLike | None = None,
    stop_after: int | None = None,
    log_every: int = 0,
) -> TrainResult:
    """Train `model` on pairs (partial[i] -> complete[target_index[i]]); returns the loss history.

    partial: (P,N,3) metres. complete: (S,M,3) metres (one complete sample per scene, shared by its
    views) with target_index (P,) into it; without target_index, complete is (P,M,3) and aligned.
    checkpoint_path: if the file exists, model/optimiser/generator/step/history are restored from it
    and training continues from its step (its model config must match `model`'s); it is rewritten
    every `cfg.checkpoint_every` steps and when training ends or stops.
    stop_after: stop once this many steps are done in total (simulates an interruption).
    Determinism: the model's initial weights come from the caller (seed torch before building
    it); batches come from a generator seeded with `cfg.seed`.
    """
    cfg = cfg or CompletionTrainConfig()
    partial_t = torch.as_tensor(np.asarray(partial, dtype=np.float32))
    complete_t = torch.as_tensor(np.asarray(complete, dtype=np.float32))
    if target_index is None:
        if len(complete_t) != len(partial_t):
            raise ValueError("without target_index, complete must have one row per partial cloud")
        index_t = torch.arange(len(partial_t))
    else:
        index_t = torch.as_tensor(np.asarray(target_index), dtype=torch.long)
        if index_t.shape != (len(partial_t),) or index_t.min() < 0 or index_t.max() >= len(complete_t):
            raise ValueError("target_index must be (P,) indices into complete")
    if len(partial_t) == 0:
        raise ValueError("no training pairs")

    optimizer = make_optimizer(model, cfg)
    gen = torch.Generator().manual_seed(int(cfg.seed))
    result = TrainResult()
    ckpt = Path(checkpoint_path) if checkpoint_path is not None else None
    if ckpt is not None and ckpt.exists():
        state = torch.load(ckpt, map_location="cpu", weights_only=True)
        if state.get("model_config") != asdict(model.cfg):
            raise ValueError(f"{ckpt}: checkpoint model config {state.get('model_config')} != {asdict(model.cfg)}")
        model.load_state_dict(state["model"])
        if state.get("optimizer") is not None:
            optimizer.load_state_dict(state["optimizer"])
        if state.get("generator") is not None:
            gen.set_state(state["generator"])
        result.step = result.resumed_from = int(state["step"])
        result.history = list(state["history"])

    def save() -> None:
        if ckpt is not None:
            save_completion_checkpoint(ckpt, model, optimizer, gen, result, cfg)

    end = cfg.steps if stop_after is None else min(cfg.steps, int(stop_after))
    t0 = time.perf_counter()
    model.train()
    s = model.cfg.input_scale
    while result.step < end:
        if cfg.time_budget_s is not None and time.perf_counter() - t0 > cfg.time_budget_s:
            result.stopped_early = True
            break
        step = result.step
        lr, alpha = _lr_at(cfg, step), _alpha_at(cfg, step)
        for group in optimizer.param_groups:
            group["lr"] = lr
        idx = torch.randint(0, len(partial_t), (cfg.batch_size,), generator=gen)
        x, y = partial_t[idx], complete_t[index_t[idx]]
        if cfg.target_points is not None and cfg.target_points < y.shape[1]:
            sub = torch.randint(0, y.shape[1], (cfg.batch_size, cfg.target_points), generator=gen)
            y = torch.gather(y, 1, sub[..., None].expand(-1, -1, 3))
        out = model(x)
        cd_c = chamfer_distance(out.coarse * s, y * s)
        cd_d = chamfer_distance(out.dense * s, y * s)
        loss = cd_c + alpha * cd_d
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip and cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        optimizer.step()
        result.step = step + 1
        result.history.append({
            "step": step,
            "loss": float(loss.detach()),
            "cd_coarse_mm": float(cd_c.detach()) / s * 1e3,
            "cd_dense_mm": float(cd_d.detach()) / s * 1e3,
            "lr": lr,
            "alpha": alpha,
        })  # fmt: skip
        if log_every and result.step % log_every == 0:
            h = result.history[-1]
            print(f"[completion] step {result.step}/{cfg.steps} loss {h['loss']:.4f} "
                  f"cd coarse {h['cd_coarse_mm']:.2f} mm dense {h['cd_dense_mm']:.2f} mm", flush=True)  # fmt: skip
        if cfg.checkpoint_every and result.step % cfg.checkpoint_every == 0:
            save()
    if result.step < cfg.steps and not result.stopped_early:
        result.stopped_early = True
    model.eval()
    save()
    result.wall_s = time.perf_counter() - t0
    return result
