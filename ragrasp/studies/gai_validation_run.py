"""A validation *run* for Stage III settings: the parent profile's training objects only, split again.

Why: the in-run validation split of `ragrasp.studies.gai_tune` reuses the finished run's flow and D^succ,
which were trained on (and collected from) the validation objects themselves, so random latents fit
those objects unusually well and every retrieval setting looks worse there than it is on unseen
objects. A validation run removes that bias at the price of a second pipeline run: it is the
parent's profile with the parent's held-out objects *excluded* (`objects.exclude`), so the parent's
own split rule holds out a part of the parent's training objects, and the validation run's flow,
completion network, D^succ and retrieval index never see that part -- the situation of the parent's
held-out objects, without reading any of them.

    python -m ragrasp.studies.gai_validation_run --profile demo     # writes storage/profiles/demo_val.yaml
    python -m flows.full_pipeline --profile storage/profiles/demo_val.yaml      # the validation run
    python -m ragrasp.studies.gai_tune --profile storage/profiles/demo_val.yaml --unseen --settings 10:jitter:0.25 30 100

The validation profile trains only what Stage III needs (nflow and +Comp nflow; no diffusion, no
Fig. 5, no Stage II); everything else -- object source, views, Stage 0, schedule, budget, seeds -- is
the parent's, so a setting is chosen under the parent's conditions.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from ragrasp.atomic import write_text

__all__ = ["parent_held_out_objects", "validation_profile"]


def parent_held_out_objects(prof) -> list[str]:
    """The object ids the parent profile's training split holds out.

    Computed from the object set (not from the dataset's shards, which may still be being written)
    with the same function and arguments as the training stage (`split_scenes` with the first
    method's ``held_out_fraction`` / ``split_seed``); that equals the training stage's split whenever
    every object has Stage 0 shards, which Stage 0 writes for every scene (valid grasps or none)."""
    from ragrasp.models.data import split_scenes
    from ragrasp.models.train_config import TrainConfig
    from ragrasp.objects.asset import scene_id
    from ragrasp.objects.library import raw_objects
    from ragrasp.objects.normalize import RawObject

    cfg = prof.learning
    train = TrainConfig.from_overrides(cfg.preset, cfg.train_overrides, cfg.methods[0])
    objects = [o.object_id for o in raw_objects(prof.objects) if isinstance(o, RawObject)]
    scenes = [scene_id(o, s) for o in objects for s in prof.objects.scales]
    _, held = split_scenes(prof.dataset_root, train.held_out_fraction, train.split_seed, scene_ids=scenes)
    return sorted({s.split("/")[0] for s in held})


def validation_profile(prof) -> dict:
    """The validation run's profile (a plain dict, YAML-ready) for the finished or planned ``prof``."""
    data = prof.model_dump(mode="json")
    held = parent_held_out_objects(prof)
    objects = {k: v for k, v in data["objects"].items() if k != "decomposition_cache"}  # follows storage_root
    objects["exclude"] = sorted(set(objects.get("exclude", [])) | set(held))
    data.update(name=f"{prof.name}_val", objects=objects)
    data["learning"]["methods"] = ["nflow"]
    data["stage3"]["fig5"] = False
    data["stage2"]["enabled"] = False
    return data


def main(argv: list[str] | None = None) -> int:
    from ragrasp.config import load_profile

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="demo", help="the parent profile (name or YAML path)")
    ap.add_argument("--out", default=None, help="where to write the YAML (default <storage_root>/profiles/<name>_val.yaml)")
    a = ap.parse_args(argv)
    prof = load_profile(a.profile)
    data = validation_profile(prof)
    out = Path(a.out) if a.out else prof.root / "profiles" / f"{data['name']}.yaml"
    header = (f"# {data['name']}: validation run of profile {prof.name!r} (ragrasp.studies.gai_validation_run): its training\n"
              f"# objects only ({len(data['objects']['exclude'])} held-out objects excluded); Stage III settings are\n"
              "# compared on this run's own held-out objects, which none of its models has seen.\n")  # fmt: skip
    write_text(header + yaml.safe_dump(data, sort_keys=False), out)
    print(f"wrote {out} (excluded {len(data['objects']['exclude'])} objects: {data['objects']['exclude']})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
