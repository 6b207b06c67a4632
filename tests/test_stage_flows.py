"""Stage 0 and learning-core wiring: tasks through `.fn`, then both stages in one flow run."""

import pyarrow.parquet as pq
import pytest
from prefect import flow
from prefect.task_runners import ThreadPoolTaskRunner

from ragrasp.config import load_profile
from ragrasp.dataset.store import list_shards, read_shard
from ragrasp.synthesis.yield_report import yield_markdown, yield_rows
from tasks.objects import build_objects
from tasks.synthesis import manifest, synthesize

OVERRIDES = {
    "objects": {"n_objects": 3, "kinds": ["box", "capsule", "cylinder"], "scales": [0.06]},
    "synthesis": {"types": [6, 9, 11], "n_inits": 2},
    "learning": {"preset": "tiny", "methods": ["nflow"], "n_candidates": 8, "keep": 2,
                 "train_overrides": {"max_iter": 6, "val_every": 3, "ckpt_every": 3, "held_out_fraction": 0.34}},
}


@pytest.fixture
def stage_profile(tiny_profile_yaml):
    return load_profile(tiny_profile_yaml, OVERRIDES)


def test_synthesize_task_writes_a_synth_shard_and_yield(stage_profile):
    prof = stage_profile
    _, scenes = build_objects.fn(prof.objects, prof.run_dir / "m.parquet")
    y = synthesize.fn(prof.objects, scenes[0], prof.synthesis, prof.evaluation.protocol, prof.dataset_root)
    assert y.scene_id == scenes[0] and set(y.attempts) == {6, 9, 11}
    shard = read_shard(prof.dataset_root, scenes[0])
    assert len(shard) == y.validated_total and (shard.source == "synth").all()
    assert len(shard) + len(shard.rejected) == sum(y.attempts.values())  # every attempt accounted for
    if len(shard):
        assert shard.success.all()  # only validated grasps are stored
    rows = yield_rows([y])
    assert [r["type_id"] for r in rows] == [6, 9, 11] and all(r["attempts"] == 2 for r in rows)
    assert "validated" in yield_markdown("t", [y])
    table = pq.read_table(manifest.fn(prof.dataset_root))
    assert set(table.column("type_id").to_pylist()) == {6, 9, 11}


@pytest.mark.slow
def test_stage0_then_learning_in_one_flow(prefect_harness, stage_profile):
    from flows.learning import learning_stage
    from flows.perception import submit_views
    from flows.stage0 import synthesis_stage

    prof = stage_profile

    @flow(task_runner=ThreadPoolTaskRunner(max_workers=2))
    def stages():
        _, scenes = build_objects(prof.objects, prof.run_dir / "m.parquet")
        [f.result() for f in submit_views(prof, scenes)]
        summary = synthesis_stage(prof, scenes)
        return summary, learning_stage(prof)

    summary, table = stages()
    assert summary["scenes"] == 3 and len(list_shards(prof.dataset_root)) == 3
    assert summary["validated"] > 0, "stage 0 validated no grasp on 3 simple objects"
    assert table is not None, "the object split left no typed training grasps (seeded: should not happen)"
    text = table.read_text()
    assert "nflow" in text and "Avg. Success" in text
    assert len(list((prof.run_dir / "models" / "nflow").glob("data-*/checkpoint.pt"))) == 1  # keyed on the data
