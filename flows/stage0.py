"""Flow `stage0-synthesize`: typed training grasps for a profile's objects -> the dataset store.

    python -m flows.stage0 --profile demo
    prefect deployment run stage0-synthesize/stage0-synthesize -p profile=demo
"""

from __future__ import annotations

import argparse

from prefect import flow
from prefect.task_runners import ProcessPoolTaskRunner

from flows.progress import gather
from flows.runners import add_runner_args, execution_from_args, with_runner
from ragrasp.config import Profile, load_profile
from tasks.common import with_storage
from tasks.objects import build_objects
from tasks.synthesis import manifest, report_yield, synthesize


def synthesis_stage(prof: Profile, scene_ids: list[str]) -> dict:
    """One synthesize-scene task per object x scale over the task runner, then manifest + yield report."""
    task = with_storage(synthesize, prof.root)
    futures = [task.submit(prof.objects, sid, prof.synthesis, prof.evaluation.protocol, prof.dataset_root)
               for sid in scene_ids]  # fmt: skip
    yields = gather(futures, f"{prof.name} stage0 synthesis", unit="scenes")
    manifest(prof.dataset_root)
    return report_yield(yields, f"{prof.name} stage0")


@flow(name="stage0-synthesize", task_runner=ProcessPoolTaskRunner(max_workers=2), log_prints=True)
def stage0_synthesize(profile: str = "tiny") -> dict:
    prof = load_profile(profile)
    _, scene_ids = with_storage(build_objects, prof.root)(prof.objects, prof.run_dir / "objects_manifest.parquet")
    summary = synthesis_stage(prof, scene_ids)
    print(f"stage 0: {summary} -> {prof.dataset_root}")
    return summary


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="Stage 0: synthesize typed training grasps")
    ap.add_argument("--profile", default="tiny")
    add_runner_args(ap)
    a = ap.parse_args()
    with_runner(stage0_synthesize, execution_from_args(load_profile(a.profile), a))(a.profile)
