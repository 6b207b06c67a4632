"""Stage I+ (the data flywheel, issue #23 item 4): the profile switch, the round-1 store Stage 0 ∪ D^succ
(`ragrasp.gai.flywheel`), the new Table 4 rows, and the whole round in a flow on a tiny profile."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ragrasp.config import load_profile
from ragrasp.dataset.fingerprint import valid_grasps_fingerprint
from ragrasp.dataset.store import list_shards, read_shard, write_shard
from ragrasp.errors import ConfigError
from ragrasp.gai.ablation import BASE, BASE1, GAI, GAI1, row_labels, write_ablation
from ragrasp.gai.flywheel import SUMMARY_NAME, union_store
from ragrasp.models.data import split_scenes
from ragrasp.sim.metrics import MEAN_COLUMNS
from ragrasp.testing.fixtures import synthetic_fixture


# ------------------------------------------------------------------------------------------------
# the profile switch


def test_flywheel_is_off_by_default_and_left_out_of_the_profile_hash(tiny_profile_yaml):
    prof = load_profile(tiny_profile_yaml)
    assert prof.flywheel.enabled is False and "flywheel" not in prof.hash_payload()
    on = load_profile(tiny_profile_yaml, {"flywheel": {"enabled": True}})
    assert on.flywheel.enabled and on.hash_payload()["flywheel"] == {"enabled": True}
    assert on.version_hash() != prof.version_hash()
    # the switch is not a Stage I setting: round 0's collection tasks see the same config either way
    assert on.stage1 == prof.stage1 and on.stage3 == prof.stage3 and on.learning == prof.learning


def test_demo_turns_the_flywheel_on():
    assert load_profile("demo").flywheel.enabled


@pytest.mark.parametrize("section, words", [
    ({"flywheel": {"enable": True}}, ["flywheel", "enable", "enabled"]),  # a misspelt key fails, naming the allowed one
    ({"flywheel": {"enabled": "sometimes"}}, ["flywheel.enabled"]),
    ({"flywheel": True}, ["flywheel"]),
    ({"flywheel": {"enabled": True}, "stage1": {"enabled": False}}, ["flywheel.enabled needs stage1.enabled"]),
    ({"flywheel": {"enabled": True}, "completion": {"enabled": False}}, ["completion.enabled"]),
    ({"flywheel": {"enabled": True}, "learning": {"methods": ["diffusion"]}}, ["'nflow' in learning.methods"]),
])  # fmt: skip
def test_bad_flywheel_sections_fail_at_load(tiny_profile_yaml, section, words):
    with pytest.raises(ConfigError) as e:
        load_profile(tiny_profile_yaml, section)
    msg = str(e.value)
    assert len(msg.splitlines()) == 1, msg
    for w in words:
        assert w in msg, (w, msg)


# ------------------------------------------------------------------------------------------------
# the round-1 store


@pytest.fixture
def stores(tmp_path):
    """A synthetic Stage 0 store (4 objects, split 2 / 2) and a D^succ of its training scenes: each
    training scene's first type-1 grasps re-labelled as model successes (source ``model``)."""
    stage0, views = tmp_path / "stage0", tmp_path / "views"
    synthetic_fixture(stage0, views, n_objects=4, grasps_per_type=4)
    train, held = split_scenes(stage0, 0.5, 0)
    assert len(train) == 2 and len(held) == 2
    succ = tmp_path / "dsucc"
    for k, sid in enumerate(train):
        s = read_shard(stage0, sid)
        idx = np.flatnonzero(s.type_id == 1)[: k + 1]  # 1 and 2 successes: a miscount shows
        write_shard(succ, dataclasses.replace(s, pregrasp=s.pregrasp[idx], grasp=s.grasp[idx], squeeze=s.squeeze[idx],
                                              type_id=s.type_id[idx], record_id=np.array([f"m{i}" for i in idx]),
                                              source="model", evaluated=True, success=True, source_success=-1,
                                              fail_stage="", metrics={}, attrs={}))  # fmt: skip
    return stage0, succ, train, held


