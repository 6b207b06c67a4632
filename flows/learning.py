"""Flow `train-models`: train the profile's models on its dataset, judge them on held-out objects.

    python -m flows.learning --profile tiny
"""

from __future__ import annotations

import argparse
from pathlib import Path

from prefect import flow
from prefect.task_runners import ProcessPoolTaskRunner

from flows.perception import submit_views
from ragrasp.config import Profile, load_profile
from ragrasp.dataset.store import list_shards
from ragrasp.models.training import TrainConfig
from tasks.common import with_storage
from tasks.learning import evaluate, report_table3, split, train


def learning_stage(prof: Profile) -> Path | None:
    """Split by object, train every method (in parallel), evaluate each, write the Table-3 report."""
    cfg = prof.learning
    configs = {m: TrainConfig.preset_config(cfg.preset, **{**cfg.train_overrides, "model": {
        **cfg.train_overrides.get("model", {}), "kind": m}}) for m in cfg.methods}  # fmt: skip
    base = next(iter(configs.values()))
    train_scenes, held_out, types, data_key = split(prof.dataset_root, base.held_out_fraction, base.split_seed)
    if not train_scenes or not held_out or not types:
        print(f"learning: skipped (train scenes {len(train_scenes)}, held-out {len(held_out)}, types {types})")
        return None
    out = prof.run_dir / "models"
    ckpts = {m: with_storage(train, prof.root).submit(c, data_key, prof.dataset_root, prof.pointcloud_root, out / m,
                                                      train_scenes, held_out)  # fmt: skip
             for m, c in configs.items()}
    evals = {m: with_storage(evaluate, prof.root).submit(f, data_key, held_out, types, prof.objects,
                                                         prof.pointcloud_root, out / m / "eval", cfg.n_candidates,
                                                         cfg.keep, cfg.mode, prof.evaluation.protocol)  # fmt: skip
             for m, f in ckpts.items()}
    return report_table3({m: f.result() for m, f in evals.items()}, out, f"{prof.name} models")


@flow(name="train-models", task_runner=ProcessPoolTaskRunner(max_workers=2), log_prints=True)
def train_models(profile: str = "tiny") -> str | None:
    prof = load_profile(profile)
    [f.result() for f in submit_views(prof, list_shards(prof.dataset_root))]
    md = learning_stage(prof)
    if md:
        print(md.read_text())
    return str(md) if md else None


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="Train and evaluate the profile's grasp models")
    ap.add_argument("--profile", default="tiny")
    train_models(ap.parse_args().profile)
