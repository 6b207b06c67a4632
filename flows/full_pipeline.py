"""Flow `full-pipeline`: every stage that exists so far, for one profile.

objects -> partial point clouds -> built-in grasp set -> evaluation -> Stage 0 (typed grasp
synthesis, or with ``dataset.source: import`` the peer files imported and judged by our evaluator ->
dataset store -> manifest) -> training (completion on the training split, nflow +
diffusion on raw views, the +Comp nflow on completed clouds; held-out Table 3) -> Stage I (D^succ,
attempt ledger, retrieval index) -> Stage III (GAI sampling, the Table-4 ablation, Fig. 5; with
``flywheel.enabled`` first Stage I+: round-1 models on Stage 0 ∪ D^succ, Stage I again, Table 4's Base₁ /
GAI₁ rows, `flows.flywheel`) -> Stage II
(DAS and the baseline selectors, type-conditioned GAI evaluation: Table 2, Fig. 6) -> report.
Stage II runs after Stage III because its oracle row reads Stage III's type-unconditioned verdicts.

    python -m flows.full_pipeline --profile tiny
"""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

from prefect import flow

from flows.entry import entry_flow, run_cli
from flows.evaluate import evaluate_stage
from flows.das import stage2_stage
from flows.gai import stage1_stage, stage3_stage
from ragrasp.gai.ablation import GAI
from ragrasp.profiles import profile_help
from flows.learning import COMP_METHOD, finish_learning, start_learning
from flows.perception import chunks, submit_views
from flows.progress import gather
from flows.stage0 import builds_dataset, dataset_stage
from ragrasp.config import load_profile
from tasks.bound import stage_tasks
from ragrasp.reports.timings import StageClock
from tasks.reports import report_run


def _digest(*configs) -> str:
    return hashlib.sha256("|".join(c.model_dump_json() for c in configs).encode()).hexdigest()[:12]


@flow(name="full-pipeline-run", log_prints=True)
def full_pipeline_run(profile: str = "tiny") -> dict:
    prof = load_profile(profile)
    root, run_dir = prof.root, prof.run_dir
    clock = StageClock(run_dir, prof.name)
    t = stage_tasks(root)
    with clock.stage("objects + views"):
        manifest, scene_ids = t.build_objects(prof.objects, run_dir / "objects_manifest.parquet")
        print(f"objects: {len(scene_ids)} scenes, manifest {manifest}")
        views = submit_views(prof, scene_ids)
        # one folder per (object set, built-in grasp settings): a changed profile never evaluates stale parts
        builtin_dir = run_dir / "builtin_grasps" / _digest(prof.objects, prof.builtin_grasps)
        grasp_files = [
            t.builtin_grasps.submit(prof.objects, chunk, prof.builtin_grasps,
                                                      builtin_dir / f"part_{k:04d}.parquet")  # fmt: skip
            for k, chunk in enumerate(chunks(scene_ids, 4))
        ]
        rendered = [v for chunk in gather(views, f"{prof.name} partial views", unit="chunks") for v in chunk]
        print(f"point clouds: {len(rendered)} scenes in {prof.pointcloud_root}")
    with clock.stage("built-in grasps"):
        [f.result() for f in grasp_files]
        results, agg = evaluate_stage(prof, builtin_dir, run_dir / "evaluation",
                                      f"{prof.name} builtin grasps")  # fmt: skip
        print(f"evaluation: {results}\n" + "\n".join(f"  {k}: {v}" for k, v in agg.items()))
    summary = {"builtin": agg}
    if builds_dataset(prof):
        with clock.stage("stage 0"):
            summary["stage0"] = dataset_stage(prof, scene_ids)
        print(f"stage 0 ({prof.dataset.source}): {summary['stage0']} -> {prof.dataset_root}")
    if builds_dataset(prof) and prof.learning.enabled:
        with clock.stage("training"):
            trained = start_learning(prof, views)
        s1 = None
        if trained:
            # Stage I needs only the +Comp checkpoint: it runs on the cores the held-out evaluations
            # (Table 3) leave free, and this stage's clock stops when both are done
            with clock.stage("stage I + table 3"):
                if COMP_METHOD in trained.checkpoints and prof.stage1.enabled:
                    s1 = stage1_stage(prof, trained)
                finish_learning(prof, trained)
        summary["table3"] = str(trained.table3) if trained else None
        if trained:
            print(trained.table3.read_text())
        if s1 is not None:
            summary["stage1"] = {"succ_root": str(s1.succ_root), "ledger": str(s1.ledger)}
            if prof.stage3.enabled:
                with clock.stage("stage III + ablation"):
                    summary["stage3"] = stage3_stage(prof, trained, s1)
                print(Path(summary["stage3"]["table4"]).read_text())
                if prof.stage2.enabled:
                    with clock.stage("stage II + type-conditioned"):
                        summary["stage2"] = stage2_stage(prof, trained, s1, Path(summary["stage3"]["results"][GAI]))
                    if summary["stage2"]:
                        print(Path(summary["stage2"]["table2"]).read_text())
    clock.save()
    summary["report"] = str(report_run(run_dir, run_dir / "report", f"ragrasp run report: profile {prof.name}", prof.objects))
    print(f"report: {summary['report']}")
    return summary


full_pipeline = entry_flow(full_pipeline_run, "full-pipeline")


def main(argv: list[str] | None = None) -> int:
    """`python -m flows.full_pipeline`: a bad profile fails with one line and exit 2 before Prefect starts;
    then the API (`flows.api.ensure_api`: a temporary server with a start-up wait that survives a busy
    machine, unless PREFECT_API_URL names one), then the flow."""
    run_cli("Run every ragrasp stage for one profile", full_pipeline, argv, prog="flows.full_pipeline",
            helps={"profile": profile_help()})  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
