"""Stage I (`stage1-collect`) and Stage III (`stage3-sample`) of RAGrasp, and the GAI ablation.

    python -m flows.gai stage1 --profile tiny      # D^succ + attempt ledger for the training scenes
    python -m flows.gai stage3 --profile tiny      # GAI samples (+ evaluation) for held-out scenes
    python -m flows.gai stage3 --profile tiny --objects my_meshes.yaml   # ... for another object set
    prefect deployment run stage1-collect/stage1-collect -p profile=demo
    prefect deployment run stage3-sample/stage3-sample -p profile=demo

Both flows (re)use the training stage's cached outputs (`flows.learning.learning_stage`): the split,
the +Comp nflow and its completion network. With ``flywheel.enabled``, Stage III first runs Stage I+
(`flows.flywheel`: round-1 models on Stage 0 ∪ D^succ, Stage I again) and Table 4 gains Base₁ / GAI₁.
"""

from __future__ import annotations

from pathlib import Path

from prefect import flow

from flows.collect import Stage1Outputs, collect_stage, gai_dir, sample_spec
from flows.entry import entry_flow, run_cli
from flows.flywheel import finish_round1, flywheel_stage, start_round1
from flows.learning import COMP_METHOD, LearningRun, learning_stage, training_views
from flows.perception import submit_views
from flows.progress import gather
from ragrasp.config import Profile, load_profile
from ragrasp.gai.ablation import BASE, BASE_COMP, GAI, GAI1, GT_RET
from ragrasp.models.training import list_snapshots
from tasks.bound import stage_tasks
from tasks.gai import fig5_task, per_type_task, table4_task
from tasks.learning import report_table3


def stage1_stage(prof: Profile, run: LearningRun) -> Stage1Outputs:
    """Round 0's Stage I: the +Comp model's collection over the training scenes into ``gai/``
    (`flows.collect.collect_stage`)."""
    return collect_stage(prof, run.checkpoints[COMP_METHOD], run.train_scenes, run.types, gai_dir(prof), prof.name)


def stage3_stage(prof: Profile, run: LearningRun, s1: Stage1Outputs) -> dict:
    """The GAI ablation on the held-out scenes (Table 4) and, with training snapshots, Fig. 5."""
    out = gai_dir(prof)
    cfg = prof.stage3
    ckpt = run.checkpoints[COMP_METHOD]
    t = stage_tasks(prof.root)
    # Stage I+ first: its +Comp₁ training heads Stage III's longest chain (`flows.flywheel`'s docstring)
    round1 = start_round1(prof, run, s1) if prof.flywheel.enabled else None
    spec = sample_spec(prof, run.held_out, run.types)
    samples = {
        GT_RET: t.gai_sample.submit(ckpt, s1.index, bank_root=prof.dataset_root, spec=spec, cfg=cfg,
                                    source_name="stage0", out_root=out / "samples_gt_ret"),
        GAI: t.gai_sample.submit(ckpt, s1.index, bank_root=s1.succ_root, spec=spec, cfg=cfg, source_name="dsucc",
                                 out_root=out / "samples_gai"),
    }  # fmt: skip
    evals = {m: t.evaluate_samples.submit(f, run.held_out, prof.objects, prof.evaluation.protocol,
                                          out / f"results_{m.replace('+', '_').lower()}.parquet")
             for m, f in samples.items()}  # fmt: skip
    if round1 is not None:  # the rest of round 1, while round 0's rows evaluate; Fig. 5 fills in behind it
        flywheel_stage(prof, run, s1, round1)
    fig5 = fig5_points(prof, run, s1) if cfg.fig5 else None
    results = {BASE: run.results["nflow"], BASE_COMP: run.results[COMP_METHOD]}
    results.update(zip(evals, gather(list(evals.values()), f"{prof.name} stage III evaluation", unit="methods")))
    fractions = {m: f.result()[1] for m, f in samples.items()}
    if round1 is not None:
        finish_round1(prof, s1, round1)
        results.update(round1.results)
        fractions[GAI1] = round1.retrieved_fraction
    table = table4_task(results, out, cfg, f"{prof.name} GAI ablation (paper Table 4)", prof.learning.n_candidates)
    # Table 3 gains the GAI row next to the type-unconditioned baselines
    per_type = dict(run.per_type)
    per_type[f"{COMP_METHOD}+GAI"] = per_type_task(results[GAI], out / "gai_per_type.parquet", f"{COMP_METHOD}+GAI")
    run.table3 = report_table3(per_type, prof.run_dir / "models", f"{prof.name} models")
    summary = {"table4": str(table["markdown"]), "paired": table["paired"], "retrieved_fraction": fractions,
               "rows": {r["method"]: r["gsr"] for r in table["summary"]},
               "results": {m: str(p) for m, p in results.items()}}  # fmt: skip
    if round1 is not None:
        summary["round1"] = {**round1.summary, "paired": table["round1_paired"]}
    if fig5 is not None:
        summary["fig5"] = fig5_report(prof, fig5)
    return summary


