"""Grasp generators behind one interface (`base.GraspGenerator`) and the registry of kinds.

Owns the generator ABC and its helpers (`base`), the per-kind configs (`config`: a union keyed on
``kind``), the nflow model (`nflow`) and the diffusion baseline (`diffusion`). `build_model(cfg)`
builds the generator of ``cfg.kind``; `register` adds a kind (e.g. the grasp-type selector). Networks
come from `ragrasp.models.nets`; must not import the training loop (`ragrasp.models.fit`,
`ragrasp.models.training`), checkpoints or the sampling / evaluation code built on top.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ragrasp.models.generators.base import (
    Conditioned,
    GraspBatch,
    GraspGenerator,
    GraspSamples,
    Generators,
    draw_per_row,
    topk,
)
from ragrasp.models.generators.config import (
    DiffusionConfig,
    GeneratorConfig,
    ModelConfig,
    NFlowConfig,
    model_config,
)
from ragrasp.models.generators.diffusion import GraspDiffusionModel
from ragrasp.models.generators.nflow import GraspFlowModel

__all__ = [
    "Conditioned",
    "DiffusionConfig",
    "GeneratorConfig",
    "GraspBatch",
    "GraspDiffusionModel",
    "GraspFlowModel",
    "GraspGenerator",
    "GraspSamples",
    "Generators",
    "ModelConfig",
    "NFlowConfig",
    "build_model",
    "draw_per_row",
    "model_config",
    "register",
    "registered_kinds",
    "topk",
]

_REGISTRY: dict[str, Callable[[Any], GraspGenerator]] = {}


def register(kind: str, factory: Callable[[Any], GraspGenerator]) -> None:
    """Register ``factory(cfg) -> generator`` for configs with ``cfg.kind == kind``."""
    if kind in _REGISTRY:
        raise ValueError(f"generator kind {kind!r} is already registered")
    _REGISTRY[kind] = factory


def registered_kinds() -> list[str]:
    return sorted(_REGISTRY)


def build_model(cfg: GeneratorConfig | dict) -> GraspGenerator:
    """The generator of ``cfg.kind`` (a config, or a flat settings dict for `model_config`)."""
    cfg = model_config(cfg) if isinstance(cfg, dict) else cfg
    factory = _REGISTRY.get(getattr(cfg, "kind", None))
    if factory is None:
        raise ValueError(f"unknown generator kind {getattr(cfg, 'kind', None)!r}; registered kinds: {registered_kinds()}")
    return factory(cfg)


register("nflow", GraspFlowModel)
register("diffusion", GraspDiffusionModel)
