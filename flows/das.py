"""Stage II (`stage2-das`): the DAS selector and its type-conditioned evaluation (paper Table 2, Fig. 6).

    python -m flows.das --profile tiny
    prefect deployment run stage2-das/stage2-das -p profile=demo

Reuses the cached training, Stage I and Stage III outputs. Both selectors are trained on the training
scenes only (features from the retrieval index, targets from the Stage I ledger); every selector's type
plan for the held-out scenes is sampled with GAI under the same 100-candidate budget and evaluated.
"""

from __future__ import annotations

from pathlib import Path

from prefect import flow

from flows.collect import Stage1Outputs, sample_spec
from flows.entry import entry_flow, run_cli
from flows.gai import stage1_stage, stage3_stage, trained_run
from flows.learning import COMP_METHOD, LearningRun
from flows.progress import gather
from ragrasp.config import Profile, load_profile
from ragrasp.das import SelectorConfig
from ragrasp.das.validate import can_validate
from ragrasp.models.device import resolve_device
from ragrasp.models.sampling import parse_scene_id
from ragrasp.stage2.plans import plan_hash
from ragrasp.validation import validate_config
from tasks.bound import stage_tasks
from tasks.das import table2_task, tau_diagnostics_task


def stage2_stage(prof: Profile, run: LearningRun, s1: Stage1Outputs, oracle_results: Path) -> dict | None:
    """Selectors -> type plans -> GAI samples (one per distinct plan) -> verdicts -> Table 2 + Fig. 6."""
    cfg = prof.stage2
    out = prof.run_dir / "das"
    if len({parse_scene_id(s)[0] for s in run.train_scenes}) < 2:
        print("stage 2: skipped (leave-self-out training needs >= 2 training objects)")
        return None
    t = stage_tasks(prof.root)
    sel = {kind: validate_config(SelectorConfig, {**cfg.selector, "kind": kind, "seed": cfg.seed,
                                                  "device": resolve_device(prof.learning.device)}, "stage2.selector")
           for kind in ("das", "single")}  # fmt: skip
    ckpts = {k: t.train_selector.submit(c, s1.index, s1.ledger, out / k) for k, c in sel.items()}
    train_objects = [parse_scene_id(s)[0] for s in run.train_scenes]
    points = None
    if cfg.operating_points and can_validate(train_objects, cfg.val_fraction):
        points = t.operating_points.submit(sel["das"], s1.index, s1.ledger, out / "validate", cfg, prof.learning.keep)
    elif cfg.operating_points:
        print(f"stage 2: no div / succ rows ({len(set(train_objects))} training objects: a validation split needs >= 3)")
    ckpt = run.checkpoints[COMP_METHOD]
    plans = t.type_plans(ckpts["das"], ckpts["single"], comp_ckpt=ckpt, index_dir=s1.index, ledger_path=s1.ledger,
                         oracle_results=oracle_results, test_scenes=run.held_out, pointcloud_root=prof.pointcloud_root,
                         cfg=cfg, keep=prof.learning.keep, points=points)  # fmt: skip
    by_hash, results = {}, {}
    for name, plan in plans.items():
        key = plan_hash(plan)
        if key not in by_hash:
            spec = sample_spec(prof, run.held_out, plan)
            samples = t.gai_sample.submit(ckpt, s1.index, bank_root=s1.succ_root, spec=spec, cfg=prof.stage3,
                                          source_name="dsucc", out_root=out / "samples" / key)  # fmt: skip
            by_hash[key] = t.evaluate_samples.submit(samples, run.held_out, prof.objects, prof.evaluation.protocol,
                                           out / "results" / f"{key}.parquet")  # fmt: skip
        results[name] = by_hash[key]
    done = dict(zip(by_hash, gather(list(by_hash.values()), f"{prof.name} stage II evaluation", unit="plans")))
    paths = {name: done[plan_hash(plans[name])] for name in results}
    taus = {f"das_tau{t:g}": float(t) for t in cfg.taus}
    report = table2_task(paths, taus, out, prof.stage3.bootstrap, cfg.seed, f"{prof.name} type-conditioned (Table 2)")
    tau_diagnostics_task(ckpts["das"].result(), comp_ckpt=ckpt, index_dir=s1.index, ledger_path=s1.ledger,
                         oracle_results=oracle_results, test_scenes=run.held_out, pointcloud_root=prof.pointcloud_root,
                         taus=list(cfg.taus), table2_path=report["table2"], out_dir=out)  # fmt: skip
    print(f"stage 2: {len(plans)} selectors, {len(by_hash)} distinct plans sampled")
    return {"table2": str(report["table2_md"]), "fig6": str(report["fig6_png"]), "distinct_plans": len(by_hash),
            "selectors": sorted(plans)}  # fmt: skip


@flow(name="stage2-das-run", log_prints=True)
def stage2_das_run(profile: str = "tiny") -> dict:
    prof = load_profile(profile)
    run = trained_run(prof)
    s1 = stage1_stage(prof, run)
    s3 = stage3_stage(prof, run, s1)
    summary = stage2_stage(prof, run, s1, Path(s3["results"]["Base+Comp+Data+Ret"]))
    if summary:
        print(Path(summary["table2"]).read_text())
    return summary or {}


stage2_das = entry_flow(stage2_das_run, "stage2-das")


if __name__ == "__main__":
    run_cli("RAGrasp Stage II: DAS and the type-conditioned evaluation", stage2_das, prog="flows.das")
