"""Completion network for the pipeline, trained on the *training* split's stored views only.

Why its own driver instead of `ragrasp.models.pairs.build_pairs`: pairs split objects on their own
(and hold out nothing on tiny), while RAGrasp needs the completion split to *be* the grasp split, and
the clouds it completes at sampling time are the pipeline's stored views (same cameras). So the caller
passes the training scene ids; partial inputs are every stored view of those scenes resampled to
``n_partial`` points; targets are uniform surface samples of the same assets. The scene ids used are
written next to the checkpoint (``completion_scenes.json``) so leakage tests can read them back.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch

from ragrasp.atomic import write_text
from ragrasp.gai.config import CompletionStageConfig
from ragrasp.models.completion import CompletionTrainConfig, train_completion
from ragrasp.models.nets.completion import CompletionConfig, CompletionNet
from ragrasp.models.pairs import sample_complete_surface
from ragrasp.perception.resample import resample
from ragrasp.perception.store import read_views
from ragrasp.seeds import derive_seed

__all__ = ["CHECKPOINT", "SCENES_FILE", "train_scene_completion"]

CHECKPOINT = "completion.pt"
SCENES_FILE = "completion_scenes.json"


def train_scene_completion(objects, scene_ids: Iterable[str], pointcloud_root: str | os.PathLike,
                           cfg: CompletionStageConfig, out_dir: str | os.PathLike) -> Path:  # fmt: skip
    """Train (or resume, or return) the completion net on ``scene_ids``; returns its checkpoint path.

    objects: an ObjectSet (``by_scene_id``). Resumes from ``out_dir/completion.pt`` when present."""
    sids = sorted(dict.fromkeys(scene_ids))
    if not sids:
        raise ValueError("train_scene_completion: no training scenes")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    partial, complete, index = [], [], []
    for k, sid in enumerate(sids):
        asset = objects.by_scene_id(sid)
        complete.append(sample_complete_surface(asset, cfg.n_complete, derive_seed(cfg.seed, "complete:" + sid)))
        views = read_views(pointcloud_root, sid).points
        for v, view in enumerate(views):
            partial.append(resample(view, cfg.n_partial, derive_seed(cfg.seed, f"partial:{sid}:{v}")))
            index.append(k)
    torch.manual_seed(cfg.seed)
    model = CompletionNet(CompletionConfig(**cfg.net))
    train_cfg = CompletionTrainConfig(steps=cfg.steps, batch_size=cfg.batch_size, lr=cfg.lr, seed=cfg.seed,
                                      checkpoint_every=max(1, cfg.steps // 5))  # fmt: skip
    ckpt = out_dir / CHECKPOINT
    train_completion(model, np.stack(partial), np.stack(complete), train_cfg, target_index=np.asarray(index),
                     checkpoint_path=ckpt)  # fmt: skip
    write_text(json.dumps({"scene_ids": sids, "config": cfg.model_dump(mode="json")}, indent=1), out_dir / SCENES_FILE)
    return ckpt
