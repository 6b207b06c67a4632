"""The task runner of a profile's fan-outs: the local process pool (default) or a Dask cluster.

    python -m flows.full_pipeline --profile demo                                # process pool
    python -m flows.full_pipeline --profile demo --runner dask                  # local Dask cluster
    python -m flows.full_pipeline --profile demo --dask-address tcp://head:8786 # an existing cluster

Why a function and not the ``@flow`` decorator's argument: the profile (its ``execution`` section,
`ragrasp.config.ExecutionConfig`) is only known when the flow is called, so the entry points call
``flow.with_options(task_runner=task_runner(prof))``. Dask workers must import ``ragrasp``, ``tasks``
and ``flows`` (same checkout, same pinned venv incl. ``.[dask]``) and see the same ``storage/`` path
(a shared filesystem): tasks read and write their artifacts there and return paths.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from prefect.task_runners import ProcessPoolTaskRunner, TaskRunner

from ragrasp.config import ExecutionConfig, Profile

__all__ = ["add_runner_args", "execution_from_args", "task_runner", "with_runner"]


def task_runner(execution: ExecutionConfig | Profile, dask_address: str | None = None) -> TaskRunner:
    """The runner for ``execution`` (a profile or its section); ``dask_address`` overrides it (and
    implies ``runner: dask``)."""
    cfg = execution.execution if isinstance(execution, Profile) else execution
    address = dask_address or cfg.dask_address
    if cfg.runner == "process" and address is None:
        return ProcessPoolTaskRunner(max_workers=cfg.workers)
    try:
        from prefect_dask import DaskTaskRunner
    except ImportError as exc:  # pragma: no cover - the dask extra is missing
        raise RuntimeError("runner 'dask' needs the dask extra: pip install -e '.[dask]'") from exc
    if address is not None:
        return DaskTaskRunner(address=address)
    return DaskTaskRunner(cluster_class="distributed.LocalCluster",
                          cluster_kwargs={"n_workers": cfg.workers, "threads_per_worker": 1, "processes": True,
                                          "dashboard_address": None})  # fmt: skip


def add_runner_args(ap: argparse.ArgumentParser) -> None:
    """``--runner process|dask`` and ``--dask-address tcp://...`` on a flow's command line."""
    ap.add_argument("--runner", choices=("process", "dask"), default=None, help="override the profile's execution.runner")
    ap.add_argument("--dask-address", default=None, help="run the fan-outs on this Dask scheduler (tcp://host:8786)")


def execution_from_args(prof: Profile, args: argparse.Namespace) -> ExecutionConfig:
    cfg = prof.execution
    if getattr(args, "runner", None):
        cfg = cfg.model_copy(update={"runner": args.runner})
    if getattr(args, "dask_address", None):
        cfg = cfg.model_copy(update={"runner": "dask", "dask_address": args.dask_address})
    return cfg


def with_runner(flow_fn: Callable, execution: ExecutionConfig | Profile, dask_address: str | None = None):
    """``flow_fn`` (a Prefect flow) with the runner of ``execution``."""
    return flow_fn.with_options(task_runner=task_runner(execution, dask_address))
