"""Training of the PCN-style completion network (`ragrasp.models.nets.completion`) on the one loop.

Training (`train_completion`): loss = CD(coarse, gt) + α(step)·CD(dense, gt) in network units, with
α ramping linearly from 0.1 to 1 over the first half of training (PCN's schedule, simplified);
AdamW, cosine lr, gradient clipping. Each step compares against a random `target_points` (1024)
subset of every 2048-point target (half the Chamfer cost; the expectation is unchanged up to the
subsample's coverage). A checkpoint holds model, optimiser, step and history, so a resumed run continues with
bitwise-identical losses (same thread count, same torch build).

Batches are a pure function of (seed, step) (`CompletionBatches`), the loop is `ragrasp.models.fit`
(no data-initialisation batch; the closed-form cosine learning rate; no global RNG state needed),
and the checkpoint format is `ragrasp.models.checkpoints`' (read with ``weights_only=True``).

Two entry points: `train_completion(model, partial, complete, cfg, ...)` on arrays (returns the
`TrainResult`), and `train_completion_model(cfg, objects, out_dir, scene_ids=...)` for a pipeline
task: builds the (partial view, complete surface) pairs of exactly the given training scenes (the
grasp model's split), trains or resumes in ``out_dir`` and returns the checkpoint path, which
`TrainConfig.completion_checkpoint` accepts. Must not import the grasp generators or sampling.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from ragrasp.models.checkpoints import completion_checkpoint_header, read_completion_state
from ragrasp.models.fit import FitConfig, TrainResult, fit
from ragrasp.models.nets.completion import CompletionConfig, CompletionNet
from ragrasp.models.pairs import CompletionPairs, PairConfig, build_pairs_for
from ragrasp.validation import Versioned

__all__ = [
    "CompletionBatch",
    "CompletionBatches",
    "CompletionRunConfig",
    "CompletionTrainConfig",
    "train_completion",
    "train_completion_model",
]

COMPLETION_CHECKPOINT_NAME = "completion.pt"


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

    def fit_config(self) -> FitConfig:
        return FitConfig(max_iter=self.steps, lr=self.lr, lr_min=self.lr_min, weight_decay=self.weight_decay,
                         grad_clip=self.grad_clip if self.grad_clip and self.grad_clip > 0 else None, seed=self.seed,
                         val_every=max(self.steps, 1), val_batches=0, ckpt_every=self.checkpoint_every or None,
                         init_batch=False, schedule="cosine", time_budget_s=self.time_budget_s, save_rng=False)  # fmt: skip


class CompletionBatch(NamedTuple):
    """partial (B, N, 3) and target (B, M', 3) metres; fine_weight: the dense term's weight alpha."""

    partial: torch.Tensor
    target: torch.Tensor
    fine_weight: float


def _alpha_at(cfg: CompletionTrainConfig, step: int) -> float:
    half = max(cfg.steps // 2, 1)
    return min(1.0, cfg.fine_weight_min + (1.0 - cfg.fine_weight_min) * step / half)


class CompletionBatches:
    """`fit` data: pairs (partial[i] -> complete[index[i]]); ``batch(step)`` draws ``batch_size``
    pairs and a ``target_points`` subset of every target from ``default_rng([seed, step])``."""

    def __init__(self, partial: torch.Tensor, complete: torch.Tensor, index: torch.Tensor, cfg: CompletionTrainConfig):
        self.partial, self.complete, self.index, self.cfg = partial, complete, index, cfg

    def batch(self, step: int) -> CompletionBatch:
        cfg = self.cfg
        rng = np.random.default_rng([int(cfg.seed), int(step)])
        idx = torch.from_numpy(rng.integers(0, len(self.partial), size=cfg.batch_size))
        x, y = self.partial[idx], self.complete[self.index[idx]]
        if cfg.target_points is not None and cfg.target_points < y.shape[1]:
            sub = torch.from_numpy(rng.integers(0, y.shape[1], size=(cfg.batch_size, cfg.target_points)))
            y = torch.gather(y, 1, sub[..., None].expand(-1, -1, 3))
        return CompletionBatch(x, y, _alpha_at(cfg, step))


def _as_pairs(partial, complete, target_index) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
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
    return partial_t, complete_t, index_t


def _accept_model(model: CompletionNet, ckpt: Path):
    def accept(state: dict) -> None:
        if state.get("model_config") != asdict(model.cfg):
            raise ValueError(f"{ckpt}: checkpoint model config {state.get('model_config')} != {asdict(model.cfg)}")

    return accept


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
    extra_header: dict | None = None,
    accept=None,
) -> TrainResult:
    """Train `model` on pairs (partial[i] -> complete[target_index[i]]); returns the loss history.

    partial: (P,N,3) metres. complete: (S,M,3) metres (one complete sample per scene, shared by its
    views) with target_index (P,) into it; without target_index, complete is (P,M,3) and aligned.
    checkpoint_path: if the file exists, model/optimiser/step/history are restored from it and
    training continues from its step (its model config must match `model`'s); it is rewritten
    every `cfg.checkpoint_every` steps and when training ends or stops.
    stop_after: stop once this many steps are done in total (simulates an interruption).
    Determinism: the model's initial weights come from the caller (seed torch before building
    it); batch ``k`` is a function of (`cfg.seed`, k) only.
    """
    cfg = cfg or CompletionTrainConfig()
    partial_t, complete_t, index_t = _as_pairs(partial, complete, target_index)
    ckpt = Path(checkpoint_path) if checkpoint_path is not None else None
    return fit(
        model, CompletionBatches(partial_t, complete_t, index_t, cfg), cfg.fit_config(), checkpoint_path=ckpt,
        header=lambda: completion_checkpoint_header(model, cfg, extra_header),
        accept=accept or (_accept_model(model, ckpt) if ckpt is not None else None), load=read_completion_state,
        stop_after=stop_after, desc="completion", log_every=log_every,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# a whole run from an object set (pipeline tasks)


@dataclass(frozen=True)
class CompletionRunConfig(Versioned):
    """Everything that determines a completion run: network, pairs, schedule."""

    net: CompletionConfig = field(default_factory=CompletionConfig)
    pairs: PairConfig = field(default_factory=PairConfig)
    train: CompletionTrainConfig = field(default_factory=CompletionTrainConfig)

    def as_dict(self) -> dict:
        return {"net": asdict(self.net), "pairs": asdict(self.pairs), "train": asdict(self.train)}

    def hash_payload(self) -> dict:
        return self.as_dict()


def _pairs_fingerprint(pairs: CompletionPairs) -> str:
    h = hashlib.sha256(json.dumps(pairs.scene_ids).encode())
    for arr in (pairs.partial, pairs.complete, pairs.scene_index):
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()[:16]


def train_completion_model(
    cfg: CompletionRunConfig,
    objects,
    out_dir: str | os.PathLike,
    *,
    scene_ids: Iterable[str],
    stop_after: int | None = None,
    log_every: int = 0,
) -> Path:
    """Train (or resume) the completion network on the scenes ``scene_ids`` of ``objects`` only;
    returns ``<out_dir>/completion.pt`` (loadable with `load_completion_checkpoint`, usable as
    ``TrainConfig.completion_checkpoint``).

    objects: an ObjectSet or iterable of ObjectAsset containing every id of ``scene_ids``
    ('<object_id>/scaleSSS', e.g. the grasp model's training scenes from `split_scenes`). A
    finished run returns at once; a run in ``out_dir`` with another config or other scenes is refused.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt = out_dir / COMPLETION_CHECKPOINT_NAME
    scenes = sorted(set(scene_ids))
    if not scenes:
        raise ValueError("train_completion_model needs at least one training scene id")
    pairs = build_pairs_for(objects, scenes, cfg.pairs, split="train")
    data_meta = {"scene_ids": scenes, "n_pairs": len(pairs), "fingerprint": _pairs_fingerprint(pairs)}
    run = {"config_hash": cfg.version_hash(), "run_config": cfg.as_dict(), "data": data_meta}
    torch.manual_seed(cfg.train.seed)
    model = CompletionNet(cfg.net)

    def accept(state: dict) -> None:
        if state.get("config_hash") != run["config_hash"]:
            raise ValueError(f"{ckpt} was trained with another completion config ({state.get('config_hash')} != "
                             f"{run['config_hash']}); use another out_dir")  # fmt: skip
        if (state.get("data") or {}).get("fingerprint") != data_meta["fingerprint"]:
            raise ValueError(f"{ckpt} was trained on other scenes or pairs; use another out_dir")

    train_completion(model, pairs.partial, pairs.complete, cfg.train, target_index=pairs.scene_index,
                     checkpoint_path=ckpt, stop_after=stop_after, log_every=log_every, extra_header=run,
                     accept=accept)  # fmt: skip
    return ckpt
