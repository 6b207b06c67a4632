"""Stage 0 to Stage II wiring: tasks through `.fn`, then the whole chain in one flow run."""

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from prefect import flow
from prefect.task_runners import ThreadPoolTaskRunner

from ragrasp.config import load_profile
from ragrasp.dataset.store import list_shards, read_shard
from ragrasp.synthesis.synthesizer import STAGES
from ragrasp.synthesis.yield_report import yield_markdown, yield_rows
from tasks.objects import build_objects
from tasks.synthesis import manifest, synthesize

OVERRIDES = {
    # four objects, two held out (capsule, cylinder): with one held-out object every bootstrap interval is
    # NaN and the CE-only classifier's plan equals DAS's head 2 by accident, so checks of either are vacuous
    "objects": {"n_objects": 4, "kinds": ["box", "capsule", "cylinder", "sphere"], "scales": [0.06]},
    "synthesis": {"types": [6, 9, 11], "n_inits": 2},
    "learning": {"preset": "tiny", "methods": ["nflow"], "n_candidates": 8, "keep": 2,
                 "train_overrides": {"max_iter": 6, "val_every": 3, "ckpt_every": 3, "held_out_fraction": 0.5}},
    "completion": {"steps": 8, "batch_size": 4, "n_partial": 64, "net": {"n_coarse": 32, "feat_dim": 64}},
    "stage1": {"n_pred": 2, "candidates_factor": 2},
    "stage3": {"bootstrap": 20},
    "stage2": {"taus": [0.5, 1.0, 1.1], "selector": {"max_iter": 20, "val_fraction": 0.0, "hidden": 16, "head_hidden": 8,
                                                    "batch_size": 8, "ckpt_every": 10, "val_every": 10}},
    "test_objects": {"source": "procedural", "n_objects": 2, "seed": 1, "kinds": ["box", "capsule"], "scales": [0.06],
                     "id_prefix": "test_s1_"},
}


@pytest.fixture
def stage_profile(tiny_profile_yaml):
    return load_profile(tiny_profile_yaml, OVERRIDES)


def test_synthesize_task_writes_a_synth_shard_and_yield(stage_profile):
    prof = stage_profile
    _, scenes = build_objects.fn(prof.objects, prof.run_dir / "m.parquet")
    y = synthesize.fn(objects_cfg=prof.objects, scene_id=scenes[0], cfg=prof.synthesis, protocol=prof.evaluation.protocol,
                      dataset_root=prof.dataset_root)  # fmt: skip
    assert y.scene_id == scenes[0] and set(y.attempts) == {6, 9, 11}
    shard = read_shard(prof.dataset_root, scenes[0])
    assert len(shard) == y.validated_total and (shard.source == "synth").all()
    assert len(shard) + len(shard.rejected) == sum(y.attempts.values())  # every attempt accounted for
    # this seeded case validates grasps (2 Palmar Pinch when written): an empty shard would make the
    # checks below vacuous, so it is a failure, not a skip
    assert len(shard) > 0, y
    assert shard.success.all()  # only validated grasps are stored
    ids, counts = np.unique(shard.type_id, return_counts=True)
    assert dict(zip(ids.tolist(), counts.tolist())) == {t: n for t, n in y.validated.items() if n}
    rows = yield_rows([y])
    assert [r["type_id"] for r in rows] == [6, 9, 11] and all(r["attempts"] == 2 for r in rows)
    for r in rows:  # a funnel: each stage passes at most what the previous one did; the last is `validated`
        funnel = [r["attempts"]] + [r[f"passed_{stage}"] for stage in STAGES]
        assert funnel == sorted(funnel, reverse=True) and funnel[-1] == r["validated"] == y.validated.get(r["type_id"], 0)
    md = yield_markdown("t", [y])
    for r in rows:
        cells = [f"{r['type_id']} {r['type_name']}", r["attempts"], *(r[f"passed_{s}"] for s in STAGES), r["scenes_with_type"]]
        assert "| " + " | ".join(map(str, cells)) + " |" in md
    assert f"1 scenes, 1 with >= 1 validated grasp, {len(shard)} validated grasps" in md
    table = pq.read_table(manifest.fn(prof.dataset_root, "stage0", prof.synthesis, prof.name))
    assert set(table.column("type_id").to_pylist()) == {6, 9, 11}
    # the Stage 0 store describes itself: the validator passes, the generator names the stage and its config
    import json

    from ragrasp.dataset.validate import validate_store

    info = json.loads((prof.dataset_root / "meta" / "info.json").read_text())
    assert info["generator"]["stage"] == "stage0" and info["generator"]["config"]["seed"] == prof.synthesis.seed
    assert validate_store(prof.dataset_root).n_grasps == len(shard)


