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
The preset names, the preset table and every run setting (the model as a plain dict) live in the torch-free
`ragrasp.models.train_settings` (so a profile can validate them without importing torch); this
module adds the typed ``model`` section and the loop settings. Must not import the training loop,
data sets or stores.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field, field_validator

from ragrasp.models.fit import FitConfig
from ragrasp.models.generators.config import ModelConfig, NFlowConfig, model_config
from ragrasp.models.train_settings import PRESETS, PresetName, TrainOverrides, TrainSettings
from ragrasp.validation import deep_merge, validate_config

__all__ = ["TrainConfig"]


class TrainConfig(TrainSettings):
    """Everything that determines a training run (its `version_hash` keys caches and resumes)."""

    model: ModelConfig = Field(default_factory=NFlowConfig)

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

    @classmethod
    def from_overrides(cls, preset: PresetName, overrides: TrainOverrides, kind: str) -> "TrainConfig":
        """The preset with a profile's typed overrides, for the generator ``kind`` (`flows.learning`)."""
        ov = overrides.as_dict()
        return cls.preset_config(preset, **{**ov, "model": {**ov.get("model", {}), "kind": kind}})

    def fit_config(self) -> FitConfig:
        """The loop settings of this run (`ragrasp.models.fit`)."""
        return FitConfig(max_iter=self.max_iter, lr=self.lr, lr_min=self.lr_min, weight_decay=self.weight_decay,
                         grad_clip=self.grad_clip, seed=self.seed, val_every=self.val_every,
                         val_batches=self.val_batches, ckpt_every=self.ckpt_every, init_batch=True,
                         schedule="cosine_annealing", save_rng=True, device=self.device)  # fmt: skip
