"""Training-run settings that need no torch: preset names, the preset table, `TrainSettings`
(every `TrainConfig` field, the model untyped) and `TrainOverrides` (a profile's typed overrides).

Why a torch-free module: a profile (`ragrasp.config.LearningConfig`) must validate its preset name
and training overrides at load time, and loading a profile must not import torch. The preset names
are spelled once here (`PresetName`); the preset table, the profile's ``learning.preset`` and
`TrainConfig.preset_config` all use it. Imports only pydantic and `ragrasp.validation`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal, Optional, get_args

from pydantic import BaseModel, ConfigDict, Field, create_model

from ragrasp.validation import Versioned

__all__ = ["PRESETS", "PresetName", "TrainOverrides", "TrainSettings"]

PresetName = Literal["tiny", "demo", "full"]

_TINY_ENCODER = {"out_dim": 64, "n_centres": (32, 8), "k_neighbours": (16, 8), "sa1_widths": (32, 32),
                 "sa2_widths": (64, 64), "global_widths": (128,)}  # fmt: skip
_DEMO_ENCODER = {"out_dim": 128, "n_centres": (64, 16), "k_neighbours": (16, 8)}

PRESETS: dict[PresetName, dict[str, Any]] = {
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

assert tuple(PRESETS) == get_args(PresetName), "PRESETS and PresetName must name the same presets"


class TrainSettings(Versioned, BaseModel):
    """Every setting of a training run; ``model`` is an untyped dict here (`TrainConfig` types it
    as the generator config of its kind, in the same field position so dumps keep their key order)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    preset: str = "custom"  # a `PresetName`, or "custom" for a config not built from a preset
    model: dict[str, Any] = Field(default_factory=dict)  # generator settings; `TrainConfig` types them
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
    # torch intra-op threads of the run. A setting of the run (and of its version hash), never picked
    # from the machine's load: a parallel reduction sums in an order that depends on the thread count,
    # so the same run on 1 and 2 threads gives (slightly) different weights.
    threads: int = Field(1, ge=1, le=64)
    # where the run computes (resolved from the profile's ``learning.device``, `ragrasp.models.device`): a
    # CUDA run gives other floats than the CPU run, so it is part of the hash -- except "cpu", left out so
    # every CPU run keeps the hash (cache keys, checkpoint acceptance, model tags) it had before devices.
    device: Literal["cpu", "cuda"] = "cpu"

    def hash_payload(self) -> Any:
        payload = self.model_dump(mode="json")
        if payload.get("device") == "cpu":
            payload.pop("device")
        return payload


def _optional(name: str) -> tuple[Any, Any]:
    """A `TrainSettings` field as an optional override: same type and bounds, default None."""
    f = TrainSettings.model_fields[name]
    typ = Annotated[f.annotation, *f.metadata] if f.metadata else f.annotation
    return Optional[typ], None


class _OverridesBase(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    def as_dict(self) -> dict[str, Any]:
        """The overrides given (None = the preset's value), as `TrainConfig.preset_config` takes them."""
        return self.model_dump(exclude_none=True)


#: A profile's ``learning.train_overrides``: any `TrainSettings` field but ``preset`` and ``device`` (the
#: profile's ``learning.device`` sets that one for every model of the run; validated with
#: its type and bounds; ``model`` a flat generator-settings dict); unset fields keep the preset's value. Built from
#: `TrainSettings` so the two can never list different fields.
TrainOverrides = create_model(
    "TrainOverrides", __base__=_OverridesBase,
    **{name: _optional(name) for name in TrainSettings.model_fields if name not in ("preset", "device")},
)  # fmt: skip
