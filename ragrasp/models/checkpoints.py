"""Checkpoint formats of the learned models: what a checkpoint holds and how a model comes back.

Grasp-generator checkpoints (``kind = "ragrasp.grasp_model"``, version 1) hold the loop state that
`ragrasp.models.fit` writes plus this module's header: the config hash, the TrainConfig, the model
config, the attached completion network's config (or None) and the data split. `load_model` rebuilds
the generator of the stored kind (`ragrasp.models.generators.build_model`), attaches the completion
network and loads the weights. Checkpoints written before the generator configs were split per kind
(flat ``flow_*`` + ``diffusion_*`` model settings) load unchanged: each kind keeps its own fields.

Completion-network checkpoints (`save_completion_checkpoint` / `load_completion_checkpoint`, version
1) hold only tensors and plain values too. Both kinds are read without unpickling objects
(`ragrasp.safe_torch.load_torch_file`): a checkpoint someone hands you cannot run code on load.

Must not import the training loop's callers (`ragrasp.models.training`), sampling or evaluation.
"""

from __future__ import annotations

import os
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import torch

from ragrasp.atomic import atomic_path
from ragrasp.models.generators import GraspGenerator, build_model
from ragrasp.models.generators.config import model_config
from ragrasp.models.nets.completion import CompletionConfig, CompletionNet
from ragrasp.models.train_config import TrainConfig
from ragrasp.safe_torch import load_torch_file

__all__ = [
    "CHECKPOINT_NAME",
    "CHECKPOINT_VERSION",
    "COMPLETION_CHECKPOINT_VERSION",
    "grasp_checkpoint_header",
    "load_checkpoint",
    "load_completion_checkpoint",
    "load_model",
    "model_from_state",
    "save_completion_checkpoint",
    "train_config_of",
]

CHECKPOINT_VERSION = 1
CHECKPOINT_KIND = "ragrasp.grasp_model"
CHECKPOINT_NAME = "checkpoint.pt"
COMPLETION_CHECKPOINT_VERSION = 1


# ------------------------------------------------------------------------------------------------
# grasp generators


def _completion_config(model: GraspGenerator) -> dict | None:
    net = model.completion
    if net is None:
        return None
    cfg = getattr(net, "cfg", None)
    return asdict(cfg) if is_dataclass(cfg) else None


def grasp_checkpoint_header(cfg: TrainConfig, model: GraspGenerator, data_meta: dict) -> dict:
    """The model-describing part of a grasp-generator checkpoint (the loop adds its state)."""
    return {"version": CHECKPOINT_VERSION, "kind": CHECKPOINT_KIND, "config_hash": cfg.version_hash(),
            "train_config": cfg.model_dump(mode="json"), "model_config": cfg.model.model_dump(mode="json"),
            "completion_config": _completion_config(model), "data": data_meta}  # fmt: skip


def load_checkpoint(path: str | os.PathLike) -> dict:
    """The raw checkpoint dict (CPU tensors), after a version check."""
    state = load_torch_file(path, numpy_arrays=True)  # the loop's numpy RNG state: `ragrasp.safe_torch`
    if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION or state.get("kind") != CHECKPOINT_KIND:
        raise ValueError(f"{path} is not a ragrasp grasp-model checkpoint (version {CHECKPOINT_VERSION})")
    return state


def train_config_of(state: dict) -> TrainConfig:
    """The TrainConfig stored in a checkpoint (flat pre-split model settings accepted)."""
    return TrainConfig.model_validate(state["train_config"])


def model_from_state(state: dict) -> GraspGenerator:
    """The generator of a checkpoint dict, weights loaded (mode left as built: training)."""
    model = build_model(model_config(state["model_config"]))
    if state.get("completion_config") is not None:
        model.set_completion(CompletionNet(CompletionConfig(**state["completion_config"])))
    model.load_state_dict(state["model"])
    return model


def load_model(path: str | os.PathLike, device: str | None = None) -> tuple[GraspGenerator, TrainConfig]:
    """(model in eval mode, its TrainConfig) from a checkpoint of `train_model` (or a snapshot).

    ``device``: where the model goes; None = where it was trained (its config's ``device``) when that
    device exists here, else the CPU -- so Stage I / III sample and invert on the run's device, and a
    GPU-trained checkpoint still loads on a machine without one (e.g. ``ragrasp grasp`` on a laptop)."""
    state = load_checkpoint(path)
    model = model_from_state(state)
    cfg = train_config_of(state)
    if device is None:
        device = cfg.device if cfg.device == "cpu" or torch.cuda.is_available() else "cpu"
    model.to(device)
    model.eval()
    return model, cfg


# ------------------------------------------------------------------------------------------------
# completion network


def completion_checkpoint_header(model: CompletionNet, train_cfg: Any = None, extra: dict | None = None) -> dict:
    """The model-describing part of a completion checkpoint."""
    return {"version": COMPLETION_CHECKPOINT_VERSION, "model_config": asdict(model.cfg),
            "train_config": asdict(train_cfg) if is_dataclass(train_cfg) else train_cfg, **(extra or {})}  # fmt: skip


def save_completion_checkpoint(path: str | os.PathLike, model: CompletionNet, optimizer: torch.optim.Optimizer | None = None,
                               generator: torch.Generator | None = None, result: Any = None,
                               train_cfg: Any = None) -> Path:  # fmt: skip
    """Write a completion network (+ optional optimiser, generator state, step, history) atomically."""
    state = {
        **completion_checkpoint_header(model, train_cfg),
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict() if optimizer is not None else None,
        "generator": generator.get_state() if generator is not None else None,
        "step": result.step if result is not None else 0,
        "history": list(result.history) if result is not None else [],
    }
    with atomic_path(path) as tmp:
        torch.save(state, tmp)
    return Path(path)


def read_completion_state(path: str | os.PathLike) -> dict:
    """The raw completion checkpoint dict after a version check (``weights_only``)."""
    state = load_torch_file(path)
    if not isinstance(state, dict) or state.get("version") != COMPLETION_CHECKPOINT_VERSION:
        version = state.get("version") if isinstance(state, dict) else None
        raise ValueError(f"{path}: completion checkpoint version {version!r}, expected {COMPLETION_CHECKPOINT_VERSION}")
    return state


def load_completion_checkpoint(path: str | os.PathLike) -> tuple[CompletionNet, dict]:
    """(model in eval mode, raw checkpoint dict) from a completion checkpoint."""
    state = read_completion_state(path)
    model = CompletionNet(CompletionConfig(**state["model_config"]))
    model.load_state_dict(state["model"])
    model.eval()
    return model, state
