"""Training of the grasp models (nflow and the diffusion baseline): data, loop, checkpoints, curves.

Recipe (spec ``learning_models.md`` §3.6): batch 256, AdamW (lr 1e-3, weight decay 0.01), cosine
annealing to 1e-4 over the run, gradient-norm clipping at 10 (a gradient tensor with a NaN/inf is
zeroed first), seed 0. Iteration 0 is the data-initialisation batch (ActNorm, the diffusion
normaliser): its loss is recorded but no optimiser step is taken; iterations 1..max_iter-1 step.
Validation every ``val_every`` iterations on ``val_batches`` fixed batches of the held-out objects.

Data (spec §6): every batch item picks a grasp type uniformly, then a scene (object x scale) among
those holding valid grasps of that type, then one of those grasps (``balance="type_object"``; or
uniformly over all grasps, ``"grasp"``), then one of the scene's partial views, resampled to
``n_points`` with replacement. The draws come from ``numpy.random.default_rng([seed, step])``, so a
batch is a pure function of (seed, step): a resumed run sees exactly the batches it would have seen.
Training data = the store's *valid* grasps (evaluator verdict, else the source's flag).

Checkpoints (``<out_dir>/checkpoint.pt``, written atomically) hold the model, optimiser, scheduler,
the model's noise generator, the global RNG states, the step, the loss history, the config and the
data split, so a run stopped anywhere continues with identical losses (same thread count and torch
build). Starting `train_model` again on the same ``out_dir`` resumes (or returns at once when the run
has finished); a different config or different data there is refused. Every ``ckpt_every``
iterations and at the end an immutable copy is kept as ``<out_dir>/snapshots/step_NNNNNN.pt``
(`list_snapshots`; each loads with `load_model`), e.g. for likelihood-vs-iteration curves; a resumed
run leaves the same snapshots as an uninterrupted one. Loss curves go to
``losses.parquet`` (one row per iteration, plus validation rows) and ``losses.png``.

Sizes (`TrainConfig.preset_config`), measured on one core of the shared 2-core CPU: ``tiny`` (small
encoder on 256 points, 4-layer flow K = 8, batch 32, 60 iterations) ~0.08 s/iteration, seconds per
model; ``demo`` (1024 points, 12 layers K = 16, batch 128, 2000 iterations) ~1.2 s/iteration (nflow),
~0.85 (diffusion), i.e. ~40 min; ``full`` is the spec's model and schedule (default encoder, 24
layers, K = 32, batch 256, 50 000 iterations) at ~7 s/iteration, ~4 days: a GPU-class budget.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import random
import time
from collections.abc import Callable, Iterable
from dataclasses import asdict, is_dataclass
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pyarrow as pa
import torch
from pydantic import BaseModel, ConfigDict, Field

from ragrasp.atomic import atomic_path, write_parquet
from ragrasp.dataset.store import list_shards, read_arrays, shard_dir
from ragrasp.dataset.torch_dataset import GraspDataset
from ragrasp.hand.pose import rotation_facing
from ragrasp.models.grasp_model import GraspBatch, GraspModelBase, GraspModelConfig, build_model
from ragrasp.validation import deep_merge, validate_config

__all__ = [
    "CHECKPOINT_NAME",
    "TrainConfig",
    "TrajectoryDataset",
    "batch_indices",
    "load_checkpoint",
    "load_model",
    "list_snapshots",
    "split_scenes",
    "synthetic_fixture",
    "train_model",
    "training_cache_key",
]

CHECKPOINT_VERSION = 1
CHECKPOINT_NAME = "checkpoint.pt"
SNAPSHOT_DIR = "snapshots"
LOSSES_NAME = "losses.parquet"
PLOT_NAME = "losses.png"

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
    model: GraspModelConfig = Field(default_factory=GraspModelConfig)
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


# ------------------------------------------------------------------------------------------------
# data


def _scene_object(scene_id: str) -> str:
    return scene_id.split("/")[0]


def split_scenes(
    dataset_root: str | os.PathLike, held_out_fraction: float = 0.25, seed: int = 0, scene_ids: Iterable[str] | None = None
) -> tuple[list[str], list[str]]:
    """(train scene ids, held-out scene ids), split by *object* (all scales of an object together).

    Uses `ragrasp.models.pairs.split_object_ids` (stratified by object kind, seeded hash order, the
    same split as the completion network's). When stratification holds out nothing (every kind has
    a single object) but there are >= 2 objects, the first ceil(fraction x n) objects in seeded hash
    order are held out instead.
    """
    from ragrasp.models.pairs import split_object_ids

    scenes = sorted(scene_ids) if scene_ids is not None else list_shards(dataset_root)
    objects = sorted({_scene_object(s) for s in scenes})
    _, held = split_object_ids(objects, held_out_fraction, seed)
    if not held and held_out_fraction > 0 and len(objects) >= 2:
        order = sorted(objects, key=lambda o: hashlib.sha256(f"{int(seed)}:{o}".encode()).hexdigest())
        held = order[: max(1, min(len(objects) - 1, math.ceil(held_out_fraction * len(objects))))]
    held_set = set(held)
    return [s for s in scenes if _scene_object(s) not in held_set], [s for s in scenes if _scene_object(s) in held_set]


def _views_reader(pointcloud_root: str | os.PathLike) -> Callable[[str], np.ndarray]:
    from ragrasp.perception.store import read_views

    return partial(read_views, Path(pointcloud_root))


class TrajectoryDataset(GraspDataset):
    """`GraspDataset` with all three poses: items are dicts with points (n_points, 3) float32,
    pregrasp / grasp / squeeze (29,) float32 and type_id (int64); `batch` assembles a GraspBatch.

    The same filtering as GraspDataset (valid grasps, ``types``, ``scene_ids``); all scenes' views
    are cached by default (``cache_scenes``)."""

    def __init__(
        self,
        root: str | os.PathLike,
        views_for,
        *,
        n_points: int = 1024,
        seed: int = 0,
        only_valid: bool = True,
        types: Iterable[int] | None = None,
        scene_ids: Iterable[str] | None = None,
        cache_scenes: int = 100_000,
    ) -> None:
        types = None if types is None else sorted({int(t) for t in types})
        super().__init__(root, views_for, n_points=n_points, seed=seed, only_valid=only_valid, types=types,
                         scene_ids=scene_ids, cache_scenes=cache_scenes)  # fmt: skip
        pre, sq = [], []
        for k, sid in enumerate(self.scene_ids):
            a, _ = read_arrays(shard_dir(self.root, sid),
                               ("pregrasp", "grasp", "squeeze", "type_id", "evaluated", "success", "source_success"))  # fmt: skip
            keep = np.ones(len(a["grasp"]), bool)
            if only_valid:
                keep &= np.where(a["evaluated"], a["success"], a["source_success"] == 1)
            if types is not None:
                keep &= np.isin(a["type_id"], types)
            rows = np.flatnonzero(self.scene_of == k)
            if int(keep.sum()) != len(rows) or not np.array_equal(a["grasp"][keep].astype(np.float32), self.grasps[rows]):
                raise RuntimeError(f"TrajectoryDataset: grasp filter of scene {sid} disagrees with GraspDataset's")
            pre.append(a["pregrasp"][keep])
            sq.append(a["squeeze"][keep])
        self.pregrasps = np.concatenate(pre).astype(np.float32) if pre else np.zeros((0, 29), np.float32)
        self.squeezes = np.concatenate(sq).astype(np.float32) if sq else np.zeros((0, 29), np.float32)
        # (type, scene) -> item indices, for type/object-balanced batches
        self.groups: dict[int, dict[int, np.ndarray]] = {}
        for t in np.unique(self.type_ids):
            rows_t = np.flatnonzero(self.type_ids == t)
            self.groups[int(t)] = {int(s): rows_t[self.scene_of[rows_t] == s] for s in np.unique(self.scene_of[rows_t])}

    def fingerprint(self) -> str:
        h = hashlib.sha256()
        h.update(json.dumps(self.scene_ids).encode())
        for arr in (self.pregrasps, self.grasps, self.squeezes, self.type_ids):
            h.update(np.ascontiguousarray(arr).tobytes())
        return h.hexdigest()[:16]

    def __getitem__(self, index: int) -> dict:
        points, grasp, type_id = super().__getitem__(index)
        return {"points": points, "pregrasp": torch.from_numpy(self.pregrasps[index].copy()), "grasp": grasp,
                "squeeze": torch.from_numpy(self.squeezes[index].copy()), "type_id": type_id}  # fmt: skip

    def batch(self, indices: np.ndarray, rng: np.random.Generator) -> GraspBatch:
        """Items `indices`, each with a view and points drawn from `rng`."""
        idx = np.asarray(indices, dtype=np.int64)
        pts = np.empty((len(idx), self.n_points, 3), np.float32)
        for k, i in enumerate(idx):
            views = self._views(self.scene_ids[self.scene_of[i]])
            view = views[rng.integers(len(views))]
            pts[k] = view[rng.integers(len(view), size=self.n_points)]
        t = lambda a: torch.from_numpy(np.ascontiguousarray(a[idx]))  # noqa: E731
        return GraspBatch(torch.from_numpy(pts), t(self.pregrasps), t(self.grasps), t(self.squeezes), t(self.type_ids))


def batch_indices(data: TrajectoryDataset, batch_size: int, rng: np.random.Generator, balance: str = "type_object") -> np.ndarray:
    """Item indices of one batch (with replacement): type-then-object balanced, or uniform."""
    if len(data) == 0:
        raise ValueError("no grasps to draw a batch from")
    if balance == "grasp":
        return rng.integers(len(data), size=batch_size)
    types = sorted(data.groups)
    out = np.empty(batch_size, np.int64)
    for k in range(batch_size):
        by_scene = data.groups[types[rng.integers(len(types))]]
        scenes = sorted(by_scene)
        rows = by_scene[scenes[rng.integers(len(scenes))]]
        out[k] = rows[rng.integers(len(rows))]
    return out


def _draw(data: TrajectoryDataset, cfg: TrainConfig, key: Iterable[int]) -> GraspBatch:
    rng = np.random.default_rng([int(x) for x in key])
    return data.batch(batch_indices(data, cfg.batch_size, rng, cfg.balance), rng)


def training_cache_key(cfg: TrainConfig, dataset_root: str | os.PathLike, scene_ids: Iterable[str] | None = None) -> str:
    """A key for caching a training run on (config, dataset version): the config hash and a hash of
    the valid grasps (poses, types, scene ids) of the store, without reading any point cloud."""
    data = TrajectoryDataset(dataset_root, lambda sid: np.zeros((1, 1, 3), np.float32), types=cfg.types,
                             scene_ids=scene_ids)  # fmt: skip
    return f"{cfg.version_hash()}-{data.fingerprint()}"


# ------------------------------------------------------------------------------------------------
# checkpoints


def _completion_config(model: GraspModelBase) -> dict | None:
    net = model.completion
    if net is None:
        return None
    cfg = getattr(net, "cfg", None)
    return asdict(cfg) if is_dataclass(cfg) else None


def _save(path: Path, state: dict) -> Path:
    with atomic_path(path) as tmp:
        torch.save(state, tmp)
    return path


def snapshot_path(out_dir: str | os.PathLike, step: int) -> Path:
    """``<out_dir>/snapshots/step_NNNNNN.pt``: the immutable checkpoint of iteration ``step``."""
    return Path(out_dir) / SNAPSHOT_DIR / f"step_{int(step):06d}.pt"


def _snapshot(ckpt_path: Path, out_dir: Path, step: int) -> Path:
    """Freeze the checkpoint just written as the snapshot of ``step`` (kept if it already exists).

    A hard link is enough: `checkpoint.pt` is only ever replaced by an atomic rename, never written
    in place, so the linked inode keeps this step's bytes. Falls back to an atomic copy where the
    file system has no hard links."""
    snap = snapshot_path(out_dir, step)
    if snap.exists():
        return snap
    snap.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(ckpt_path, snap)
    except OSError:
        import shutil

        with atomic_path(snap) as tmp:
            shutil.copyfile(ckpt_path, tmp)
    return snap


def list_snapshots(out_dir: str | os.PathLike) -> list[tuple[int, Path]]:
    """(step, path) of every snapshot of a training run, by increasing step; each loads with `load_model`.

    Snapshots are written at every ``ckpt_every`` iterations and at the end (``max_iter``); a
    resumed run writes the same ones as an uninterrupted run (the stop of ``stop_after`` is not a
    snapshot unless it falls on one of those steps)."""
    folder = Path(out_dir) / SNAPSHOT_DIR
    if not folder.is_dir():
        return []
    out = []
    for p in folder.glob("step_*.pt"):
        digits = p.stem[len("step_"):]
        if digits.isdigit():
            out.append((int(digits), p))
    return sorted(out)


def load_checkpoint(path: str | os.PathLike) -> dict:
    """The raw checkpoint dict (CPU tensors), after a version check."""
    state = torch.load(Path(path), map_location="cpu", weights_only=False)
    if not isinstance(state, dict) or state.get("version") != CHECKPOINT_VERSION or state.get("kind") != "ragrasp.grasp_model":
        raise ValueError(f"{path} is not a ragrasp grasp-model checkpoint (version {CHECKPOINT_VERSION})")
    return state


def _model_from_state(state: dict) -> GraspModelBase:
    model = build_model(GraspModelConfig.model_validate(state["model_config"]))
    if state.get("completion_config") is not None:
        from ragrasp.models.completion import CompletionConfig, CompletionNet

        model.set_completion(CompletionNet(CompletionConfig(**state["completion_config"])))
    model.load_state_dict(state["model"])
    return model


def load_model(path: str | os.PathLike) -> tuple[GraspModelBase, TrainConfig]:
    """(model in eval mode, its TrainConfig) from a checkpoint of `train_model`."""
    state = load_checkpoint(path)
    model = _model_from_state(state)
    model.eval()
    return model, TrainConfig.model_validate(state["train_config"])


# ------------------------------------------------------------------------------------------------
# loss curves


def _history_table(history: list[dict]) -> pa.Table:
    keys = ["step", "split", "loss", "nll", "diffusion", "trans", "rot", "joint", "lr", "grad_norm", "time_s"]
    cols: dict[str, list] = {k: [] for k in keys}
    for row in history:
        for k in keys:
            v = row.get(k)
            cols[k].append(v if v is not None else (None if k == "split" else float("nan")))
    types = {"step": pa.int64(), "split": pa.string()}
    return pa.table({k: pa.array(v, type=types.get(k, pa.float64())) for k, v in cols.items()})


def write_curves(history: list[dict], out_dir: Path, title: str = "") -> tuple[Path, Path]:
    """``losses.parquet`` and ``losses.png`` (matplotlib Agg) of a loss history."""
    pq_path = write_parquet(_history_table(history), out_dir / LOSSES_NAME)
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    train = [r for r in history if r["split"] == "train"]
    val = [r for r in history if r["split"] == "val"]
    gen_key = "nll" if any(r.get("nll") is not None for r in history) else "diffusion"
    for rows, style, label in ((train, "-", "train"), (val, "o-", "val")):
        if rows:
            axes[0].plot([r["step"] for r in rows], [r["loss"] for r in rows], style, label=f"{label} total", ms=3)
            axes[0].plot([r["step"] for r in rows], [r.get(gen_key) for r in rows], style, label=f"{label} {gen_key}", ms=3, alpha=0.6)
    axes[0].set_xlabel("iteration")
    axes[0].set_ylabel("loss")
    axes[0].legend()
    for key in ("trans", "rot", "joint"):
        if train:
            axes[1].semilogy([r["step"] for r in train], [max(r[key], 1e-12) for r in train], label=f"train {key}")
        if val:
            axes[1].semilogy([r["step"] for r in val], [max(r[key], 1e-12) for r in val], "o--", ms=3, label=f"val {key}")
    axes[1].set_xlabel("iteration")
    axes[1].set_ylabel("head SmoothL1")
    axes[1].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    png_path = out_dir / PLOT_NAME
    with atomic_path(png_path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
    return pq_path, png_path


# ------------------------------------------------------------------------------------------------
# the loop


def _lr(opt: torch.optim.Optimizer) -> float:
    return float(opt.param_groups[0]["lr"])


def _floats(parts: dict[str, torch.Tensor]) -> dict[str, float]:
    return {k: float(v.detach()) for k, v in parts.items()}


def _validate(model: GraspModelBase, val: TrajectoryDataset | None, cfg: TrainConfig, step: int) -> dict | None:
    if val is None or len(val) == 0 or cfg.val_batches == 0:
        return None
    model.eval()
    gen = torch.Generator().manual_seed(cfg.seed + 7919)
    rows = []
    try:
        with torch.no_grad():
            for j in range(cfg.val_batches):
                batch = _draw(val, cfg, (cfg.seed, 1, j))
                loss, parts = model.loss(batch, gen)
                rows.append({"loss": float(loss), **_floats(parts)})
    finally:
        model.train()
    return {"step": step, "split": "val", **{k: float(np.mean([r[k] for r in rows])) for k in rows[0]}}


def train_model(
    cfg: TrainConfig,
    dataset_root: str | os.PathLike,
    pointcloud_root: str | os.PathLike | None,
    out_dir: str | os.PathLike,
    *,
    train_scenes: Iterable[str] | None = None,
    val_scenes: Iterable[str] | None = None,
    views_for: Callable[[str], Any] | None = None,
    stop_after: int | None = None,
    progress: bool = True,
) -> Path:
    """Train (or resume) one model; returns the checkpoint path ``<out_dir>/checkpoint.pt``.

    dataset_root: a grasp store (its valid grasps are the training data); pointcloud_root: the
    perception store with every scene's partial views (or pass ``views_for(scene_id) -> (V, N, 3)``).
    By default the scenes are split by object with `split_scenes` (``cfg.held_out_fraction``): the
    held-out objects give the validation loss and are recorded in the checkpoint for evaluation.
    ``stop_after``: stop (with a checkpoint) once this many iterations are done in total, e.g. to
    test resuming; a later call continues.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = out_dir / CHECKPOINT_NAME
    if views_for is None:
        if pointcloud_root is None:
            raise ValueError("train_model needs pointcloud_root or views_for")
        views_for = _views_reader(pointcloud_root)
    if train_scenes is None:
        tr, held = split_scenes(dataset_root, cfg.held_out_fraction, cfg.split_seed)
        train_scenes = tr
        val_scenes = held if val_scenes is None else val_scenes
    train_scenes, val_scenes = sorted(train_scenes), sorted(val_scenes or [])
    data = TrajectoryDataset(dataset_root, views_for, n_points=cfg.n_points, seed=cfg.seed, types=cfg.types,
                             scene_ids=train_scenes)  # fmt: skip
    if len(data) == 0:
        raise ValueError(f"no valid training grasps in {dataset_root} for {len(train_scenes)} training scenes")
    val = TrajectoryDataset(dataset_root, views_for, n_points=cfg.n_points, seed=cfg.seed, types=cfg.types,
                            scene_ids=val_scenes) if val_scenes else None  # fmt: skip
    data_meta = {"train_scenes": train_scenes, "val_scenes": val_scenes, "n_train": len(data),
                 "n_val": len(val) if val is not None else 0, "fingerprint": data.fingerprint()}  # fmt: skip

    torch.manual_seed(cfg.seed)
    model = build_model(cfg.model)
    if cfg.completion_checkpoint:
        from ragrasp.models.completion import load_completion_checkpoint

        model.set_completion(load_completion_checkpoint(cfg.completion_checkpoint)[0])
    model.train()
    params = model.trainable_parameters()
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(cfg.max_iter - 1, 1), eta_min=cfg.lr_min)
    gen = torch.Generator().manual_seed(cfg.seed)
    step, history, elapsed = 0, [], 0.0

    if ckpt_path.exists():
        state = load_checkpoint(ckpt_path)
        if state["config_hash"] != cfg.version_hash():
            raise ValueError(f"{ckpt_path} was trained with another config ({state['config_hash']} != "
                             f"{cfg.version_hash()}); use another out_dir")  # fmt: skip
        if state["data"]["fingerprint"] != data_meta["fingerprint"]:
            raise ValueError(f"{ckpt_path} was trained on other data (fingerprint {state['data']['fingerprint']} != "
                             f"{data_meta['fingerprint']}); use another out_dir")  # fmt: skip
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        gen.set_state(state["generator"])
        torch.set_rng_state(state["torch_rng"])
        np.random.set_state(state["numpy_rng"])
        random.setstate(state["python_rng"])
        step, history, elapsed = int(state["step"]), list(state["history"]), float(state.get("elapsed_s", 0.0))

    def save() -> Path:
        """Write the checkpoint; at a snapshot step (every ``ckpt_every``, and the end) freeze a copy."""
        state = {
            "version": CHECKPOINT_VERSION, "kind": "ragrasp.grasp_model", "config_hash": cfg.version_hash(),
            "train_config": cfg.model_dump(mode="json"), "model_config": cfg.model.model_dump(mode="json"),
            "completion_config": _completion_config(model), "model": model.state_dict(),
            "optimizer": opt.state_dict(), "scheduler": sched.state_dict(), "generator": gen.get_state(),
            "torch_rng": torch.get_rng_state(), "numpy_rng": np.random.get_state(), "python_rng": random.getstate(),
            "step": step, "finished": step >= cfg.max_iter, "history": history, "data": data_meta,
            "elapsed_s": elapsed,
        }  # fmt: skip
        _save(ckpt_path, state)
        if step > 0 and (step % cfg.ckpt_every == 0 or step >= cfg.max_iter):
            _snapshot(ckpt_path, out_dir, step)
        write_curves(history, out_dir, f"{cfg.model.kind} ({cfg.preset}) {cfg.version_hash()}")
        return ckpt_path

    (out_dir / "train_config.json").write_text(cfg.model_dump_json(indent=2))
    if step >= cfg.max_iter:
        if not (out_dir / LOSSES_NAME).exists():
            write_curves(history, out_dir)
        return ckpt_path

    end = cfg.max_iter if stop_after is None else min(cfg.max_iter, int(stop_after))
    from tqdm.auto import tqdm

    bar = tqdm(total=cfg.max_iter, initial=step, desc=f"train {cfg.model.kind}/{cfg.preset}", disable=not progress,
               dynamic_ncols=True)  # fmt: skip
    try:
        while step < end:
            t0 = time.perf_counter()
            batch = _draw(data, cfg, (cfg.seed, 0, step))
            lr = _lr(opt)
            if step == 0:
                with torch.no_grad():  # data-dependent init (ActNorm / normaliser); no optimiser step
                    loss, parts = model.loss(batch, gen)
                grad_norm = float("nan")
            else:
                loss, parts = model.loss(batch, gen)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                for p in params:
                    if p.grad is not None and not bool(torch.isfinite(p.grad).all()):
                        p.grad.zero_()
                grad_norm = float(torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip))
                opt.step()
                sched.step()
            elapsed += time.perf_counter() - t0
            history.append({"step": step, "split": "train", "loss": float(loss.detach()), **_floats(parts), "lr": lr,
                            "grad_norm": grad_norm, "time_s": elapsed})  # fmt: skip
            step += 1
            bar.update(1)
            bar.set_postfix(loss=f"{float(loss.detach()):.4f}")
            if step % cfg.val_every == 0 or step == cfg.max_iter:
                row = _validate(model, val, cfg, step)
                if row is not None:
                    history.append({**row, "lr": lr, "time_s": elapsed})
            if step % cfg.ckpt_every == 0 and step < end:
                save()
    finally:
        bar.close()
    return save()


