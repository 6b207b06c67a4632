"""Sampling a trained grasp model into the grasp store (source ``model``).

For every scene (object x scale) and every requested grasp type: one partial view of the scene,
resampled to the model's ``n_points`` (seeded by the scene id, so a scene's input does not depend on
the other scenes), ``n`` = 100 candidates, the ``keep`` = 10 of highest flow log-likelihood (spec
§3.7; the diffusion baseline ranks by its ODE log-density), batched over objects. The kept grasps of
all types of a scene become one shard of a *separate* dataset root (not the training store), with
``source = "model"``, record ids ``<tag>:<type folder>:<rank>`` and the log-likelihoods, the mode,
the seed and the model's config hash in the shard attributes. Shards already complete there are
skipped unless ``overwrite`` (a rerun resumes).

Modes: ``"base"`` -- the paper's Base nflow: random latents, the raw partial view (no completion);
``"completion"`` -- random latents, the view completed by the model's completion network first.
(Retrieval-initialised sampling re-uses `GraspFlowModel.latents_of` / `decode`.)
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from ragrasp.dataset.schema import type_folder
from ragrasp.dataset.shard import ShardData, make_shard
from ragrasp.dataset.store import is_complete, write_shard
from ragrasp.models.generators import GraspGenerator
from ragrasp.seeds import derive_seed

__all__ = ["SampleReport", "load_scene_points", "parse_scene_id", "resolve_model", "sample_to_store", "samples_shard"]

Mode = Literal["base", "completion"]
MODES: tuple[str, ...] = ("base", "completion")


@dataclass
class SampleReport:
    out_root: Path
    mode: str
    scene_ids: list[str]  # scenes written by this call
    skipped: list[str] = field(default_factory=list)  # complete shards left alone
    n_candidates: int = 0
    n_grasps: int = 0
    seconds: float = 0.0

    @property
    def candidates_per_s(self) -> float:
        return self.n_candidates / self.seconds if self.seconds > 0 else float("nan")


def parse_scene_id(scene_id: str) -> tuple[str, float]:
    """'<object_id>/scaleSSS' -> (object_id, scale in metres)."""
    oid, _, rest = str(scene_id).partition("/scale")
    if not oid or not rest.isdigit():
        raise ValueError(f"malformed scene id {scene_id!r}; expected '<object_id>/scaleSSS'")
    return oid, int(rest) / 1000.0


def resolve_model(model: GraspGenerator | str | os.PathLike, n_points: int | None = None) -> tuple[GraspGenerator, int, str]:
    """(model, n_points, tag) from a model or a checkpoint path (n_points from its TrainConfig)."""
    if isinstance(model, GraspGenerator):
        return model, int(n_points or 1024), model.cfg.version_hash()
    from ragrasp.models.checkpoints import load_model

    net, cfg = load_model(model)
    return net, int(n_points or cfg.n_points), cfg.version_hash()


def load_scene_points(views: np.ndarray, scene_id: str, n_points: int, seed: int = 0) -> np.ndarray:
    """One partial view of a scene (views (V, N, 3)) resampled to (n_points, 3) float32 with
    replacement, seeded by (seed, scene_id)."""
    views = np.asarray(getattr(views, "points", views), dtype=np.float32)
    rng = np.random.default_rng(derive_seed(seed, scene_id))
    view = views[rng.integers(len(views))]
    return view[rng.integers(len(view), size=n_points)]


def samples_shard(scene_id: str, groups: Sequence[tuple[int, Mapping[str, np.ndarray]]], tag: str,
                  attrs: Mapping[str, Any]) -> ShardData:  # fmt: skip
    """One scene's kept samples as a ``model`` shard. ``groups``: (type id, arrays) in order, arrays
    holding (k, ...) pregrasp / grasp / squeeze / log_prob (k may differ per type); record ids
    ``<tag>:<type folder>:<rank>``."""
    oid, scale = parse_scene_id(scene_id)
    cat = lambda key: np.concatenate([np.asarray(a[key]).reshape(len(a["log_prob"]), -1) for _, a in groups])  # noqa: E731
    rids = np.asarray([f"{tag}:{type_folder(t)}:{r:02d}" for t, a in groups for r in range(len(a["log_prob"]))])
    tids = np.concatenate([np.full(len(a["log_prob"]), t) for t, a in groups])
    return make_shard(oid, scale, cat("pregrasp"), cat("grasp"), cat("squeeze"), tids, source="model", record_id=rids,
                      attrs={"model": tag, **attrs, "keep": int(max(len(a["log_prob"]) for _, a in groups)),
                             "log_prob": [float(x) for x in cat("log_prob").reshape(-1)]})  # fmt: skip


def _types_for(type_ids: Iterable[int] | Mapping[str, Iterable[int]], scene_id: str) -> tuple[int, ...]:
    if isinstance(type_ids, Mapping):
        return tuple(int(t) for t in type_ids.get(scene_id, ()))
    return tuple(int(t) for t in type_ids)


def sample_to_store(
    model: GraspGenerator | str | os.PathLike,
    scene_ids: Iterable[str],
    out_root: str | os.PathLike,
    pointcloud_root: str | os.PathLike | None = None,
    *,
    type_ids: Iterable[int] | Mapping[str, Iterable[int]] = (1,),
    n: int = 100,
    keep: int = 10,
    mode: Mode = "base",
    seed: int = 0,
    n_points: int | None = None,
    batch_objects: int = 8,
    overwrite: bool = False,
    views_for: Callable[[str], Any] | None = None,
    progress: bool = False,
) -> SampleReport:
    """Sample ``keep`` of ``n`` grasps per (scene, type) and write one ``model`` shard per scene.

    model: a GraspFlowModel / GraspDiffusionModel or a `train_model` checkpoint path. type_ids: the
    same types for every scene, or {scene_id: types} (e.g. from a type selector). Views come from
    ``pointcloud_root`` (perception store) or ``views_for(scene_id)``.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    net, n_pts, tag = resolve_model(model, n_points)
    if views_for is None:
        if pointcloud_root is None:
            raise ValueError("sample_to_store needs pointcloud_root or views_for")
        from ragrasp.perception.store import read_views

        views_for = partial(read_views, Path(pointcloud_root))
    out_root = Path(out_root)
    scene_ids = list(dict.fromkeys(scene_ids))
    report = SampleReport(out_root, mode, [])
    todo: dict[tuple[int, ...], list[str]] = {}
    for sid in scene_ids:
        parse_scene_id(sid)
        if not overwrite and is_complete(out_root, sid):
            report.skipped.append(sid)
            continue
        types = _types_for(type_ids, sid)
        if types:
            todo.setdefault(types, []).append(sid)
    from tqdm.auto import tqdm

    bar = tqdm(total=sum(len(v) for v in todo.values()), desc=f"sample {mode}", disable=not progress)
    t0 = time.perf_counter()
    try:
        for types, sids in todo.items():
            for start in range(0, len(sids), max(1, batch_objects)):
                chunk = sids[start : start + max(1, batch_objects)]
                pts = np.stack([load_scene_points(views_for(s), s, n_pts, seed) for s in chunk])
                gens = [torch.Generator().manual_seed(derive_seed(seed + 1, s)) for s in chunk]
                tid = torch.tensor([types] * len(chunk), dtype=torch.long)
                out = net.sample(pts, tid, n=n, keep=keep, generator=gens, complete=(mode == "completion"))
                arrays = out.numpy()  # (B, T, keep, ...)
                for b, sid in enumerate(chunk):
                    groups = [(t, {k: v[b][i] for k, v in arrays.items()}) for i, t in enumerate(types)]
                    shard = samples_shard(sid, groups, tag,
                                          {"model_kind": net.cfg.kind, "mode": mode, "seed": int(seed),
                                           "n_candidates": int(n), "n_points": int(n_pts)})  # fmt: skip
                    write_shard(out_root, shard, overwrite=True)
                    report.scene_ids.append(sid)
                    report.n_grasps += len(shard)
                    report.n_candidates += n * len(types)
                    bar.update(1)
    finally:
        bar.close()
    report.seconds = time.perf_counter() - t0
    return report