def fig5_points(prof: Profile, run: LearningRun, s1: Stage1Outputs) -> list | None:
    """+Comp with and without GAI at every training snapshot of the +Comp run (same evaluation each),
    submitted: (step, method, verdicts future) per point, for `fig5_report`; None with < 2 snapshots."""
    snaps = list_snapshots(run.checkpoints[COMP_METHOD].parent)
    if len(snaps) < 2:
        print(f"fig5: skipped ({len(snaps)} training snapshots)")
        return None
    out, cfg = gai_dir(prof) / "fig5", prof.stage3
    types = list(cfg.fig5_types) or run.types[:2]
    t = stage_tasks(prof.root)
    points = []
    spec = sample_spec(prof, run.held_out, types)
    for step, path in snaps:
        index = t.build_index.submit(path, run.train_scenes, prof.pointcloud_root, out / f"index_{step:06d}")
        s_gai = t.gai_sample.submit(path, index, bank_root=s1.succ_root, spec=spec, cfg=cfg, source_name="dsucc",
                                    out_root=out / f"gai_{step:06d}")  # fmt: skip
        s_rand = t.random_sample.submit(path, spec=spec, cfg=cfg, mode="completion", out_root=out / f"comp_{step:06d}")
        for method, fut in ((GAI, s_gai), (BASE_COMP, s_rand)):
            tag = method.replace("+", "_").lower()
            verdicts = t.evaluate_samples.submit(fut, run.held_out, prof.objects, prof.evaluation.protocol,
                                                 out / f"results_{tag}_{step:06d}.parquet")  # fmt: skip
            points.append((step, method, verdicts))
    return points


def fig5_report(prof: Profile, points: list) -> str:
    """Fig. 5 from `fig5_points`' evaluations (waits for them)."""
    return str(fig5_task([(s, m, f.result()) for s, m, f in points], gai_dir(prof) / "fig5", prof.stage3))


def trained_run(prof: Profile) -> LearningRun:
    """The training stage's outputs (from the cache after a pipeline run), its views rendered first."""
    views = training_views(prof)
    gather(views, f"{prof.name} partial views", unit="chunks")
    run = learning_stage(prof, views)
    if run is None or COMP_METHOD not in run.checkpoints:
        raise RuntimeError(f"profile {prof.name!r}: no +Comp model (needs Stage 0 data, learning.methods with nflow "
                           "and completion.enabled)")  # fmt: skip
    return run


@flow(name="stage1-collect-run", log_prints=True)
def stage1_collect_run(profile: str = "tiny") -> dict:
    """Stage I: D^succ, its ledger and the retrieval index (training reused from the cache)."""
    prof = load_profile(profile)
    s1 = stage1_stage(prof, trained_run(prof))
    print(f"stage 1: D^succ {s1.succ_root}, ledger {s1.ledger}, index {s1.index}")
    return {"succ_root": str(s1.succ_root), "ledger": str(s1.ledger), "index": str(s1.index)}


def sample_object_set(prof: Profile, run: LearningRun, s1: Stage1Outputs, target: Profile, evaluate: bool) -> dict:
    """GAI samples (and, with ``evaluate``, verdicts) for every scene of another profile's object set,
    e.g. a folder of the user's meshes, with this run's +Comp model, index and D^succ."""
    _, scenes = stage_tasks(target.root).build_objects(target.objects, target.run_dir / "objects_manifest.parquet")
    [f.result() for f in submit_views(target, scenes)]
    out = gai_dir(prof) / "stage3" / target.name
    t = stage_tasks(prof.root)
    samples = t.gai_sample(run.checkpoints[COMP_METHOD], s1.index, bank_root=s1.succ_root,
                           spec=sample_spec(prof, scenes, run.types, target.pointcloud_root), cfg=prof.stage3,
                           source_name="dsucc", out_root=out / "samples")  # fmt: skip
    summary = {"samples": str(samples[0]), "scenes": len(scenes), "retrieved_fraction": samples[1]}
    if evaluate:
        results = t.evaluate_samples(samples, scenes, target.objects, prof.evaluation.protocol, out / "results.parquet")
        summary["results"] = str(results)
    return summary


@flow(name="stage3-sample-run", log_prints=True)
def stage3_sample_run(profile: str = "tiny", objects: str | None = None, evaluate: bool = True) -> dict:
    """Stage III with the profile's trained run. Without ``objects``: GAI sampling of the held-out
    scenes, their evaluation, Table 4 and Fig. 5. With ``objects`` (a profile name or YAML path, e.g.
    a mesh-folder object set): GAI samples for every scene of that object set."""
    prof = load_profile(profile)
    run = trained_run(prof)
    s1 = stage1_stage(prof, run)
    if objects is not None:
        summary = sample_object_set(prof, run, s1, load_profile(objects), evaluate)
        print(f"stage 3: {summary}")
        return summary
    summary = stage3_stage(prof, run, s1)
    print(Path(summary["table4"]).read_text())
    return summary


stage1_collect = entry_flow(stage1_collect_run, "stage1-collect")
stage3_sample = entry_flow(stage3_sample_run, "stage3-sample")


if __name__ == "__main__":
    run_cli("RAGrasp Stage I (collect) or Stage III (GAI sampling + ablation)",
            {"stage1": stage1_collect, "stage3": stage3_sample}, prog="flows.gai", profiles=("profile", "objects"),
            helps={"objects": "stage3: sample this profile's object set instead of held-out scenes",
                   "evaluate": "stage3 --objects: sample only"})  # fmt: skip
