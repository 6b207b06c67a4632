"""Training-run settings: `TrainConfig` (everything that determines a grasp-generator training run)
and its ``tiny`` / ``demo`` / ``full`` presets.

Recipe (spec ``learning_models.md`` §3.6): batch 256, AdamW (lr 1e-3, weight decay 0.01), cosine
annealing to 1e-4 over the run, gradient-norm clipping at 10, seed 0. Sizes, measured on one core of
the shared 2-core CPU: ``tiny`` (small encoder on 256 points, 4-layer flow K = 8, batch 32, 60
iterations) ~0.08 s/iteration, seconds per model; ``demo`` (1024 points, 12 layers K = 16, batch
128, 2000 iterations) ~1.2 s/iteration (nflow), ~0.85 (diffusion), i.e. ~40 min; ``full`` is the
spec's model and schedule (default encoder, 24 layers, K = 32, batch 256, 50 000 iterations) at
~7 s/iteration, ~4 days: a GPU-class budget.

A preset's ``model`` section names the settings of every generator kind (one preset serves nflow
and diffusion); `ragrasp.models.generators.config.model_config` keeps those of the chosen kind.
Must not import the training loop, data sets or stores.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from ragrasp.models.fit import FitConfig
from ragrasp.models.generators.config import ModelConfig, NFlowConfig, model_config
from ragrasp.validation import deep_merge, validate_config

__all__ = ["PRESETS", "TrainConfig"]

_TINY_ENCODER = {"out_dim": 64, "n_centres": (32, 8), "k_neighbours": (16, 8), "sa1_widths": (32, 32),
                 "sa2_widths": (64, 64), "global_widths": (128,)}  # fmt: skip
_DEMO_ENCODER = {"out_dim": 128, "n_centres": (64, 16), "k_neighbours": (16, 8)}

PRESETS: dict[str, dict[str, Any]] = {
    "tiny": {
        "model": {"encoder": _TINY_ENCODER, "type_dim": 32, "flow_layers": 4, "flow_K": 8, "flow_hidden": 32,
                  "head_hidden": 64, "diffusion_hidden": (128, 64), "diffusion_norm_batches": 50},
        "batch_size": 32, "n_points": 256, "max_iter": 60, "val_every": 20, "val_batches": 2, "ckpt_every": 20,
    },
    "demo": {
        "model": {"encoder": _DEMO_ENCODER, "type_dim": 64, "flow_layers": 12, "flow_K": 16, "flow_hidden": 64,
                  "head_hidden": 128, "diffusion_norm_batches": 500},
        "batch_size": 128, "n_points": 1024, "max_iter": 2000, "val_every": 250, "val_batches": 4, "ckpt_every": 250,
    },
    "full": {
        "model": {},
        "batch_size": 256, "n_points": 1024, "max_iter": 50000, "val_every": 1000, "val_batches": 10,
        "ckpt_every": 5000,
    },
}  # fmt: skip


class TrainConfig(BaseModel):
    """Everything that determines a training run (its `version_hash` keys caches and resumes)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    preset: str = "custom"
    model: ModelConfig = Field(default_factory=NFlowConfig)
    batch_size: int = Field(256, ge=2)
    max_iter: int = Field(50000, ge=1)
    lr: float = Field(1e-3, gt=0)
    lr_min: float = Field(1e-4, ge=0)
    weight_decay: float = Field(0.01, ge=0)
    grad_clip: float = Field(10.0, gt=0)
    seed: int = 0
    n_points: int = Field(1024, ge=1)
    types: tuple[int, ...] | None = None  # train on these grasp types only (None: all)
    balance: Literal["type_object", "grasp"] = "type_object"
    held_out_fraction: float = Field(0.25, ge=0, lt=1)  # objects held out for validation / evaluation
    split_seed: int = 0
    val_every: int = Field(1000, ge=1)
    val_batches: int = Field(10, ge=0)
    ckpt_every: int = Field(5000, ge=1)
    completion_checkpoint: str | None = None  # a ragrasp.models.completion checkpoint: complete clouds first

    @field_validator("model", mode="before")
    @classmethod
    def _model_of_kind(cls, v: Any) -> Any:
        """A flat settings dict becomes the config of its ``kind`` (other kinds' fields dropped)."""
        return model_config(v) if isinstance(v, dict) else v

    @classmethod
    def preset_config(cls, name: str, **overrides: Any) -> "TrainConfig":
        """The ``tiny`` / ``demo`` / ``full`` preset with (nested) overrides, e.g.
        ``TrainConfig.preset_config("tiny", max_iter=10, model={"kind": "diffusion"})``."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; presets: {sorted(PRESETS)}")
        data = deep_merge(deep_merge({"preset": name}, PRESETS[name]), overrides)
        return validate_config(cls, data, f"train preset {name!r}")

    def version_hash(self) -> str:
        blob = json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


class TrainConfig(BaseModel):
    """Everything that determines a training run (its `version_hash` keys caches and resumes)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    preset: str = "custom"
    model: ModelConfig = Field(default_factory=NFlowConfig)
    batch_size: int = Field(256, ge=2)
    max_iter: int = Field(50000, ge=1)
    lr: float = Field(1e-3, gt=0)
    lr_min: float = Field(1e-4, ge=0)
    weight_decay: float = Field(0.01, ge=0)
    grad_clip: float = Field(10.0, gt=0)
    seed: int = 0
    n_points: int = Field(1024, ge=1)
    types: tuple[int, ...] | None = None  # train on these grasp types only (None: all)
    balance: Literal["type_object", "grasp"] = "type_object"
    held_out_fraction: float = Field(0.25, ge=0, lt=1)  # objects held out for validation / evaluation
    split_seed: int = 0
    val_every: int = Field(1000, ge=1)
    val_batches: int = Field(10, ge=0)
    ckpt_every: int = Field(5000, ge=1)
    completion_checkpoint: str | None = None  # a ragrasp.models.completion checkpoint: complete clouds first

    @field_validator("model", mode="before")
    @classmethod
    def _model_of_kind(cls, v: Any) -> Any:
        """A flat settings dict becomes the config of its ``kind`` (other kinds' fields dropped)."""
        return model_config(v) if isinstance(v, dict) else v

    @classmethod
    def preset_config(cls, name: str, **overrides: Any) -> "TrainConfig":
        """The ``tiny`` / ``demo`` / ``full`` preset with (nested) overrides, e.g.
        ``TrainConfig.preset_config("tiny", max_iter=10, model={"kind": "diffusion"})``."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; presets: {sorted(PRESETS)}")
        data = deep_merge(deep_merge({"preset": name}, PRESETS[name]), overrides)
        return validate_config(cls, data, f"train preset {name!r}")

    def version_hash(self) -> str:
        blob = json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def fit_config(self) -> FitConfig:
        """The loop settings of this run (`ragrasp.models.fit`)."""
        return FitConfig(max_iter=self.max_iter, lr=self.lr, lr_min=self.lr_min, weight_decay=self.weight_decay,
                         grad_clip=self.grad_clip, seed=self.seed, val_every=self.val_every,
                         val_batches=self.val_batches, ckpt_every=self.ckpt_every, init_batch=True,
                         schedule="cosine_annealing", save_rng=True)  # fmt: skip
