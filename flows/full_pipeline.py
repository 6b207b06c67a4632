"""Flow `full-pipeline`: every stage that exists so far, for one profile.

objects -> partial point clouds -> built-in grasp set -> evaluation -> Stage 0 (typed grasp
synthesis -> dataset store -> manifest) -> training (completion on the training split, nflow +
diffusion on raw views, the +Comp nflow on completed clouds; held-out Table 3) -> Stage I (D^succ,
attempt ledger, retrieval index) -> Stage III (GAI sampling, the Table-4 ablation, Fig. 5).

    python -m flows.full_pipeline --profile tiny
"""

from __future__ import annotations

import argparse
from pathlib import Path

from prefect import flow
from prefect.task_runners import ProcessPoolTaskRunner

from flows.evaluate import evaluate_stage
from flows.gai import stage1_stage, stage3_stage
from flows.learning import COMP_METHOD, learning_stage
from flows.perception import chunks, submit_views
from flows.stage0 import synthesis_stage
from ragrasp.config import load_profile
from tasks.common import with_storage
from tasks.grasps import builtin_grasps
from tasks.objects import build_objects


@flow(name="full-pipeline", task_runner=ProcessPoolTaskRunner(max_workers=2), log_prints=True)
def full_pipeline(profile: str = "tiny") -> dict:
    prof = load_profile(profile)
    root, run = prof.root, prof.run_dir
    manifest, scene_ids = with_storage(build_objects, root)(prof.objects, run / "objects_manifest.parquet")
    print(f"objects: {len(scene_ids)} scenes, manifest {manifest}")

    views = submit_views(prof, scene_ids)
    grasp_files = [
        with_storage(builtin_grasps, root).submit(prof.objects, chunk, prof.builtin_grasps,
                                                  run / "builtin_grasps" / f"part_{k:04d}.parquet")  # fmt: skip
        for k, chunk in enumerate(chunks(scene_ids, 4))
    ]
    rendered = [v for f in views for v in f.result()]
    print(f"point clouds: {len(rendered)} scenes in {prof.pointcloud_root}")
    [f.result() for f in grasp_files]
    results, agg = evaluate_stage(prof, run / "builtin_grasps", run / "evaluation", f"{prof.name} builtin grasps")
    print(f"evaluation: {results}\n" + "\n".join(f"  {k}: {v}" for k, v in agg.items()))
    summary = {"builtin": agg}
    if prof.synthesis.enabled:
        summary["stage0"] = synthesis_stage(prof, scene_ids)
        print(f"stage 0: {summary['stage0']} -> {prof.dataset_root}")
    if prof.synthesis.enabled and prof.learning.enabled:
        run = learning_stage(prof)
        summary["table3"] = str(run.table3) if run else None
        if run:
            print(run.table3.read_text())
        if run and COMP_METHOD in run.checkpoints and prof.stage1.enabled:
            s1 = stage1_stage(prof, run)
            summary["stage1"] = {"succ_root": str(s1.succ_root), "ledger": str(s1.ledger)}
            if prof.stage3.enabled:
                summary["stage3"] = stage3_stage(prof, run, s1)
                print(Path(summary["stage3"]["table4"]).read_text())
    return summary


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="Run every ragrasp stage for one profile")
    ap.add_argument("--profile", default="tiny", help="built-in profile name (tiny, demo, full) or a YAML path")
    full_pipeline(ap.parse_args().profile)
