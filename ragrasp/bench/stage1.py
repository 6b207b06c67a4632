"""Stage I parallel efficiency (a command, not a test): `python -m ragrasp.bench.stage1 [--profile gai]`.

Re-runs Stage I (`ragrasp.gai.collect.collect_scene`: generate with the run's +Comp flow, simulate
every grasp, write the successes) for ``--scenes`` training scenes of a *finished* run, once on a
pool of 1 worker and once on a pool of 2, the way the pipeline fans Stage I out: one task per scene
on a process pool (`ProcessPoolTaskRunner`), each task loading the model itself. Both pools are
spawned and warmed (imports) before the clock starts, so the ratio is per-task work, not interpreter
start-up. Each pass writes into its own temporary D^succ root.

Checks printed with the figures: both passes produce the same ledger rows and D^succ grasps, and
those equal the run's own Stage I for the same scenes (Stage I is reproducible from its seed). The
last line is JSON: scenes, seconds_1, seconds_2, speedup (= seconds_1 / seconds_2), efficiency
(= speedup / 2), identical, matches_run. The issue's bar is a speed-up >= 1.7 on a quiet machine;
on a loaded one the figure says how busy the machine was, not how Stage I scales.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path

import numpy as np

from ragrasp.config import load_profile
from ragrasp.dataset.store import is_complete, list_shards, read_shard

__all__ = ["main", "measure"]


def _warm() -> int:
    """Import what a Stage I task imports (torch, MuJoCo, the library) in a fresh worker."""
    import mujoco  # noqa: F401
    import torch

    import ragrasp.gai.collect  # noqa: F401

    torch.set_num_threads(1)
    return 0


@lru_cache(maxsize=2)
def _objects(cfg):
    from ragrasp.objects.library import build_object_set

    return build_object_set(cfg)


def _collect(checkpoint: str, pointcloud_root: str, objects_cfg, scene_id: str, types: list[int], cfg,
             succ_root: str, protocol) -> list[dict]:  # fmt: skip
    """One Stage I task as the pipeline runs it (tasks.gai.collect_scene_task, without Prefect)."""
    import torch

    from ragrasp.gai.collect import collect_scene
    from ragrasp.gai.conditioning import model_and_clouds

    torch.set_num_threads(1)
    net, tag, clouds = model_and_clouds(Path(checkpoint), Path(pointcloud_root))
    asset = _objects(objects_cfg).by_scene_id(scene_id)
    return collect_scene(net, tag, clouds, asset, types, cfg, succ_root, protocol)


def _run(workers: int, jobs: list[tuple], succ_root: Path) -> tuple[float, list[list[dict]]]:
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        [f.result() for f in [pool.submit(_warm) for _ in range(workers)]]
        t0 = time.perf_counter()
        futures = [pool.submit(_collect, *job, str(succ_root), protocol) for *job, protocol in jobs]
        rows = [f.result() for f in futures]
        return time.perf_counter() - t0, rows


def _same_grasps(root_a: Path, root_b: Path, scenes: list[str]) -> bool:
    for sid in scenes:
        a, b = read_shard(root_a, sid), read_shard(root_b, sid)
        if len(a) != len(b) or not (np.array_equal(a.squeeze, b.squeeze) and np.array_equal(a.type_id, b.type_id)):
            return False
    return True


def measure(prof, n_scenes: int = 12) -> dict:
    """Re-collect ``n_scenes`` of the finished run of ``prof`` on 1 and on 2 workers; the JSON summary."""
    from ragrasp.gai.conditioning import comp_model_with_tag

    run_succ = prof.run_dir / "gai" / "dsucc"
    done = [s for s in list_shards(run_succ) if is_complete(run_succ, s)]
    if not done:
        raise FileNotFoundError(f"{run_succ}: no Stage I shards; run the profile first "
                                f"(python -m flows.full_pipeline --profile {prof.name})")  # fmt: skip
    pick = sorted({done[int(i)] for i in np.linspace(0, len(done) - 1, min(n_scenes, len(done)))})
    first = read_shard(run_succ, pick[0])
    ckpt, *_ = comp_model_with_tag(prof.run_dir / "models", first.attrs["model"], prof.pointcloud_root)
    jobs = []
    for sid in pick:
        types = [int(r["type_id"]) for r in read_shard(run_succ, sid).attrs["ledger"]]
        jobs.append((str(ckpt), str(prof.pointcloud_root), prof.objects, sid, types, prof.stage1,
                     prof.evaluation.protocol))  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        roots = {w: Path(tmp) / f"workers{w}" for w in (1, 2)}
        t1, rows1 = _run(1, jobs, roots[1])
        t2, rows2 = _run(2, jobs, roots[2])
        run_rows = [list(read_shard(run_succ, sid).attrs["ledger"]) for sid in pick]
        identical = rows1 == rows2 and _same_grasps(roots[1], roots[2], pick)
        matches = rows1 == run_rows and _same_grasps(roots[1], run_succ, pick)
    n_grasps = sum(r["n_evaluated"] for scene in rows1 for r in scene)
    return {"scenes": len(pick), "grasps": n_grasps, "seconds_1": t1, "seconds_2": t2, "speedup": t1 / t2,
            "efficiency": t1 / t2 / 2, "identical": identical, "matches_run": matches, "run": str(prof.run_dir)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="gai")
    ap.add_argument("--storage-root", default=None, help="the finished run's storage root (default: the profile's)")
    ap.add_argument("--scenes", type=int, default=12, help="training scenes to re-collect (spread over the run's)")
    a = ap.parse_args(argv)
    prof = load_profile(a.profile, {"storage_root": a.storage_root} if a.storage_root else None)
    r = measure(prof, a.scenes)
    print(f"Stage I, {r['scenes']} scenes / {r['grasps']} simulated grasps of {r['run']}: 1 worker "
          f"{r['seconds_1']:.1f} s, 2 workers {r['seconds_2']:.1f} s, speed-up {r['speedup']:.2f}x; passes "
          f"identical: {r['identical']}; equal to the run's Stage I: {r['matches_run']}")  # fmt: skip
    print(json.dumps(r))
    return 0 if r["identical"] and r["matches_run"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