@pytest.mark.slow
def test_stage0_to_stage3_in_one_flow_without_leakage(prefect_harness, stage_profile):
    """The whole RAGrasp chain on 4 objects (2 held out), then the leakage guards: no held-out object in D^succ,
    the retrieval index, the completion training scenes or the Stage I ledger (the statistics Stage II
    reads), held-out verdicts never land in a store retrieval reads, and a second run of the chain is
    served from the cache (no sampling task re-runs: evaluation does not touch the sample stores)."""
    import json

    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import TaskRunFilter, TaskRunFilterName
    from prefect.context import get_run_context

    from flows.das import stage2_stage
    from flows.gai import stage1_stage, stage3_stage
    from flows.learning import COMP_METHOD, finish_learning, start_learning
    from flows.perception import submit_views
    from flows.stage0 import synthesis_stage
    from ragrasp.gai.collect import read_ledger
    from ragrasp.models.sampling import parse_scene_id
    from ragrasp.retrieval.index import RetrievalIndex

    prof = stage_profile

    @flow(task_runner=ThreadPoolTaskRunner(max_workers=2))
    def stages():
        _, scenes = build_objects(prof.objects, prof.run_dir / "m.parquet")
        views = submit_views(prof, scenes)
        [f.result() for f in views]
        summary = synthesis_stage(prof, scenes)
        run = start_learning(prof, views)  # the full pipeline's order: Stage I next to Table 3's evaluations
        pending = set(run.evaluations) if not run.results else set()
        s1 = stage1_stage(prof, run)
        finish_learning(prof, run)
        s3 = stage3_stage(prof, run, s1)
        s2 = stage2_stage(prof, run, s1, Path(s3["results"]["Base+Comp+Data+Ret"]))
        return summary, run, s1, s3, s2, get_run_context().flow_run.id, pending

    summary, run, s1, s3, s2, flow_run_id, pending = stages()
    # training's clouds are a visible upstream: every train task waited on the render-views runs
    with get_client(sync_client=True) as client:
        trains = client.read_task_runs(task_run_filter=TaskRunFilter(name=TaskRunFilterName(like_="train-model")))
        renders = client.read_task_runs(task_run_filter=TaskRunFilter(name=TaskRunFilterName(like_="render-views")))
        evals = client.read_task_runs(task_run_filter=TaskRunFilter(name=TaskRunFilterName(like_="evaluate-model")))
        collects = client.read_task_runs(task_run_filter=TaskRunFilter(name=TaskRunFilterName(like_="stage1-collect")))
    # start_learning hands back the checkpoints with every held-out evaluation still to collect, and
    # Stage I starts while the last of them (the +Comp model's, submitted last) still runs (issue #23 item 5)
    assert pending == {"nflow", COMP_METHOD}
    last_eval_end = max(e.end_time for e in evals if e.flow_run_id == flow_run_id)
    first_collect = min(c.start_time for c in collects if c.flow_run_id == flow_run_id)
    assert first_collect < last_eval_end, (first_collect, last_eval_end)
    render_ids = {r.id for r in renders if r.flow_run_id == flow_run_id}
    mine = [t for t in trains if t.flow_run_id == flow_run_id]
    assert len(mine) == 2  # nflow and the +Comp nflow
    for t in mine:
        waited = {i.id for i in t.task_inputs.get("wait_for", [])}
        assert waited and waited <= render_ids, (t.name, t.task_inputs)
    assert summary["scenes"] == 4 and len(list_shards(prof.dataset_root)) == 4
    assert summary["validated"] > 0, "stage 0 validated no grasp on 4 simple objects"
    assert run is not None, "the object split left no typed training grasps (seeded: should not happen)"
    assert set(run.checkpoints) == {"nflow", COMP_METHOD}
    assert run.checkpoints["nflow"].parent.name.startswith("data-")  # run folders keyed on the data
    table3 = pq.read_table(run.table3.with_suffix(".parquet")).to_pylist()
    assert [r["method"] for r in table3] == ["nflow", COMP_METHOD, COMP_METHOD + "+GAI"]
    held = {parse_scene_id(s)[0] for s in run.held_out}
    train = {parse_scene_id(s)[0] for s in run.train_scenes}
    assert len(held) == 2 and train and not held & train

    # leakage guards
    succ_objects = {parse_scene_id(s)[0] for s in list_shards(s1.succ_root)}
    assert succ_objects == train, "D^succ must hold every training scene and nothing else"
    assert not held & set(RetrievalIndex.load(s1.index).object_ids)
    comp = json.loads((run.completion.parent / "completion_scenes.json").read_text())["scene_ids"]
    assert sorted(comp) == sorted(run.train_scenes)
    ledger = read_ledger(s1.succ_root)
    assert not held & set(ledger.column("object_id").to_pylist())
    assert sorted(ledger.column("object_id").to_pylist()) == sorted(parse_scene_id(s)[0] for s in run.train_scenes
                                                                     for _ in run.types)  # fmt: skip
    # the ledger's denominators are every evaluated attempt; numerators match the stored successes
    for r in ledger.to_pylist():
        shard = read_shard(s1.succ_root, r["scene_id"])
        assert r["n_evaluated"] == r["n_generated"] == prof.stage1.n_pred
        assert r["n_success"] == int((shard.type_id == r["type_id"]).sum())
        assert shard.success.all() and set(shard.source) <= {"model"}  # successes only
        assert len(shard) + len(shard.rejected) == prof.stage1.n_pred * len(run.types)

    # the dataset manifest over D^succ counts the evaluator failures too: its rates are the ledger's
    from ragrasp.dataset.manifest import build_manifest

    scenes = {(r["scene_id"], r["type_id"]): r for r in build_manifest(s1.succ_root, write=False).scenes.to_pylist()}
    for r in ledger.to_pylist():
        m = scenes.get((r["scene_id"], r["type_id"]))
        if m is not None:
            assert m["success_rate"] == pytest.approx(r["n_success"] / r["n_evaluated"])

    # Table 4: four rows, same candidate budget; verdicts were written to the samples stores only
    t4 = {r["method"]: r for r in pq.read_table(prof.run_dir / "gai" / "table4.parquet").to_pylist()}
    assert list(t4) == ["Base", "Base+Comp", "Base+Comp+Ret", "Base+Comp+Data+Ret"]
    n_rows = {m: r["n_grasps"] for m, r in t4.items()}
    assert len(set(n_rows.values())) == 1 and n_rows["Base"] == len(run.held_out) * len(run.types) * prof.learning.keep
    for m, r in t4.items():  # two held-out objects: every object-bootstrap interval is finite and brackets its GSR
        assert np.isfinite([r["gsr_lo"], r["gsr_hi"]]).all(), (m, r)
        assert 0.0 <= r["gsr_lo"] <= r["gsr"] <= r["gsr_hi"] <= 100.0, (m, r)
    gai_store = prof.run_dir / "gai" / "samples_gai"
    assert sorted(list_shards(gai_store)) == sorted(run.held_out)
    assert not any(read_shard(gai_store, s).evaluated.any() for s in run.held_out)  # verdicts live in results only
    assert {parse_scene_id(s)[0] for s in list_shards(s1.succ_root)} == train  # unchanged by Stage III
    # each retrieval row's share of retrieved candidates is exactly what its bank holds: per (held-out scene, type)
    # min(n_retr, candidates, valid grasps of the type over the indexed training scenes). Stage 0's bank is never empty
    # here, so that row checks the rule; D^succ often is on 4 objects (a 6-step flow rarely succeeds), and then its row
    # must retrieve nothing -- retrieving from the wrong bank (e.g. Stage 0's) fails either way
    from collections import Counter

    fractions = s3["retrieved_fraction"]
    indexed = RetrievalIndex.load(s1.index).scene_ids

    def expected_fraction(bank_root: Path) -> float:
        have = Counter(int(t) for s in indexed if s in set(list_shards(bank_root))
                       for t in (lambda sh: sh.type_id[sh.valid_mask()])(read_shard(bank_root, s)))  # fmt: skip
        n = prof.learning.n_candidates
        return sum(min(prof.stage3.n_retr, n, have[t]) for t in run.types) / (len(run.types) * n)

    assert fractions["Base+Comp+Ret"] > 0.0 and fractions["Base+Comp+Ret"] == pytest.approx(expected_fraction(prof.dataset_root))
    assert fractions["Base+Comp+Data+Ret"] == pytest.approx(expected_fraction(s1.succ_root))
    assert s3.get("fig5") and (prof.run_dir / "gai" / "fig5" / "fig5.png").stat().st_size > 1000

    # Stage II: every selector sampled under the same budget; tau = 1.1 is exactly the DAS net's own head 2 (not
    # the CE-only "single" classifier, a different network): its plan, built by hand from head 2's argmax, is the
    # das_tau1.1 plan, and that plan's sampled results are the das_tau1.1 row
    t2 = {r["method"]: r for r in pq.read_table(prof.run_dir / "das" / "table2.parquet").to_pylist()}
    assert set(t2) == {"single", "random", "oracle", "das_tau0.5", "das_tau1", "das_tau1.1", "das_tau1_float32"}
    assert len({r["n_grasps"] for r in t2.values()}) == 1
    from ragrasp.das import SingleLabelSelector, load_selector
    from ragrasp.das.tables import table2
    from ragrasp.stage2.plans import plan_hash, plan_of
    from tasks.das import _selector_inputs, type_plans_task

    das_net = load_selector(prof.run_dir / "das" / "das" / "checkpoint.pt")
    feats, s_retr, _ = _selector_inputs(das_net, run.checkpoints[COMP_METHOD], s1.index, s1.ledger, run.held_out,
                                        prof.pointcloud_root)  # fmt: skip
    head2 = plan_of(SingleLabelSelector(das_net), feats, s_retr, run.held_out, prof.learning.keep, prof.stage2.seed)
    plans = type_plans_task.fn(prof.run_dir / "das" / "das" / "checkpoint.pt", prof.run_dir / "das" / "single" /
                               "checkpoint.pt", comp_ckpt=run.checkpoints[COMP_METHOD], index_dir=s1.index,
                               ledger_path=s1.ledger, oracle_results=Path(s3["results"]["Base+Comp+Data+Ret"]),
                               test_scenes=run.held_out, pointcloud_root=prof.pointcloud_root, cfg=prof.stage2,
                               keep=prof.learning.keep)  # fmt: skip
    assert plans["das_tau1.1"] == head2
    row = table2({"h": pq.read_table(prof.run_dir / "das" / "results" / f"{plan_hash(head2)}.parquet")},
                 n_boot=prof.stage3.bootstrap, seed=prof.stage2.seed).to_pylist()[0]  # fmt: skip
    assert row["gsr"] == t2["das_tau1.1"]["gsr"] and row["d"] == t2["das_tau1.1"]["d"]
    assert s2["distinct_plans"] < len(t2)  # identical plans were sampled once
    assert (prof.run_dir / "das" / "fig6.png").stat().st_size > 1000
    tau_md = (prof.run_dir / "das" / "tau_diagnostics.md").read_text()  # why the τ rows look as they do
    assert "largest logit" in tau_md and "At τ = 1.0" in tau_md

    # the test set (ragrasp.testset.read): read on the finished run, every row and selector on the test scenes only, and
    # no test object among the inputs of anything the run trained, retrieved from, validated or chose on
    from flows.testset import testset_stage
    from ragrasp.testset.read import append_ledger, figures
    from ragrasp.gai.ablation import PAPER_GAI
    from ragrasp.objects.ids import object_ids

    test_ids = set(object_ids(prof.test_objects))

    @flow(task_runner=ThreadPoolTaskRunner(max_workers=2))
    def read_test_set():
        return testset_stage(prof)

    manifest = read_test_set()
    assert set(manifest["rows"]) == {"Base", "Base+Comp", "Base+Comp+Ret", "Base+Comp+Data+Ret", PAPER_GAI}
    assert set(manifest["selectors"]) >= {"single", "random"} and "oracle" not in manifest["selectors"]
    for path in [*manifest["rows"].values(), *manifest["selectors"].values()]:
        assert set(pq.read_table(path).column("object_id").to_pylist()) == test_ids, path
    run_inputs = {
        "Stage 0 dataset (training + held-out)": {parse_scene_id(s)[0] for s in list_shards(prof.dataset_root)},
        "completion training": {parse_scene_id(s)[0] for s in comp},
        "D^succ (GAI retrieval bank)": {parse_scene_id(s)[0] for s in list_shards(s1.succ_root)},
        "retrieval index": set(RetrievalIndex.load(s1.index).object_ids),
        "Stage I ledger (selector training, DAS validation split)": set(ledger.column("object_id").to_pylist()),
        "the run's object set (validation runs, Stage III tuning)": set(object_ids(prof.objects)),
    }
    for what, ids in run_inputs.items():
        assert ids and not ids & test_ids, what
    figs = figures(prof, manifest, prof.run_dir / "test")
    assert figs["n_test_objects"] == 2 and figs["paper_gai_gsr"] is not None
    assert figs["paired_ci_low"] <= figs["paired_diff"] <= figs["paired_ci_high"]
    assert {"gai_vs_comp_ci_low", "gai_vs_gt_ret_ci_low"} <= set(figs) and "single" in figs["selectors"]
    entry = {"test_set_hash": "h", "figures": figs}
    assert [append_ledger(prof.root / "ledger.jsonl", entry) for _ in range(2)] == [1, 2]

    # a resumed run is served from the cache: no Stage III / Fig. 5 / Stage II store is sampled or evaluated again
    # (evaluation used to write verdicts into the sample stores, which made every sampling record stale). Checked on
    # the files themselves: a re-sampled store or a re-run evaluation rewrites them.
    def sampled_files() -> dict[str, int]:
        files = [p for d in ("gai", "das") for p in (prof.run_dir / d).rglob("*") if p.is_file()
                 and ("samples" in p.relative_to(prof.run_dir).parts[1] or p.name.startswith("results")
                      or p.parent.name == "results")]  # fmt: skip
        return {str(p): p.stat().st_mtime_ns for p in files}

    before = sampled_files()
    stages()
    assert len(before) > 20 and sampled_files() == before

    # Stage I's parallel benchmark re-collects the run's own Stage I: same ledger and grasps on 1 and 2 workers
    from ragrasp.bench.stage1 import measure

    bench = measure(prof, 2)
    assert bench["scenes"] == 2 and bench["grasps"] == 2 * prof.stage1.n_pred * len(run.types)
    assert bench["identical"] and bench["matches_run"], bench
    assert bench["seconds_1"] > 0 and bench["seconds_2"] > 0

    # Stage III settings are chosen on a validation split of training objects, never on held-out ones
    from ragrasp.studies.gai_tune import RetrievalSetting, TunedRun, run_validation

    tuned = TunedRun(prof, workers=1)
    setting = RetrievalSetting(1, "jitter", 0.2)
    val = {r["method"]: r for r in run_validation(tuned, [setting], 0.5, 0, prof.run_dir / "gai" / "tune").to_pylist()}
    assert set(val) == {"comp_random", setting.name}
    assert val["comp_random"]["n_grasps"] == val[setting.name]["n_grasps"] > 0
    val_samples = prof.run_dir / "gai" / "tune" / setting.name / "samples"
    assert {parse_scene_id(s)[0] for s in list_shards(val_samples)} <= train  # validation scenes are training scenes

    # a validation run (ragrasp.studies.gai_validation_run) is this profile minus exactly this run's held-out objects; its
    # own split then holds out training objects only, and --unseen compares settings on those
    import yaml

    from ragrasp.studies.gai_tune import best_setting, run_unseen
    from ragrasp.studies.gai_validation_run import parent_held_out_objects, validation_profile
    from ragrasp.objects.library import build_object_set

    assert parent_held_out_objects(prof) == sorted(held)  # computed from the object set = the training stage's split
    vdata = validation_profile(prof)
    assert vdata["name"] == f"{prof.name}_val" and vdata["objects"]["exclude"] == sorted(held)
    assert vdata["stage2"]["enabled"] is False and vdata["learning"]["methods"] == ["nflow"]
    (prof.root / "val.yaml").write_text(yaml.safe_dump(vdata))
    vprof = load_profile(prof.root / "val.yaml")
    assert {a.object_id for a in build_object_set(vprof.objects).assets} == train
    assert set(parent_held_out_objects(vprof)) < train and parent_held_out_objects(vprof)
    # --unseen's table, plumbing only: run here on this run (the CLI refuses a profile that excludes nothing) so the
    # chain need not run twice; its Base / GAI (run) rows are the run's own Table 4 rows, read from its results
    settings = [setting, RetrievalSetting(2)]
    unseen_table = run_unseen(tuned, settings, prof.run_dir / "gai" / "tune")
    unseen = {r["method"]: r for r in unseen_table.to_pylist()}
    assert list(unseen) == ["Base", "Base+Comp", "GAI (run)", f"GAI {setting.name}", "GAI retr2"]
    assert len({r["n_grasps"] for r in unseen.values()}) == 1
    assert unseen["Base"]["gsr"] == pytest.approx(t4["Base"]["gsr"])
    assert unseen["GAI (run)"]["gsr"] == pytest.approx(t4["Base+Comp+Data+Ret"]["gsr"])
    pick = best_setting(unseen_table, settings)
    best_gsr = max(unseen[f"GAI {s.name}"]["gsr"] for s in settings)
    assert pick["best_setting"] in {s.spec for s in settings} and unseen["GAI " + pick["best"]]["gsr"] == best_gsr

    # a DAS head-1 variant is measured on held-out scenes the way Stage II measures its DAS: the default variant
    # ("relative" = Stage II's own settings and seed) retrained outside Stage II reproduces Stage II's tau = 1 grasps
    from ragrasp.studies.stage2_held_out import measure_variant

    das_rows, das_out = measure_variant(prof, "relative", 1.0, "exact", workers=1)
    das_rows = {r["method"]: r for r in das_rows.to_pylist()}
    assert list(das_rows) == ["single (run)", "das_tau1 (run)", "das_relative_tau1_exact"]
    assert das_rows["single (run)"]["gsr"] == t2["single"]["gsr"] and das_rows["das_tau1 (run)"]["d"] == t2["das_tau1"]["d"]
    assert das_rows["das_relative_tau1_exact"]["gsr"] == t2["das_tau1"]["gsr"]
    assert das_rows["das_relative_tau1_exact"]["d"] == t2["das_tau1"]["d"]
    assert {parse_scene_id(s)[0] for s in list_shards(das_out / "samples")} == {parse_scene_id(s)[0] for s in run.held_out}
