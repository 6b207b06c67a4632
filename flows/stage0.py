"""Flow `stage0-synthesize`: the profile's training dataset -> the dataset store.

``dataset.source: synthesize`` (default): typed grasps synthesized for the profile's objects.
``dataset.source: import``: the peer files imported and every grasp judged once by our evaluator
(one cached task per shard, like Stage 0), so the store holds what a Stage 0 store holds.

    python -m flows.stage0 --profile demo
    python -m flows.stage0 --profile tiny_import
    prefect deployment run stage0-synthesize/stage0-synthesize -p profile=demo
"""

from __future__ import annotations


from prefect import flow

from flows.entry import entry_flow, run_cli
from flows.progress import gather
from ragrasp.config import Profile, load_profile
from tasks.bound import stage_tasks
from tasks.dataset_import import import_task, report_validation
from tasks.synthesis import manifest, report_yield


def builds_dataset(prof: Profile) -> bool:
    """Whether the run makes a training dataset: an import source, or Stage 0 enabled."""
    return prof.dataset.source == "import" or prof.synthesis.enabled


def dataset_stage(prof: Profile, scene_ids: list[str]) -> dict:
    """The profile's dataset source: Stage 0 synthesis, or import + validation."""
    return import_stage(prof) if prof.dataset.source == "import" else synthesis_stage(prof, scene_ids)


def import_stage(prof: Profile) -> dict:
    """Import the peer files, then one validate task per imported shard over the task runner, manifest."""
    sids = import_task(prof.dataset, prof.objects, prof.dataset_root)
    task = stage_tasks(prof.root).validate_scene
    futures = [task.submit(objects_cfg=prof.objects, scene_id=sid, protocol=prof.evaluation.protocol,
                           dataset_root=prof.dataset_root) for sid in sids]  # fmt: skip
    verdicts = gather(futures, f"{prof.name} import validation", unit="scenes")
    manifest(prof.dataset_root, f"import:{prof.dataset.format}", prof.dataset, prof.name)
    return report_validation(verdicts, f"{prof.name} import")


def synthesis_stage(prof: Profile, scene_ids: list[str]) -> dict:
    """One synthesize-scene task per object x scale over the task runner, then manifest + yield report."""
    task = stage_tasks(prof.root).synthesize
    futures = [task.submit(objects_cfg=prof.objects, scene_id=sid, cfg=prof.synthesis,
                           protocol=prof.evaluation.protocol, dataset_root=prof.dataset_root)
               for sid in scene_ids]  # fmt: skip
    yields = gather(futures, f"{prof.name} stage0 synthesis", unit="scenes")
    manifest(prof.dataset_root, "stage0", prof.synthesis, prof.name)
    return report_yield(yields, f"{prof.name} stage0")


@flow(name="stage0-synthesize-run", log_prints=True)
def stage0_run(profile: str = "tiny") -> dict:
    prof = load_profile(profile)
    _, scene_ids = stage_tasks(prof.root).build_objects(prof.objects, prof.run_dir / "objects_manifest.parquet")
    summary = dataset_stage(prof, scene_ids)
    print(f"stage 0 ({prof.dataset.source}): {summary} -> {prof.dataset_root}")
    return summary


stage0_synthesize = entry_flow(stage0_run, "stage0-synthesize")


if __name__ == "__main__":
    run_cli("Stage 0: synthesize (or import + validate) the training grasps", stage0_synthesize, prog="flows.stage0")
