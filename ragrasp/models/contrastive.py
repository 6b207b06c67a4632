"""Contrastive (SupCon) training of the object encoder for retrieval, on the one loop (`fit`).

Every step draws ``scenes_per_batch`` labels (scenes) and ``views_per_scene`` clouds of each, point
resampling with replacement and ``jitter_m`` Gaussian jitter as augmentation, from a generator
seeded by (seed, step) (`ContrastiveBatches`), and minimises `supcon_loss` at ``temperature`` with
AdamW, a closed-form cosine learning rate and gradient clipping. Labels with fewer than
``views_per_scene`` clouds are never drawn. Must not import the generators or checkpoints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ragrasp.models.fit import FitConfig, fit
from ragrasp.models.nets.encoder import ObjectEncoder, supcon_loss

__all__ = ["ContrastiveBatches", "ContrastiveConfig", "SupConObjective", "train_contrastive"]


@dataclass(frozen=True)
class ContrastiveConfig:
    steps: int = 200
    scenes_per_batch: int = 12
    views_per_scene: int = 2
    temperature: float = 0.1
    lr: float = 1e-3
    lr_min: float = 1e-4
    weight_decay: float = 0.01
    grad_clip: float = 10.0
    jitter_m: float = 0.001
    resample: bool = True
    seed: int = 0
    time_budget_s: float | None = None


class SupConObjective(nn.Module):
    """The trainable of `fit`: an encoder and its SupCon loss on (clouds, labels) batches."""

    def __init__(self, encoder: ObjectEncoder, temperature: float):
        super().__init__()
        self.encoder, self.temperature = encoder, temperature

    def loss(self, batch, generator=None):
        x, labels = batch
        loss = supcon_loss(self.encoder(x), labels, self.temperature)
        return loss, {}


class ContrastiveBatches:
    """``batch(step)``: (clouds (B, N, 3), labels (B,)) from a generator seeded by (seed, step)."""

    def __init__(self, clouds: torch.Tensor, groups: list[np.ndarray], cfg: ContrastiveConfig):
        self.pts, self.groups, self.cfg = clouds, groups, cfg

    def batch(self, step: int):
        cfg = self.cfg
        seed = int(np.random.SeedSequence([int(cfg.seed), int(step)]).generate_state(1)[0])
        gen = torch.Generator().manual_seed(seed)
        chosen = torch.randperm(len(self.groups), generator=gen)[: min(cfg.scenes_per_batch, len(self.groups))].tolist()
        rows, lab = [], []
        for gi in chosen:
            members = self.groups[gi]
            pick = torch.randperm(len(members), generator=gen)[: cfg.views_per_scene].tolist()
            rows.extend(int(members[p]) for p in pick)
            lab.extend([gi] * len(pick))
        x = self.pts[torch.tensor(rows)]
        n = self.pts.shape[1]
        if cfg.resample:
            sub = torch.randint(0, n, (len(rows), n), generator=gen)
            x = torch.gather(x, 1, sub[..., None].expand(-1, -1, 3))
        if cfg.jitter_m > 0:
            x = x + cfg.jitter_m * torch.randn(x.shape, generator=gen)
        return x, torch.tensor(lab)


def train_contrastive(encoder: ObjectEncoder, clouds: np.ndarray | torch.Tensor, labels: np.ndarray,
                      cfg: ContrastiveConfig | None = None, *, log_every: int = 0) -> list[float]:  # fmt: skip
    """Train `encoder` with SupCon on clouds (P,N,3) grouped by integer `labels` (P,) (one label
    per scene); returns the per-step losses. The encoder ends in eval mode."""
    cfg = cfg or ContrastiveConfig()
    pts = torch.as_tensor(np.asarray(clouds, dtype=np.float32))
    labels = np.asarray(labels)
    groups = [np.flatnonzero(labels == u) for u in np.unique(labels)]
    groups = [g for g in groups if len(g) >= cfg.views_per_scene]
    if len(groups) < 2:
        raise ValueError("contrastive training needs at least 2 labels with enough clouds each")
    fc = FitConfig(max_iter=cfg.steps, lr=cfg.lr, lr_min=cfg.lr_min, weight_decay=cfg.weight_decay,
                   grad_clip=cfg.grad_clip if cfg.grad_clip > 0 else None, seed=cfg.seed, val_every=max(cfg.steps, 1),
                   init_batch=False, schedule="cosine", time_budget_s=cfg.time_budget_s, save_rng=False)  # fmt: skip
    result = fit(SupConObjective(encoder, cfg.temperature), ContrastiveBatches(pts, groups, cfg), fc,
                 desc="encoder", log_every=log_every)  # fmt: skip
    return result.losses
