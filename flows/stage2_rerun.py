"""Stage II (+ the run report) again on a finished run, reusing its Stage III results as they are.

Used once, for the demo run of commit 0721ca2 with the relative head-1 targets (branch
``demo-das-relative``): a resumed ``flows.full_pipeline`` re-samples Stage III and every Fig. 5
snapshot there, because the evaluation writes verdicts back into the sample stores after their cache
records were written (the cache's mtime staleness check then distrusts them), and that re-sampling
costs as long as Stage II itself. Training and Stage I are cache hits here; the oracle reads the run's
own GAI verdicts (``gai/results_base_comp_data_ret.parquet``), exactly what ``full_pipeline`` passes.

    python -m flows.stage2_rerun --profile demo                # Stage II, then the report
    python -m flows.stage2_rerun --profile demo --report-only  # the report alone

Table 3 keeps its GAI row: training's cached step rewrites Table 3 without it, so it is added back
from the run's GAI verdicts the way ``flows.gai.stage3_stage`` adds it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from prefect import flow
from prefect.task_runners import ProcessPoolTaskRunner

from flows.das import stage2_stage
from flows.gai import gai_dir, stage1_stage
from flows.learning import COMP_METHOD, learning_stage
from tasks.gai import per_type_task
from tasks.learning import report_table3
from ragrasp.config import load_profile
from ragrasp.reports.timings import StageClock
from tasks.reports import report_run


@flow(name="stage2-rerun", task_runner=ProcessPoolTaskRunner(max_workers=2), log_prints=True)
def stage2_rerun(profile: str = "demo", stage2: bool = True) -> dict:
    prof = load_profile(profile)
    clock = StageClock(prof.run_dir, prof.name)
    gai_results = gai_dir(prof) / "results_base_comp_data_ret.parquet"
    with clock.stage("training + table 3"):
        trained = learning_stage(prof)
        per_type = dict(trained.per_type)
        per_type[f"{COMP_METHOD}+GAI"] = per_type_task(gai_results, gai_dir(prof) / "gai_per_type.parquet",
                                                       f"{COMP_METHOD}+GAI")  # fmt: skip
        report_table3(per_type, prof.run_dir / "models", f"{prof.name} models")
    summary = None
    if stage2:
        with clock.stage("stage I"):
            s1 = stage1_stage(prof, trained)
        with clock.stage("stage II + type-conditioned"):
            summary = stage2_stage(prof, trained, s1, gai_results)
        if summary:
            print(Path(summary["table2"]).read_text())
        clock.save()
    report = report_run(prof.run_dir, prof.run_dir / "report", f"ragrasp run report: profile {prof.name}", prof.objects)
    print(f"report: {report}")
    return summary or {}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="demo")
    ap.add_argument("--report-only", action="store_true", help="Table 3 with its GAI row and the report, no Stage II")
    a = ap.parse_args()
    stage2_rerun(a.profile, stage2=not a.report_only)
