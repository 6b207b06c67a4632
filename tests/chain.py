"""The chain up to Stage III in one flow run, for tests that check what comes out of it.

Why a helper: the mixed-source and flywheel chain tests wire the same stages (objects -> views ->
Stage 0 -> training -> Stage I -> Stage III) and differ only in the profile and the checks.
"""

from prefect import flow
from prefect.task_runners import ThreadPoolTaskRunner


def run_to_stage3(prof):
    """(scene ids, LearningRun, Stage1Outputs, Stage III summary, flow run id) of ``prof``, two task threads."""
    from prefect.context import get_run_context

    from flows.gai import stage1_stage, stage3_stage
    from flows.learning import learning_stage
    from flows.perception import submit_views
    from flows.stage0 import synthesis_stage
    from tasks.objects import build_objects

    @flow(task_runner=ThreadPoolTaskRunner(max_workers=2))
    def stages():
        _, scenes = build_objects(prof.objects, prof.run_dir / "m.parquet")
        views = submit_views(prof, scenes)
        [f.result() for f in views]
        synthesis_stage(prof, scenes)
        run = learning_stage(prof, views)
        s1 = stage1_stage(prof, run)
        return scenes, run, s1, stage3_stage(prof, run, s1), get_run_context().flow_run.id

    return stages()


def task_runs(flow_run_id, name_like: str) -> list:
    """The task runs of one flow run whose names contain ``name_like`` (from the Prefect API)."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterId, TaskRunFilter, TaskRunFilterName

    with get_client(sync_client=True) as client:
        return client.read_task_runs(flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[flow_run_id])),
                                     task_run_filter=TaskRunFilter(name=TaskRunFilterName(like_=name_like)))  # fmt: skip
