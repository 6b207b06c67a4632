"""Training of the grasp generators (nflow and the diffusion baseline) on a grasp store.

`train_model` is the glue: split the scenes by object, build the training / validation data sets
(`ragrasp.models.data`), build the generator (`ragrasp.models.generators`, optionally with a frozen
completion network), and run the one training loop (`ragrasp.models.fit`) with the grasp-checkpoint
header (`ragrasp.models.checkpoints`) and loss curves (`ragrasp.models.curves`). Recipe and sizes:
`ragrasp.models.train_config`.

Checkpoints (``<out_dir>/checkpoint.pt``, written atomically) hold the model, optimiser, scheduler,
the model's noise generator, the global RNG states, the step, the loss history, the config and the
data split, so a run stopped anywhere continues with identical losses (same thread count and torch
build). Starting `train_model` again on the same ``out_dir`` resumes (or returns at once when the run
has finished); a different config or different data there is refused. Every ``ckpt_every``
iterations and at the end an immutable copy is kept as ``<out_dir>/snapshots/step_NNNNNN.pt``
(`list_snapshots`; each loads with `load_model`), e.g. for likelihood-vs-iteration curves; a resumed
run leaves the same snapshots as an uninterrupted one. Loss curves go to ``losses.parquet`` (one
row per iteration, plus validation rows) and ``losses.png``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch

from ragrasp.atomic import write_text
from ragrasp.models import fit as _fit
from ragrasp.models.checkpoints import CHECKPOINT_NAME, grasp_checkpoint_header, load_checkpoint, train_config_of
from ragrasp.models.curves import LOSSES_NAME, write_curves
from ragrasp.models.data import GraspBatches, TrajectoryDataset, split_scenes, views_reader
from ragrasp.models.generators import build_model
from ragrasp.models.train_config import TrainConfig

__all__ = [
    "SNAPSHOT_DIR",
    "list_snapshots",
    "snapshot_path",
    "train_model",
]

SNAPSHOT_DIR = "snapshots"


def snapshot_path(out_dir: str | os.PathLike, step: int) -> Path:
    """``<out_dir>/snapshots/step_NNNNNN.pt``: the immutable checkpoint of iteration ``step``."""
    return _fit.snapshot_path(Path(out_dir) / SNAPSHOT_DIR, step)


def list_snapshots(out_dir: str | os.PathLike) -> list[tuple[int, Path]]:
    """(step, path) of every snapshot of a training run, by increasing step; each loads with `load_model`.

    Snapshots are written at every ``ckpt_every`` iterations and at the end (``max_iter``); a
    resumed run writes the same ones as an uninterrupted run (the stop of ``stop_after`` is not a
    snapshot unless it falls on one of those steps)."""
    return _fit.list_snapshots(Path(out_dir) / SNAPSHOT_DIR)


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
    on_step: Callable[[dict, int], None] | None = None,
) -> Path:
    """Train (or resume) one model; returns the checkpoint path ``<out_dir>/checkpoint.pt``.

    dataset_root: a grasp store (its valid grasps are the training data); pointcloud_root: the
    perception store with every scene's partial views (or pass ``views_for(scene_id) -> (V, N, 3)``).
    By default the scenes are split by object with `split_scenes` (``cfg.held_out_fraction``): the
    held-out objects give the validation loss and are recorded in the checkpoint for evaluation.
    ``stop_after``: stop (with a checkpoint) once this many iterations are done in total, e.g. to
    test resuming; a later call continues. ``on_step(row, max_iter)``: after every iteration
    (`ragrasp.models.fit.fit`), e.g. progress lines where no terminal shows the tqdm bar.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt_path = out_dir / CHECKPOINT_NAME
    if views_for is None:
        if pointcloud_root is None:
            raise ValueError("train_model needs pointcloud_root or views_for")
        views_for = views_reader(pointcloud_root)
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
        from ragrasp.models.checkpoints import load_completion_checkpoint

        model.set_completion(load_completion_checkpoint(cfg.completion_checkpoint)[0])

    def accept(state: dict) -> None:
        if train_config_of(state) != cfg:
            raise ValueError(f"{ckpt_path} was trained with another config ({state['config_hash']} != "
                             f"{cfg.version_hash()}); use another out_dir")  # fmt: skip
        if state["data"]["fingerprint"] != data_meta["fingerprint"]:
            raise ValueError(f"{ckpt_path} was trained on other data (fingerprint {state['data']['fingerprint']} != "
                             f"{data_meta['fingerprint']}); use another out_dir")  # fmt: skip

    write_text(cfg.model_dump_json(indent=2), out_dir / "train_config.json")
    title = f"{cfg.model.kind} ({cfg.preset}) {cfg.version_hash()}"
    use_val = val if val is not None and len(val) > 0 else None
    with torch_threads(cfg.threads):
        _fit.fit(
            model, GraspBatches(data, cfg.batch_size, cfg.seed, cfg.balance, stream=0), cfg.fit_config(),
            val=GraspBatches(use_val, cfg.batch_size, cfg.seed, cfg.balance, stream=1) if use_val is not None else None,
            checkpoint_path=ckpt_path, header=lambda: grasp_checkpoint_header(cfg, model, data_meta), accept=accept,
            load=load_checkpoint, on_save=lambda history: write_curves(history, out_dir, title),
            snapshot_dir=out_dir / SNAPSHOT_DIR, stop_after=stop_after, progress=progress,
            desc=f"train {cfg.model.kind}/{cfg.preset}", on_step=on_step,
        )  # fmt: skip
    if not (out_dir / LOSSES_NAME).exists():  # a finished run found without its curves
        write_curves(load_checkpoint(ckpt_path)["history"], out_dir)
    return ckpt_path


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run a block on `n` torch intra-op threads (the run's own setting, `TrainSettings.threads`), then
    restore the caller's count: the count changes the weights, so it must not leak into the next run."""
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)

