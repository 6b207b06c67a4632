"""Flow `stage0-synthesize`: typed training grasps for a profile's objects -> the dataset store.

    python -m flows.stage0 --profile demo
    prefect deployment run stage0-synthesize/stage0-synthesize -p profile=demo
"""

from __future__ import annotations

import argparse

from prefect import flow

from flows.progress import gather
from flows.runners import add_runner_args, run_stage
from ragrasp.config import Profile, load_profile
from tasks.bound import stage_tasks
from tasks.synthesis import manifest, report_yield


def synthesis_stage(prof: Profile, scene_ids: list[str]) -> dict:
    """One synthesize-scene task per object x scale over the task runner, then manifest + yield report."""
    task = stage_tasks(prof.root).synthesize
    futures = [task.submit(objects_cfg=prof.objects, scene_id=sid, cfg=prof.synthesis,
                           protocol=prof.evaluation.protocol, dataset_root=prof.dataset_root)
               for sid in scene_ids]  # fmt: skip
    yields = gather(futures, f"{prof.name} stage0 synthesis", unit="scenes")
    manifest(prof.dataset_root)
    return report_yield(yields, f"{prof.name} stage0")


@flow(name="stage0-synthesize-run", log_prints=True)
def stage0_run(profile: str) -> dict:
    prof = load_profile(profile)
    _, scene_ids = stage_tasks(prof.root).build_objects(prof.objects, prof.run_dir / "objects_manifest.parquet")
    summary = synthesis_stage(prof, scene_ids)
    print(f"stage 0: {summary} -> {prof.dataset_root}")
    return summary


@flow(name="stage0-synthesize", log_prints=True)
def stage0_synthesize(profile: str = "tiny", runner: str | None = None, dask_address: str | None = None) -> dict:
    """Deployment entry: `stage0_run` as a sub-flow on the profile's execution runner."""
    return run_stage(stage0_run, load_profile(profile), profile, runner=runner, dask_address=dask_address)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="Stage 0: synthesize typed training grasps")
    ap.add_argument("--profile", default="tiny")
    add_runner_args(ap)
    a = ap.parse_args()
    stage0_synthesize(a.profile, a.runner, a.dask_address)