def test_union_store_is_stage0_plus_dsucc_on_training_scenes_only(tmp_path, stores):
    stage0, succ, train, held = stores
    data = union_store(stage0, succ, train, held, tmp_path / "round1")
    assert sorted(list_shards(data.root)) == sorted(train + held)
    assert data.train_scenes == tuple(sorted(train)) and data.val_scenes == tuple(sorted(held))
    n0 = sum(int(read_shard(stage0, s).valid_mask().sum()) for s in train)
    assert (data.n_stage0, data.n_dsucc, data.n_train) == (n0, 3, n0 + 3)
    for sid in train:  # Stage 0's grasps first, then D^succ's, bit-exact
        merged, base, extra = read_shard(data.root, sid), read_shard(stage0, sid), read_shard(succ, sid)
        assert len(merged) == len(base) + len(extra) and merged.valid_mask().all()
        np.testing.assert_array_equal(merged.grasp, np.concatenate([base.grasp, extra.grasp]))
        assert list(merged.source) == list(base.source) + ["model"] * len(extra)
    for sid in held:  # the validation shards are Stage 0's, untouched: no model grasp on a held-out object
        assert valid_grasps_fingerprint(data.root, [sid]) == valid_grasps_fingerprint(stage0, [sid])
        assert set(read_shard(data.root, sid).source) == {"synth"}
    # the data key is the learning stage's formula over the union; it differs from Stage 0's
    assert data.data_key.endswith(valid_grasps_fingerprint(data.root, train))
    assert valid_grasps_fingerprint(data.root, train) != valid_grasps_fingerprint(stage0, train)
    summary = json.loads((data.root / SUMMARY_NAME).read_text())
    assert summary["n_dsucc"] == 3 and sum(r["dsucc"] for r in summary["scenes"]) == 3


def test_union_store_refuses_a_dsucc_with_a_held_out_scene(tmp_path, stores):
    stage0, succ, train, held = stores
    write_shard(succ, dataclasses.replace(read_shard(stage0, held[0]), source="model"))
    with pytest.raises(ValueError, match="outside the training split"):
        union_store(stage0, succ, train, held, tmp_path / "round1")
    assert not (tmp_path / "round1").exists()  # refused before any write
    with pytest.raises(ValueError, match="both training and held-out"):
        union_store(stage0, succ, train, [*held, train[0]], tmp_path / "round1")


# ------------------------------------------------------------------------------------------------
# Table 4's round-1 rows


def _results(gsr_by_object: dict[str, float], n: int = 20) -> pa.Table:
    """A per-grasp results table (the evaluator's columns Table 4 reads) with given per-object GSRs."""
    rng = np.random.default_rng(0)
    rows = []
    for obj, rate in gsr_by_object.items():
        for k in range(n):
            rows.append({"scene_id": f"{obj}/scale060", "object_id": obj, "scale": 0.06, "type_id": 1 + k % 2,
                         "success": k < round(rate * n), "fail_stage": None, "grasp": rng.normal(size=29).tolist(),
                         **{c: 0.01 for c in MEAN_COLUMNS}})  # fmt: skip
    return pa.Table.from_pylist(rows)


def test_table4_names_the_round1_rows_and_pairs_them_with_round0(tmp_path):
    from ragrasp.gai.config import Stage3Config

    objs = lambda *r: dict(zip(("a", "b", "c"), r))  # noqa: E731
    results = {BASE: _results(objs(0.1, 0.2, 0.0)), GAI: _results(objs(0.2, 0.2, 0.1)),
               BASE1: _results(objs(0.3, 0.2, 0.1)), GAI1: _results(objs(0.5, 0.4, 0.3))}  # fmt: skip
    cfg = Stage3Config(n_retr=3, bootstrap=50)
    labels = row_labels(cfg, 100)
    assert labels[BASE1].startswith("Base₁ (") and labels[GAI1].startswith("GAI₁ (3 retrieved + jittered fill")
    out = write_ablation(results, tmp_path, n_boot=50, labels=labels)
    assert set(out["round1_paired"]) == {"gai1_vs_gai", "base1_vs_base"}
    assert out["round1_paired"]["gai1_vs_gai"]["mean"] == pytest.approx(100 * (0.3 + 0.2 + 0.2) / 3)
    assert out["round1_paired"]["base1_vs_base"]["mean"] == pytest.approx(100 * (0.2 + 0.0 + 0.1) / 3)
    paired = pq.read_table(tmp_path / "table4_paired.parquet").to_pylist()
    assert [p["pair"] for p in paired] == ["gai_vs_base", "gai1_vs_gai", "base1_vs_base"]  # the headline stays first
    md = (tmp_path / "table4.md").read_text()
    assert f"{labels[GAI1]} − {labels[GAI]}" in md and f"{labels[BASE1]} − Base" in md
    # without round-1 rows nothing changes but the pair column
    plain = write_ablation({BASE: results[BASE], GAI: results[GAI]}, tmp_path / "plain", n_boot=50, labels=labels)
    assert plain["round1_paired"] == {} and "₁" not in (tmp_path / "plain" / "table4.md").read_text()