# ------------------------------------------------------------------------------------------------
# a synthetic fixture (tests, smoke runs): no simulation, structured and learnable


def synthetic_fixture(
    dataset_root: str | os.PathLike,
    pointcloud_root: str | os.PathLike,
    *,
    n_objects: int = 4,
    scales: tuple[float, ...] = (0.06,),
    type_ids: tuple[int, ...] = (1, 2),
    grasps_per_type: int = 8,
    n_views: int = 2,
    n_points_view: int = 512,
    seed: int = 0,
) -> list[str]:
    """Write a small *synthetic* grasp store and views (boxes ``synthbox_NNN``); returns the scene ids.

    Not physics: each grasp puts the palm against a face of the box (approach along a random signed
    axis, a roll that depends on the type, small noise), joints are a per-type pre-shape plus noise,
    the squeeze closes 0.1 rad further and the pre-grasp is retracted 2 cm with a more open hand.
    Views are random-camera-visible faces of the box surface. Grasps are flagged as source successes
    (source ``synth``), so they are all training data.
    """
    from ragrasp.dataset.store import make_shard, write_shard
    from ragrasp.hand.kinematics import joint_limits
    from ragrasp.perception.partial_cloud import PartialViews
    from ragrasp.perception.store import write_views

    lo, hi = joint_limits()
    rng = np.random.default_rng(seed)
    scenes = []
    for i in range(n_objects):
        aspect = rng.uniform(0.4, 1.0, size=3)
        for scale in scales:
            half = aspect / np.linalg.norm(aspect) * scale
            oid = f"synthbox_{i:03d}"
            # views: uniform surface samples of the faces a random camera sees
            views = []
            for _ in range(n_views):
                cam = rng.normal(size=3)
                cam /= np.linalg.norm(cam)
                pts = []
                for ax in range(3):
                    for sgn in (-1.0, 1.0):
                        if sgn * cam[ax] <= 0:
                            continue
                        p = rng.uniform(-1, 1, size=(n_points_view, 3)) * half
                        p[:, ax] = sgn * half[ax]
                        pts.append(p)
                pts = np.concatenate(pts)
                views.append(pts[rng.integers(len(pts), size=n_points_view)])
            pv = PartialViews(points=np.asarray(views, np.float32), extrinsics=np.tile(np.eye(4), (n_views, 1, 1)),
                              intrinsics=np.tile(np.eye(3), (n_views, 1, 1)), image_sizes=np.full((n_views, 2), 64),
                              backend="multiray", seed=seed, n_hits=np.full(n_views, n_points_view))  # fmt: skip
            from ragrasp.objects.asset import scene_id as make_scene_id

            sid = make_scene_id(oid, scale)
            write_views(pointcloud_root, pv, scene_id=sid, overwrite=True)
            pre, grasp, squeeze, tids = [], [], [], []
            for t in type_ids:
                shape = np.clip(lo + (hi - lo) * (0.2 + 0.5 * ((t * 0.37) % 1.0)), lo, hi)
                for _ in range(grasps_per_type):
                    ax = rng.integers(3)
                    approach = np.zeros(3)
                    approach[ax] = rng.choice([-1.0, 1.0])
                    approach += rng.normal(scale=0.05, size=3)
                    approach /= np.linalg.norm(approach)
                    R = rotation_facing(approach, t * np.pi / 4 + rng.normal(scale=0.05))
                    reach = float(np.abs(half) @ np.abs(approach))
                    wrist_t = -R @ np.array([0.01, -(0.0111 + reach + 0.002), 0.07])
                    from scipy.spatial.transform import Rotation

                    q = Rotation.from_matrix(R).as_quat(scalar_first=True)
                    j = np.clip(shape + rng.normal(scale=0.05, size=len(lo)), lo, hi)
                    grasp.append(np.concatenate([wrist_t, q, j]))
                    squeeze.append(np.concatenate([wrist_t, q, np.clip(j + 0.1, lo, hi)]))
                    pre.append(np.concatenate([wrist_t - 0.02 * approach, q, np.clip(j - 0.3, lo, hi)]))
                    tids.append(t)
            shard = make_shard(oid, scale, np.array(pre), np.array(grasp), np.array(squeeze), np.array(tids),
                               source="synth", source_success=1)  # fmt: skip
            write_shard(dataset_root, shard, overwrite=True)
            scenes.append(sid)
    return scenes
