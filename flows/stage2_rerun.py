"""Stage II (+ the run report) again on a finished run, reusing its Stage III results as they are.

Used once, for the demo run of commit 0721ca2 with the relative head-1 targets (branch
``demo-das-relative``): a resumed ``flows.full_pipeline`` re-samples Stage III and every Fig. 5
snapshot there, because the evaluation writes verdicts back into the sample stores after their cache
records were written (the cache's mtime staleness check then distrusts them), and that re-sampling
costs as long as Stage II itself. Training and Stage I are cache hits here; the oracle reads the run's
own GAI verdicts (``gai/results_base_comp_data_ret.parquet``), exactly what ``full_pipeline`` passes.

    python -m flows.stage2_rerun --profile demo
"""

from __future__ import annotations

import argparse
from pathlib import Path

from prefect import flow
from prefect.task_runners import ProcessPoolTaskRunner

from flows.das import stage2_stage
from flows.gai import gai_dir, stage1_stage
from flows.learning import learning_stage
from ragrasp.config import load_profile
from ragrasp.reports.timings import StageClock
from tasks.reports import report_run


@flow(name="stage2-rerun", task_runner=ProcessPoolTaskRunner(max_workers=2), log_prints=True)
def stage2_rerun(profile: str = "demo") -> dict:
    prof = load_profile(profile)
    clock = StageClock(prof.run_dir, prof.name)
    with clock.stage("training + table 3"):
        trained = learning_stage(prof)
    with clock.stage("stage I"):
        s1 = stage1_stage(prof, trained)
    with clock.stage("stage II + type-conditioned"):
        summary = stage2_stage(prof, trained, s1, gai_dir(prof) / "results_base_comp_data_ret.parquet")
    if summary:
        print(Path(summary["table2"]).read_text())
    clock.save()
    report = report_run(prof.run_dir, prof.run_dir / "report", f"ragrasp run report: profile {prof.name}", prof.objects)
    print(f"report: {report}")
    return summary or {}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="demo")
    stage2_rerun(ap.parse_args().profile)
