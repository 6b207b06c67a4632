"""Benchmark: the evaluation fan-out on the process pool vs a local Dask cluster (`flows.runners`).

    python -m flows.runners_bench --profile tiny [--workers 2] [--grasps-per-task 4] [--per-scene 8]

Prints one JSON line: wall seconds per runner, their ratio and whether both wrote identical results.
It lives apart from `flows.runners` so that the runners know no stage (this times `flows.evaluate`'s).
"""

from __future__ import annotations

import argparse

from flows.evaluate import evaluate_stage
from flows.runners import with_runner


def bench(profile: str, workers: int, grasps_per_task: int, per_scene: int) -> dict:
    """Wall time of the evaluation fan-out (built-in grasps of the profile's objects) on the process
    pool and on a local Dask cluster started by the runner, each in a fresh storage root (no cache)."""
    import json
    import tempfile
    import time
    from pathlib import Path

    from prefect import flow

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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="tiny")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--grasps-per-task", type=int, default=4)
    ap.add_argument("--per-scene", type=int, default=8)
    a = ap.parse_args(argv)
    bench(a.profile, a.workers, a.grasps_per_task, a.per_scene)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
