"""Learning-core tasks: one training task per model (cached on config + dataset content), its
held-out evaluation, and the Table-3 report."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
import torch
from prefect import task
from prefect.artifacts import create_markdown_artifact, create_table_artifact

from ragrasp.dataset.fingerprint import valid_grasps_fingerprint
from ragrasp.dataset.manifest import read_manifest
from ragrasp.models.data import split_scenes
from ragrasp.models.evaluation import evaluate_model, write_table3
from ragrasp.models.train_config import TrainConfig
from ragrasp.models.training import train_model
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.sim.protocol import EvalProtocol
from tasks.common import LEARNING, cached_options
from tasks.inputs import SampleSpec, TrainData
from tasks.progress import TrainingProgress
from tasks.objects import object_set


@task(name="split-dataset")
def split(dataset_root: Path, held_out_fraction: float, seed: int) -> tuple[list[str], list[str], list[int], str]:
    """(train scenes, held-out scenes, grasp types with valid training grasps, data key).

    The data key is ``<default TrainConfig hash>-<fingerprint of the training scenes' valid grasps>``,
    read straight from the shards (`valid_grasps_fingerprint`, equal to the dataset's fingerprint):
    no dataset is built to compute it."""
    train, held_out = split_scenes(dataset_root, held_out_fraction, seed)
    table = read_manifest(dataset_root).to_pylist()
    train_objects = {s.split("/")[0] for s in train}
    types = sorted({r["type_id"] for r in table if r["object_id"] in train_objects and r["n_valid"] > 0})
    return train, held_out, types, f"{TrainConfig().version_hash()}-{valid_grasps_fingerprint(dataset_root, train)}"


@task(name="train-model", **cached_options(code=LEARNING))
def train(cfg: TrainConfig, data: TrainData, out_dir: Path, completion: Path | None = None) -> Path:
    """Train (or resume) one model in `out_dir/data-<fingerprint>`; `data.data_key` is part of the cache key.

    The run folder is keyed on the data fingerprint because train_model (rightly) refuses to resume a
    checkpoint trained on other data: a changed dataset gets a fresh folder instead of blocking forever.
    ``completion``: a completion checkpoint (often an upstream task's future): train on completed clouds.
    """
    if completion is not None:
        cfg = cfg.model_copy(update={"completion_checkpoint": str(completion)})
    out_dir = Path(out_dir) / f"data-{data.data_key.rsplit('-', 1)[-1][:16]}"
    # no tqdm bar in a pool worker: log lines every ~10 %, a progress artifact, then one summary line
    progress = TrainingProgress(f"train {out_dir.parent.name} {cfg.model.kind}/{cfg.preset} {cfg.version_hash()[:8]}")
    ckpt = train_model(cfg, data.dataset_root, data.pointcloud_root, out_dir, train_scenes=list(data.train_scenes),
                       val_scenes=list(data.val_scenes), progress=False, on_step=progress)  # fmt: skip
    progress.summary(f", checkpoint {ckpt}")
    return ckpt


@task(name="evaluate-model", **cached_options(code=LEARNING, reads=("checkpoint",)))
def evaluate(checkpoint: Path, *, spec: SampleSpec, mode: str, objects_cfg: ObjectSetConfig, protocol: EvalProtocol,
             out_dir: Path, data_key: str) -> tuple[Path, Path]:  # fmt: skip
    """Sample top-`keep` of `n` per (held-out scene, type) of ``spec`` and judge them; (per-type table,
    per-grasp results). ``data_key`` ties the result to the training data (the checkpoint's content
    is keyed too)."""
    torch.set_num_threads(1)
    ev = evaluate_model(checkpoint, list(spec.scene_ids), object_set(objects_cfg), spec.pointcloud_root, out_dir,
                        type_ids=spec.type_ids(), n=spec.n, keep=spec.keep, mode=mode, protocol=protocol, workers=1,
                        overwrite=True)  # fmt: skip
    return ev.per_type_path, ev.results_path


@task(name="report-table3")
def report_table3(per_type_paths: dict[str, Path], out_dir: Path, title: str) -> Path:
    per_method = {m: pq.read_table(p) for m, p in per_type_paths.items()}
    _, md_path = write_table3(per_method, out_dir)
    key = "".join(c if c.isalnum() else "-" for c in title.lower()).strip("-")
    create_markdown_artifact(key=f"{key}-table3", markdown=md_path.read_text(), description=title)
    create_table_artifact(key=f"{key}-per-type", table=[r for t in per_method.values() for r in t.to_pylist()])
    return md_path
