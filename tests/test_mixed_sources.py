"""A mixed object set (procedural shapes + pybullet random_urdfs meshes, like `demo_mixed`) through the
learned stages: Stage 0 -> training -> Stage I -> Stage III, ids unique across the sources.

Why: `demo_mixed` is demo's chain on two object sources at once; its 80-minute run is not CI's, so this
checks the same wiring at chain-test size (2 + 2 objects, 2 held out): a mesh source's scenes are split,
trained on, collected into D^succ, indexed and retrieved from like procedural ones.
"""

from pathlib import Path

import pyarrow.parquet as pq
import pytest
from ragrasp.config import load_profile
from ragrasp.dataset.store import list_shards
from tests.chain import run_to_stage3
from tests.test_stage_flows import OVERRIDES

pytest.importorskip("pybullet_data", reason="random_urdfs come with the pybullet dev extra")

MIXED_OBJECTS = """objects:
  scales: [0.06]
  sources:
    - {source: procedural, n_objects: 2, seed: 0, kinds: [box, capsule]}
    - {source: pybullet_random_urdfs, limit: 2}
"""


@pytest.mark.slow
def test_procedural_and_random_urdf_objects_train_and_retrieve_together(prefect_harness, tiny_profile_yaml):
    """The chain test's settings on 2 procedural + 2 random_urdfs objects (the tiny profile's single
    `objects` source replaced by two `sources`)."""
    from flows.learning import COMP_METHOD
    from ragrasp.models.sampling import parse_scene_id
    from ragrasp.retrieval.index import RetrievalIndex

    text = tiny_profile_yaml.read_text().splitlines(keepends=True)
    tiny_profile_yaml.write_text("".join(line for line in text if not line.startswith("objects:")) + MIXED_OBJECTS)
    prof = load_profile(tiny_profile_yaml, {k: v for k, v in OVERRIDES.items() if k != "objects"})

    scenes, run, s1, s3, _ = run_to_stage3(prof)
    objects = {parse_scene_id(s)[0] for s in scenes}
    assert objects == {"box_000", "capsule_001", "random_urdf_000", "random_urdf_001"}
    assert sorted(list_shards(prof.dataset_root)) == sorted(scenes)
    assert COMP_METHOD in run.checkpoints
    train = {parse_scene_id(s)[0] for s in run.train_scenes}
    held = {parse_scene_id(s)[0] for s in run.held_out}
    assert train | held == objects and not train & held
    assert set(RetrievalIndex.load(s1.index).object_ids) == train
    assert {parse_scene_id(s)[0] for s in list_shards(s1.succ_root)} == train
    rows = pq.read_table(Path(s3["table4"]).with_suffix(".parquet")).to_pylist()
    assert {r["method"] for r in rows} >= {"Base", "Base+Comp", "Base+Comp+Ret", "Base+Comp+Data+Ret"}
    assert all(r["n_objects"] == len(held) for r in rows)
