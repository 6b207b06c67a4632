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


def _bench(profile: str, workers: int, grasps_per_task: int, per_scene: int) -> dict:
    """Wall time of the evaluation fan-out (built-in grasps of the profile's objects) on the process
    pool and on a local Dask cluster started by the runner, each in a fresh storage root (no cache)."""
    import json
    import tempfile
    import time
    from pathlib import Path

    from prefect import flow

    from flows.evaluate import evaluate_stage
    from ragrasp.config import load_profile
    from ragrasp.objects.library import build_object_set
    from ragrasp.sim.grasp_set import GraspSet, save_grasp_set
    from ragrasp.synthesis.heuristic import power_grasps

    with tempfile.TemporaryDirectory() as tmp:
        base = load_profile(profile)
        objects = build_object_set(base.objects)
        grasps = save_grasp_set(GraspSet.concatenate([power_grasps(a, per_scene, seed=k) for k, a in enumerate(objects)]),
                                Path(tmp) / "grasps.parquet")  # fmt: skip
        out: dict = {"bench": "runners", "profile": profile, "grasps": per_scene * len(objects), "workers": workers,
                     "grasps_per_task": grasps_per_task}  # fmt: skip
        tables = {}
        for runner in ("process", "dask"):
            prof = load_profile(profile, {"storage_root": str(Path(tmp) / runner), "execution": {"runner": runner, "workers": workers},
                                          "evaluation": {"grasps_per_task": grasps_per_task}})  # fmt: skip

            @flow(name=f"bench-{runner}")
            def run_eval() -> str:
                return str(evaluate_stage(prof, grasps, prof.run_dir / "evaluation", f"bench {runner}")[0])

            t0 = time.perf_counter()
            path = with_runner(run_eval, prof)()
            out[f"{runner}_s"] = round(time.perf_counter() - t0, 2)
            import pyarrow.parquet as pq

            tables[runner] = pq.read_table(path)
        out["dask_over_process"] = round(out["dask_s"] / out["process_s"], 3)
        out["identical"] = tables["dask"].equals(tables["process"])
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description="Benchmark: evaluation fan-out on the process pool vs a local Dask cluster")
    ap.add_argument("command", choices=("bench",))
    ap.add_argument("--profile", default="tiny")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--grasps-per-task", type=int, default=4)
    ap.add_argument("--per-scene", type=int, default=8)
    a = ap.parse_args()
    _bench(a.profile, a.workers, a.grasps_per_task, a.per_scene)
