"""Generator configs: one pydantic model per generator kind, a union keyed on ``kind``.

Shared by every kind: the object encoder (``encoder``: keyword arguments of
`ragrasp.models.nets.encoder.EncoderConfig`), the grasp-type embedding and the pose heads. Each kind
adds its own fields: ``nflow`` the ``flow_*`` settings and ``nll_clamp``, ``diffusion`` the
``diffusion_*`` ones. A config names exactly one kind; a field of another kind is an error when
given to that kind's class directly.

Flat settings dicts (`model_config`, and so `TrainConfig.model`, presets, profile overrides and the
checkpoints written before the split) may carry the fields of several kinds at once -- one preset
serves every method -- and each kind keeps only its own; unknown names are still refused with the
list of allowed ones.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from ragrasp.models.nets.encoder import EncoderConfig
from ragrasp.validation import Versioned, validate_config

__all__ = [
    "DiffusionConfig",
    "GeneratorConfig",
    "ModelConfig",
    "NFlowConfig",
    "config_classes",
    "model_config",
]


class GeneratorConfig(Versioned, BaseModel):
    """Settings every generator kind shares: encoder, type embedding, pose heads."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: str
    encoder: dict[str, Any] = Field(default_factory=dict)
    n_types: int = Field(40, ge=1)
    type_dim: int = Field(128, ge=1)
    type_disabled: bool = False
    head_hidden: int = Field(64, ge=1)
    head_blocks: int = Field(2, ge=0)
    head_frame: Literal["squeeze", "world"] = "squeeze"
    smooth_l1_beta: float = Field(1.0, gt=0)
    clamp_joints: bool = True

    @field_validator("encoder")
    @classmethod
    def _tuples(cls, v: dict[str, Any]) -> dict[str, Any]:
        """Lists (from JSON / YAML) become tuples, so a config equals its JSON round trip."""
        return {k: tuple(x) if isinstance(x, list) else x for k, x in v.items()}

    def encoder_config(self) -> EncoderConfig:
        known = {f.name for f in fields(EncoderConfig)}
        unknown = sorted(set(self.encoder) - known)
        if unknown:
            raise ValueError(f"unknown encoder setting(s) {unknown}; EncoderConfig has {sorted(known)}")
        return EncoderConfig(**self.encoder)


class NFlowConfig(GeneratorConfig):
    """The nflow model: ``flow_layers`` (A, M) pairs with ``flow_K`` Moebius components and
    conditioner MLPs of width ``flow_hidden`` (spec: 24, 32, 64); ``flow_n_bisect`` /
    ``flow_n_newton`` the first root-finding budget of every Moebius inverse, which then iterates
    to ``flow_inverse_tol`` (None: the dtype's default, `MobiusCoupling`) or fails."""

    kind: Literal["nflow"] = "nflow"
    flow_layers: int = Field(24, ge=1)
    flow_K: int = Field(32, ge=1)
    flow_hidden: int = Field(64, ge=1)
    flow_blocks: int = Field(2, ge=0)
    flow_context_embed_dim: int | None = None
    flow_n_bisect: int = Field(12, ge=1)
    flow_n_newton: int = Field(4, ge=0)
    flow_inverse_tol: float | None = Field(None, gt=0)
    nll_clamp: float = 20.0


class DiffusionConfig(GeneratorConfig):
    """The diffusion baseline: ``diffusion_train_steps`` T (128), ``diffusion_sample_steps`` Euler
    steps (10), denoiser widths ``diffusion_hidden`` (512, 256), normaliser frozen after
    ``diffusion_norm_batches`` training batches (2000)."""

    kind: Literal["diffusion"] = "diffusion"
    diffusion_train_steps: int = Field(128, ge=2)
    diffusion_sample_steps: int = Field(10, ge=1)
    diffusion_hidden: tuple[int, ...] = (512, 256)
    diffusion_norm_batches: int = Field(2000, ge=0)


ModelConfig = Annotated[NFlowConfig | DiffusionConfig, Field(discriminator="kind")]

_CLASSES: dict[str, type[GeneratorConfig]] = {"nflow": NFlowConfig, "diffusion": DiffusionConfig}


def config_classes() -> dict[str, type[GeneratorConfig]]:
    """kind -> its config class."""
    return dict(_CLASSES)


def model_config(data: Any = None, /, **settings: Any) -> NFlowConfig | DiffusionConfig:
    """The config of ``data["kind"]`` (default ``"nflow"``) from a flat settings dict (or keywords).

    Fields that belong only to *other* kinds are dropped (see the module docstring); anything else
    unknown raises ConfigError naming the allowed keys. A config instance is returned as is.
    """
    if isinstance(data, GeneratorConfig) and not settings:
        return data
    if isinstance(data, GeneratorConfig):
        data = data.model_dump()
    raw = {**(dict(data) if data is not None else {}), **settings}
    kind = raw.get("kind", "nflow")
    cls = _CLASSES.get(kind)
    if cls is None:
        raise ValueError(f"unknown generator kind {kind!r}; registered kinds: {sorted(_CLASSES)}")
    own = set(cls.model_fields)
    others = {name for c in _CLASSES.values() if c is not cls for name in c.model_fields} - own
    return validate_config(cls, {k: v for k, v in raw.items() if k not in others}, f"{kind} model settings")
