"""The DAS network (paper §3.4) and the Dexonomy-style single-label baseline, one module for both.

``kind="das"``: input ``f_fusion = [standardised f, s^retr]`` -> shared residual MLP backbone ->
head 1 (T logits, multi-label, BCE with logits) and head 2 (T logits, single-label, CE).
``kind="single"``: input the global feature alone -> the same backbone -> head 2 only (the
Dexonomy / AnyScaleDexLearn type classifier, spec learning_models.md §5, trained with CE).

Feature standardisation (training mean / std) and the NaN fill of retrieved rates (the per-type
mean training rate) live in the module as buffers, so a checkpoint carries everything inference
needs and no caller can apply a different normalisation by mistake. The T outputs map to the
explicit taxonomy ids ``type_ids`` (stored in the checkpoint).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import nn

from ragrasp.validation import Versioned

__all__ = ["SelectorConfig", "TypeSelectorNet"]


class SelectorConfig(Versioned, BaseModel):
    """Everything that determines a selector training run (its hash keys caches and resumes)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["das", "single"] = "das"
    #: retrieved objects per scene for s^retr (1 = the paper) and how their rates are combined
    k_retrieved: int = Field(1, ge=1)
    weighting: Literal["inverse_distance", "uniform"] = "inverse_distance"
    #: head-1 targets: each rate over the scene's best rate ("relative", the default: τ thresholds
    #: success *relative to the object's best type*, which keeps τ meaningful when absolute rates are
    #: low), the scene's own success rates ("soft"), 1[rate >= head1_bar] ("threshold") or
    #: 1[rate >= head1_bar x best rate] ("relative_threshold": binary "feasible" labels, the paper's
    #: wording, on the relative scale); measured in `ragrasp.studies.das_experiment` and `ragrasp.studies.das_validate`
    head1_targets: Literal["soft", "threshold", "relative", "relative_threshold"] = "relative"
    head1_bar: float = Field(0.5, gt=0, lt=1)
    hidden: int = Field(256, ge=4)
    n_blocks: int = Field(2, ge=0)
    head_hidden: int = Field(128, ge=2)
    single_weight: float = Field(1.0, ge=0)  # weight of the head-2 CE next to the head-1 BCE
    batch_size: int = Field(64, ge=1)
    max_iter: int = Field(2000, ge=1)
    lr: float = Field(1e-3, gt=0)
    lr_min: float = Field(1e-4, ge=0)
    weight_decay: float = Field(1e-2, ge=0)
    grad_clip: float = Field(10.0, gt=0)
    seed: int = 0
    #: training objects held out for the validation curve (0: none); all scales of an object together
    val_fraction: float = Field(0.2, ge=0, lt=1)
    split_seed: int = 0
    val_every: int = Field(100, ge=1)
    ckpt_every: int = Field(500, ge=1)
    #: where the selector trains (the profile's resolved ``learning.device``); "cpu" is left out of the
    #: hash so CPU runs keep the hash they had before devices (`ragrasp.models.train_settings`, same rule)
    device: Literal["cpu", "cuda"] = "cpu"

    def hash_payload(self) -> Any:
        payload = self.model_dump(mode="json")
        if payload.get("device") == "cpu":
            payload.pop("device")
        return payload


class _Block(nn.Module):
    def __init__(self, width: int) -> None:
        super().__init__()
        self.lin1, self.lin2 = nn.Linear(width, width), nn.Linear(width, width)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return h + self.lin2(torch.relu(self.lin1(torch.relu(h))))


def _head(width: int, hidden: int, t: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(width, hidden), nn.ReLU(), nn.Linear(hidden, t))


class TypeSelectorNet(nn.Module):
    """forward(features (B, F), s_retrieved (B, T) with NaNs allowed) -> (head-1 logits or None, head-2 logits)."""

    def __init__(self, cfg: SelectorConfig, feature_dim: int, type_ids: tuple[int, ...]) -> None:
        super().__init__()
        if len(type_ids) < 1:
            raise ValueError("a type selector needs at least one grasp type")
        self.cfg, self.feature_dim, self.type_ids = cfg, int(feature_dim), tuple(int(t) for t in type_ids)
        t = len(self.type_ids)
        self.uses_rates = cfg.kind == "das"
        self.register_buffer("feat_mean", torch.zeros(self.feature_dim))
        self.register_buffer("feat_std", torch.ones(self.feature_dim))
        self.register_buffer("rate_fill", torch.zeros(t))
        width = cfg.hidden
        self.inp = nn.Linear(self.feature_dim + (t if self.uses_rates else 0), width)
        self.blocks = nn.Sequential(*[_Block(width) for _ in range(cfg.n_blocks)])
        self.head_multi = _head(width, cfg.head_hidden, t) if self.uses_rates else None
        self.head_single = _head(width, cfg.head_hidden, t)

    @property
    def n_types(self) -> int:
        return len(self.type_ids)

    def set_normalisation(self, features: np.ndarray, rates: np.ndarray) -> None:
        """Standardisation from the training features; NaN fill = per-type mean finite training rate."""
        f = np.asarray(features, dtype=np.float64)
        self.feat_mean.copy_(torch.as_tensor(f.mean(0)))
        self.feat_std.copy_(torch.as_tensor(np.maximum(f.std(0), 1e-6)))
        r = np.asarray(rates, dtype=np.float64)
        fin = np.isfinite(r)
        fill = np.where(fin.any(0), np.where(fin, r, 0).sum(0) / np.maximum(fin.sum(0), 1), 0.0)
        self.rate_fill.copy_(torch.as_tensor(fill))

    def fuse(self, features: torch.Tensor, s_retrieved: torch.Tensor | None) -> torch.Tensor:
        """The network input: [standardised f, s^retr with NaN -> rate_fill] (or f alone)."""
        if features.ndim != 2 or features.shape[1] != self.feature_dim:
            raise ValueError(f"features must be (m, {self.feature_dim}), got {tuple(features.shape)}")
        f = (features.float() - self.feat_mean) / self.feat_std
        if not self.uses_rates:
            return f
        if s_retrieved is None or tuple(s_retrieved.shape) != (features.shape[0], self.n_types):
            got = None if s_retrieved is None else tuple(s_retrieved.shape)
            raise ValueError(f"s_retrieved must be ({features.shape[0]}, {self.n_types}) per-type rates, got {got}")
        s = s_retrieved.float()
        s = torch.where(torch.isfinite(s), s, self.rate_fill.expand_as(s))
        return torch.cat([f, s], dim=1)

    def forward(self, features: torch.Tensor, s_retrieved: torch.Tensor | None = None
                ) -> tuple[torch.Tensor | None, torch.Tensor]:  # fmt: skip
        h = torch.relu(self.blocks(self.inp(self.fuse(features, s_retrieved))))
        multi = self.head_multi(h) if self.head_multi is not None else None
        return multi, self.head_single(h)

    @torch.no_grad()
    def logits(self, features: np.ndarray, s_retrieved: np.ndarray | None = None) -> tuple[np.ndarray | None, np.ndarray]:
        """Eval-mode logits as float32 numpy arrays (head 1 is None for the single-label kind)."""
        was = self.training
        self.eval()
        try:
            f = torch.as_tensor(np.ascontiguousarray(features, dtype=np.float32))
            s = None if s_retrieved is None or not self.uses_rates else torch.as_tensor(np.ascontiguousarray(s_retrieved, np.float32))
            multi, single = self(f, s)
        finally:
            self.train(was)
        return (None if multi is None else multi.numpy()), single.numpy()
