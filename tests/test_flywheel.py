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


def test_the_flywheel_runs_in_ci_but_not_in_the_demo_chain():
    """tiny (CI) exercises Stage I+ on every run; demo leaves it off (its 2-core time target; the flywheel
    was measured once, switched on, in the d430c81 run)."""
    assert load_profile("tiny").flywheel.enabled and not load_profile("demo").flywheel.enabled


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
    # the union store describes itself (published with the store, so its paths are the final ones)
    from ragrasp.dataset.validate import validate_store

    assert validate_store(data.root).n_grasps == sum(len(read_shard(data.root, s)) for s in train + held)
    assert json.loads((data.root / "meta" / "info.json").read_text())["generator"]["stage"] == "flywheel"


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


# ------------------------------------------------------------------------------------------------
# the whole round, in a flow


@pytest.mark.slow
def test_flywheel_round_in_a_flow(prefect_harness, tiny_profile_yaml):
    """Stage 0 -> training -> Stage I -> Stage I+ -> Stage III on 4 objects (2 held out): round 1 trains on
    exactly Stage 0 ∪ D^succ of the training scenes (no held-out or test object), Table 4 has finite Base₁ /
    GAI₁ rows and their paired differences, a second run is served from the cache, and the test-set reader
    adds both rows."""
    from prefect import flow
    from prefect.task_runners import ThreadPoolTaskRunner

    from flows.flywheel import round1_dir
    from flows.learning import COMP_METHOD
    from flows.testset import testset_stage
    from ragrasp.models.checkpoints import load_checkpoint
    from ragrasp.models.sampling import parse_scene_id
    from ragrasp.objects.ids import object_ids
    from ragrasp.testset.read import figures
    from tests.chain import run_to_stage3, task_runs
    from tests.test_stage_flows import OVERRIDES

    prof = load_profile(tiny_profile_yaml, {**OVERRIDES, "stage1": {"n_pred": 4, "candidates_factor": 2},
                                            "stage3": {"bootstrap": 20, "fig5": False}, "stage2": {"enabled": False},
                                            "flywheel": {"enabled": True}})  # fmt: skip

    _, run, s1, s3, flow_run_id = run_to_stage3(prof)
    out = round1_dir(prof)
    # Stage III's longest chain starts first: a round-1 training (the +Comp₁ one, submitted before round 0's
    # rows) starts before any of round 0's Stage III evaluations ends, not behind them (issue #23 item 5)
    collect0 = min(r.start_time for r in task_runs(flow_run_id, "stage1-collect"))
    round1_trains = [r for r in task_runs(flow_run_id, "train-model") if r.start_time > collect0]
    first_eval_end = min(r.end_time for r in task_runs(flow_run_id, "evaluate-samples"))
    assert len(round1_trains) == 2 and min(r.start_time for r in round1_trains) < first_eval_end
    held = {parse_scene_id(s)[0] for s in run.held_out}
    test_ids = set(object_ids(prof.test_objects))
    # D^succ: training scenes only
    succ_objects = {parse_scene_id(s)[0] for s in list_shards(s1.succ_root)}
    assert succ_objects and not succ_objects & (held | test_ids)
    # the round-1 training data = Stage 0 ∪ D^succ on the training scenes, counted from the stores themselves
    valid = lambda root, s: int(read_shard(root, s).valid_mask().sum()) if s in list_shards(root) else 0  # noqa: E731
    n0 = sum(valid(prof.dataset_root, s) for s in run.train_scenes)
    n1 = sum(valid(s1.succ_root, s) for s in run.train_scenes)
    data = s3["round1"]
    assert (data["n_stage0"], data["n_dsucc"], data["n_train"]) == (n0, n1, n0 + n1)

    def trained_on(n_train: int, data_key: str) -> None:
        """What the round-1 models actually trained on (their checkpoints' records): n_train grasps of
        round 0's training scenes, no held-out or test object, in the run folder of that data."""
        for method, folder in (("nflow", "nflow"), (COMP_METHOD, "nflow_comp")):
            ckpt = out / "models" / folder / f"data-{data_key.rsplit('-', 1)[-1][:16]}" / "checkpoint.pt"
            meta = load_checkpoint(ckpt)["data"]
            assert meta["n_train"] == n_train, method
            objects = {parse_scene_id(s)[0] for s in meta["train_scenes"]}
            assert objects and not objects & (held | test_ids), method
            assert sorted(meta["train_scenes"]) == sorted(run.train_scenes)  # round 0's split

    trained_on(n0 + n1, data["data_key"])
    # Stage I₁ ran with the round-1 +Comp model, on the training scenes only, into its own folder
    succ1 = {parse_scene_id(s)[0] for s in list_shards(out / "dsucc")}
    assert out / "dsucc" != s1.succ_root and not succ1 & (held | test_ids)
    ledger1 = pq.read_table(out / "stage1_ledger.parquet")
    assert sorted(set(ledger1.column("scene_id").to_pylist())) == sorted(run.train_scenes)
    # Table 4: Base₁ and GAI₁ with finite GSRs, and their paired differences to round 0
    t4 = {r["method"]: r for r in pq.read_table(prof.run_dir / "gai" / "table4.parquet").to_pylist()}
    assert list(t4)[-2:] == [BASE1, GAI1]
    assert len({r["n_grasps"] for r in t4.values()}) == 1  # every row, same budget
    for m in (BASE1, GAI1):
        assert t4[m]["label"] == row_labels(prof.stage3, prof.learning.n_candidates)[m]
        assert np.isfinite([t4[m]["gsr"], t4[m]["gsr_lo"], t4[m]["gsr_hi"]]).all(), t4[m]
    pairs = {p["pair"]: p for p in pq.read_table(prof.run_dir / "gai" / "table4_paired.parquet").to_pylist()}
    assert list(pairs) == ["gai_vs_base", "gai1_vs_gai", "base1_vs_base"]
    for p in pairs.values():
        assert p["n_objects"] == 2 and p["lo"] <= p["mean"] <= p["hi"], p
    assert "GAI₁" in (prof.run_dir / "gai" / "table4.md").read_text()

    # a second run is served from the cache: nothing of round 1 is rebuilt, retrained, re-collected or re-evaluated
    def round1_files() -> dict[str, int]:
        reports = ("flywheel.md", "flywheel.json", "stage1_ledger.parquet")  # uncached reports, rewritten each run
        return {str(p): p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.name not in reports}

    before = round1_files()
    run_to_stage3(prof)
    assert len(before) > 20 and round1_files() == before

    # the test-set reader evaluates Base₁ and GAI₁ on the test objects and reports GAI₁ − GAI
    @flow(task_runner=ThreadPoolTaskRunner(max_workers=2))
    def read_test_set():
        return testset_stage(prof)

    manifest = read_test_set()
    assert {BASE1, GAI1} <= set(manifest["rows"])
    for m in (BASE1, GAI1):
        assert set(pq.read_table(manifest["rows"][m]).column("object_id").to_pylist()) == test_ids
    figs = figures(prof, manifest, prof.run_dir / "test")
    assert figs["base1_gsr"] is not None and figs["gai1_gsr"] is not None and figs["gai_gsr"] is not None
    assert figs["gai1_vs_gai_ci_low"] <= figs["gai1_vs_gai_diff"] <= figs["gai1_vs_gai_ci_high"]
    assert {"paired_diff", "base_gsr", "paper_gai_gsr", "base1_vs_base_diff"} <= set(figs)

    # A 6-step flow rarely succeeds on 4 objects, so D^succ above may be empty and the union check vacuous.
    # Once more with a D^succ that is not: every training grasp of Stage 0 again, as model successes. The
    # round-1 store, data key and both round-1 models must then hold exactly twice Stage 0's training grasps.
    from flows.collect import Stage1Outputs
    from flows.flywheel import round1_models

    doubled = prof.root / "dsucc_doubled"
    for sid in run.train_scenes:
        write_shard(doubled, dataclasses.replace(read_shard(prof.dataset_root, sid), source="model"))

    @flow(task_runner=ThreadPoolTaskRunner(max_workers=2))
    def round1_on(succ_root):
        return round1_models(prof, run, Stage1Outputs(succ_root, s1.ledger, s1.index))

    r1 = round1_on(doubled)
    assert (r1.data.n_stage0, r1.data.n_dsucc, r1.data.n_train) == (n0, n0, 2 * n0) and n0 > 0
    assert r1.data.data_key != data["data_key"]  # changed data, changed training cache key and run folder
    trained_on(2 * n0, r1.data.data_key)
