"""Benchmark of `ragrasp grasp` on CPU: wall seconds for k grasps of one mesh, without --verify.

    python -m ragrasp.bench.grasp [--run storage/runs/tiny] [--k 10] [--repeat 3] [--mesh m.obj]

Prints one JSON line. ``grasp_s``: per object, from the file on disk to the top-k grasps in memory
(mesh validation, our partial view, completion, type choice, GAI sampling) with the run loaded once
(``load_s``, as a robot cell keeps it warm); ``outputs_s``: writing Parquet + DGB + contact sheet +
summary; ``total_s``: grasp_s + outputs_s of the first object, what one `ragrasp grasp` call costs
after its imports. The default mesh is a procedural capsule (seeded) from the object library's
primitives. ``budget_s`` is the issue's 5 s; ``within_budget`` compares the median grasp_s to it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default=None, help="run dir (default: most capable in ./storage)")
    ap.add_argument("--storage", default="storage")
    ap.add_argument("--mesh", default=None)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch
    import trimesh

    torch.set_num_threads(1)
    from ragrasp.inference import GraspRequest, grasp_object, load_trained, load_user_object, resolve_run
    from ragrasp.inference.outputs import write_outputs

    run = resolve_run(a.run, a.storage)
    loaded = load_trained(run)
    with tempfile.TemporaryDirectory() as tmp:
        mesh = a.mesh or str(Path(tmp) / "capsule.obj")
        if a.mesh is None:
            trimesh.creation.capsule(height=0.08, radius=0.03).export(mesh)
        times, out_s = [], None
        for r in range(a.repeat):
            t0 = time.perf_counter()
            res = grasp_object(loaded, load_user_object(mesh), GraspRequest(k=a.k, seed=r))
            times.append(time.perf_counter() - t0)
            if out_s is None:
                t1 = time.perf_counter()
                write_outputs(res, Path(tmp) / "g.parquet")
                out_s = time.perf_counter() - t1
    med = statistics.median(times)
    row = {"bench": "grasp", "run": str(run.run_dir), "k": a.k, "n_grasps": len(res), "types": res.type_source,
           "load_s": round(loaded.seconds, 3), "grasp_s": [round(t, 3) for t in times], "grasp_s_median": round(med, 3),
           "outputs_s": round(out_s, 3), "total_s": round(times[0] + out_s, 3), "budget_s": 5.0,
           "within_budget": med <= 5.0, "cpu": platform.processor() or platform.machine(),
           "load_avg": os.getloadavg()[0]}  # fmt: skip
    print(json.dumps(row))
    return row


if __name__ == "__main__":
    main()
