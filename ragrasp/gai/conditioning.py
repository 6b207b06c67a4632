"""The clouds a scene is conditioned on, and its global feature for retrieval.

Every stage that conditions the flow on a scene (Stage I generation, inversion of a retrieved grasp,
GAI decoding, the retrieval feature) uses the *same* input: one partial view of the scene, picked and
resampled by `ragrasp.models.sampling.load_scene_points` (seeded by the scene id), completed by the
model's own frozen completion network. So inverting a Stage I grasp under its training scene gives
back exactly the latent that produced it (up to the float64 inverse's tolerance).

Retrieval feature (eq. 9): the pose model's own encoder on the completed cloud — the feature the flow
is conditioned on, trained end to end with it, so "near in feature space" means "conditioned alike".
Everything here runs on the model's float64 exact copy (`exact_copy`), the copy `latents_of` / `decode`
use, so a feature, a completion and an inversion agree bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

import numpy as np
import torch

from ragrasp.models.sampling import load_scene_points

__all__ = ["SceneClouds", "comp_model_with_tag", "model_and_clouds", "scene_features"]


class SceneClouds:
    """Conditioning clouds per scene id: the resampled partial view and its completion (float64),
    computed once per scene and cached (a retrieval query touches the same training scenes often)."""

    def __init__(self, model, views_for: Callable[[str], Any], n_points: int, seed: int = 0, complete: bool = True):
        self.model, self.views_for, self.n_points, self.seed = model, views_for, int(n_points), int(seed)
        self.complete = bool(complete) and getattr(model, "completion", None) is not None
        self._cache: dict[str, torch.Tensor] = {}

    def partial(self, scene_id: str) -> np.ndarray:
        return load_scene_points(self.views_for(scene_id), scene_id, self.n_points, self.seed)

    def __call__(self, scene_ids: Iterable[str]) -> torch.Tensor:
        """(B, N', 3) float64 conditioning clouds (completed if the model has a completion net)."""
        if isinstance(scene_ids, str):
            raise TypeError("SceneClouds takes a list of scene ids, not one id")
        sids = list(scene_ids)
        todo = [s for s in dict.fromkeys(sids) if s not in self._cache]
        if todo:
            exact = self.model.exact_copy()
            pts = np.stack([self.partial(s) for s in todo])
            with torch.no_grad():
                out = exact.prepare_points(pts, complete=self.complete)
            for s, p in zip(todo, out):
                self._cache[s] = p
        return torch.stack([self._cache[s] for s in sids])


@torch.no_grad()
def scene_features(model, clouds: SceneClouds, scene_ids: Iterable[str], batch: int = 32) -> np.ndarray:
    """(n, F) float32 global features f_i = encoder(completed cloud) of the given scenes."""
    sids = list(scene_ids)
    exact = model.exact_copy()
    out = [exact.encoder(clouds(sids[i : i + batch])).cpu().numpy() for i in range(0, len(sids), batch)]
    return np.concatenate(out).astype(np.float32) if out else np.zeros((0, exact.encoder.out_dim), np.float32)


def model_and_clouds(checkpoint, pointcloud_root, seed: int = 0):
    """(model, tag, SceneClouds over the view store) for a `train_model` checkpoint."""
    from functools import partial
    from pathlib import Path

    from ragrasp.models.sampling import resolve_model
    from ragrasp.perception.store import read_views

    net, n_points, tag = resolve_model(checkpoint)
    return net, tag, SceneClouds(net, partial(read_views, Path(pointcloud_root)), n_points, seed)


def comp_model_with_tag(models_dir, want_tag: str, pointcloud_root):
    """(checkpoint, model, tag, clouds) of the run's +Comp nflow checkpoint whose model tag is ``want_tag``
    (the tag a D^succ or GAI shard records): the commands that redo part of a finished run
    (`ragrasp.gai.origin`, `ragrasp.bench.stage1`) must load exactly the model that wrote it."""
    from pathlib import Path

    for ckpt in sorted(Path(models_dir).glob("nflow*comp*/**/checkpoint.pt")):
        net, tag, clouds = model_and_clouds(ckpt, pointcloud_root)
        if tag == want_tag:
            return ckpt, net, tag, clouds
    raise FileNotFoundError(f"{models_dir}: no +Comp checkpoint with model tag {want_tag}")
