"""The task runner of a profile's fan-outs: the local process pool (default) or a Dask cluster.

    python -m flows.full_pipeline --profile demo                                # process pool
    python -m flows.full_pipeline --profile demo --runner dask                  # local Dask cluster
    python -m flows.full_pipeline --profile demo --dask-address tcp://head:8786 # an existing cluster

Why a function and not the ``@flow`` decorator's argument: the profile (its ``execution`` section,
`ragrasp.config.ExecutionConfig`) is only known when the flow is called, so the entry points call
`run_stage` (``stage_flow.with_options(task_runner=task_runner(prof))``), from the entry flow of
every deployment as well as from ``python -m flows.*``. Dask workers must import ``ragrasp``, ``tasks``
and ``flows`` (same checkout, same pinned venv incl. ``.[dask]``) and see the same ``storage/`` path
(a shared filesystem): tasks read and write their artifacts there and return paths.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from prefect.task_runners import ProcessPoolTaskRunner, TaskRunner

from ragrasp.config import ExecutionConfig, Profile

__all__ = ["add_runner_args", "execution_of", "run_stage", "task_runner", "with_runner"]


def execution_of(prof: Profile | ExecutionConfig, runner: str | None = None,
                 dask_address: str | None = None) -> ExecutionConfig:  # fmt: skip
    """The execution section that applies: the profile's, with ``runner`` / ``dask_address``
    (command-line flags or deployment parameters) on top; an address implies ``runner: dask``.

    A profile that sets no ``execution.workers`` keeps its ``evaluation.workers`` as the pool size
    (what Stage 0 used before the section existed), so an old ``evaluation: {workers: 1}`` profile
    still runs one process."""
    if isinstance(prof, Profile):
        cfg = prof.execution
        if "workers" not in cfg.model_fields_set:
            cfg = cfg.model_copy(update={"workers": prof.evaluation.workers})
    else:
        cfg = prof
    if runner:
        cfg = cfg.model_copy(update={"runner": runner})
    if dask_address:
        cfg = cfg.model_copy(update={"runner": "dask", "dask_address": dask_address})
    return ExecutionConfig.model_validate(cfg.model_dump())  # re-validated: a bad override fails here


def task_runner(execution: ExecutionConfig | Profile, dask_address: str | None = None,
                runner: str | None = None) -> TaskRunner:  # fmt: skip
    """The one place a task runner is built: for a profile (or its execution section), with the
    optional overrides of `execution_of`."""
    cfg = execution_of(execution, runner, dask_address)
    if cfg.runner == "process" and cfg.dask_address is None:
        return ProcessPoolTaskRunner(max_workers=cfg.workers)
    try:
        from prefect_dask import DaskTaskRunner
    except ImportError as exc:  # pragma: no cover - the dask extra is missing
        raise RuntimeError("runner 'dask' needs the dask extra: pip install -e '.[dask]'") from exc
    if cfg.dask_address is not None:
        return DaskTaskRunner(address=cfg.dask_address)
    return DaskTaskRunner(cluster_class="distributed.LocalCluster",
                          cluster_kwargs={"n_workers": cfg.workers, "threads_per_worker": 1, "processes": True,
                                          "dashboard_address": None})  # fmt: skip


def run_stage(stage_flow, prof: Profile, *args: Any, runner: str | None = None, dask_address: str | None = None,
              **kwargs: Any) -> Any:  # fmt: skip
    """Run ``stage_flow`` as a sub-flow on the runner of ``prof`` (+ overrides).

    Every deployment entry flow is a thin flow that loads its profile and calls this: a ``@flow``
    decorator cannot read the profile, and a deployment run (`prefect deployment run ...`) never
    goes through a ``__main__`` that could pick the runner, so the choice happens inside the run."""
    return stage_flow.with_options(task_runner=task_runner(prof, dask_address, runner))(*args, **kwargs)


def add_runner_args(ap: argparse.ArgumentParser) -> None:
    """``--runner process|dask`` and ``--dask-address tcp://...`` on a flow's command line (passed to
    the entry flow as its ``runner`` / ``dask_address`` parameters, like a deployment's ``-p``)."""
    ap.add_argument("--runner", choices=("process", "dask"), default=None, help="override the profile's execution.runner")
    ap.add_argument("--dask-address", default=None, help="run the fan-outs on this Dask scheduler (tcp://host:8786)")


def with_runner(flow_fn: Callable, execution: ExecutionConfig | Profile, dask_address: str | None = None):
    """``flow_fn`` (a Prefect flow) with the runner of ``execution``."""
    return flow_fn.with_options(task_runner=task_runner(execution, dask_address))
