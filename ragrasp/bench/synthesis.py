"""Stage-0 synthesizer benchmark (a command, not a test): `python -m ragrasp.bench.synthesis`.

Runs `synthesize_scene` on the demo object set (54 procedural objects x 4 scales = 216 scenes
by default) over 2 spawn worker processes, one scene per task, and prints
- a per-type yield table: attempts, attempts that passed each stage, validated;
- the most common rejection reasons per stage;
- the label-overlap table (validated grasps of type t whose loaded contacts satisfy type u's rule);
- throughput (validated grasps per wall-clock second, scenes per minute).
The last line printed is one JSON object with the keys scenes, scenes_with_grasp_fraction,
types_with_100, validated, validated_per_s and per_type (type id -> validated count).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor

from ragrasp.objects.config import ObjectSetConfig
from ragrasp.objects.library import build_object_set
from ragrasp.synthesis.synthesizer import STAGES, synthesize_scene
from ragrasp.synthesis.templates import DEFAULT_TYPES, TYPE_NAMES
from ragrasp.synthesis.yield_report import SceneYield, overlap_counts, overlap_markdown

_OBJECTS = None


def _init_worker(n_objects: int, seed: int, scales: tuple[float, ...]) -> None:
    global _OBJECTS
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _OBJECTS = build_object_set(ObjectSetConfig(n_objects=n_objects, seed=seed, scales=scales))


def _run_scene(args: tuple) -> dict:
    sid, types, n_inits, seed = args
    asset = _OBJECTS.by_scene_id(sid)
    t0 = time.perf_counter()
    res = synthesize_scene(asset, types=types, n_inits=n_inits, seed=seed)
    return {
        "scene_id": sid,
        "seconds": time.perf_counter() - t0,
        "validated": [int(t) for t in res.type_ids],
        "also_satisfies": [list(map(int, sat)) for sat in res.also_satisfies],
        "attempts": {int(k): v for k, v in res.attempts.items()},
        "passed": {int(k): v for k, v in res.passed.items()},
        "rejections": [(r["type_id"], r["stage"], r["reason"]) for r in res.rejections.to_pylist()],
        "stage_seconds": res.seconds,
    }


def _short(reason: str) -> str:
    """Group reasons with numbers in them (keep the words)."""
    words = [w for w in reason.replace("(", " ").replace(")", " ").replace(",", " ").split()
             if not any(ch.isdigit() for ch in w)]  # fmt: skip
    return " ".join(words)[:96]


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n-objects", type=int, default=54)
    ap.add_argument("--object-seed", type=int, default=0)
    ap.add_argument("--scales", type=float, nargs="+", default=[0.06, 0.08, 0.10, 0.12])
    ap.add_argument("--types", type=int, nargs="+", default=list(DEFAULT_TYPES))
    ap.add_argument("--n-inits", type=int, default=8, help="attempts per scene and type")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--limit", type=int, default=None, help="only the first N scenes (spread over kinds)")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)

    scales = tuple(args.scales)
    objects = build_object_set(ObjectSetConfig(n_objects=args.n_objects, seed=args.object_seed, scales=scales))
    sids = objects.scene_ids
    if args.limit is not None and args.limit < len(sids):
        # a spread subset: every k-th scene, so kinds and scales are all represented
        step = len(sids) / args.limit
        sids = [sids[int(i * step)] for i in range(args.limit)]
    tasks = [(sid, tuple(args.types), args.n_inits, args.seed) for sid in sids]
    print(f"synthesis bench: {len(tasks)} scenes, types {args.types}, {args.n_inits} attempts per type, "
          f"{args.workers} workers", flush=True)  # fmt: skip
    t0 = time.perf_counter()
    results = []
    if args.workers <= 1:
        _init_worker(args.n_objects, args.object_seed, scales)
        it = map(_run_scene, tasks)
        pool = None
    else:
        pool = ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                                   initargs=(args.n_objects, args.object_seed, scales))  # fmt: skip
        it = pool.map(_run_scene, tasks)
    for k, r in enumerate(it, 1):
        results.append(r)
        if k % max(1, len(tasks) // 20) == 0 or k == len(tasks):
            n_val = sum(len(x["validated"]) for x in results)
            print(f"  [{k}/{len(tasks)}] {time.perf_counter() - t0:.0f} s, {n_val} validated", flush=True)
    if pool is not None:
        pool.shutdown()
    wall = time.perf_counter() - t0
    return _report(results, args.types, wall)


def _report(results: list[dict], types: list[int], wall: float) -> dict:
    per_type = Counter(t for r in results for t in r["validated"])
    attempts = Counter()
    passed = {t: Counter() for t in types}
    for r in results:
        for t, n in r["attempts"].items():
            attempts[t] += n
        for t, c in r["passed"].items():
            passed[t].update(c)
    cols = list(STAGES)
    head = f"{'type':<24}{'attempts':>9}" + "".join(f"{s[:10]:>11}" for s in cols) + f"{'valid %':>9}"
    print("\nper-type yield (attempts that passed each stage; evaluator = validated)")
    print(head)
    for t in types:
        row = f"{t:>2} {TYPE_NAMES[t]:<21}{attempts[t]:>9}" + "".join(f"{passed[t][s]:>11}" for s in cols)
        row += f"{100 * passed[t]['evaluator'] / max(1, attempts[t]):>8.1f}%"
        print(row)
    tot_att = sum(attempts.values())
    tot = {s: sum(passed[t][s] for t in types) for s in cols}
    print(f"{'all':<24}{tot_att:>9}" + "".join(f"{tot[s]:>11}" for s in cols)
          + f"{100 * tot['evaluator'] / max(1, tot_att):>8.1f}%")  # fmt: skip
    reasons = Counter((stage, _short(reason)) for r in results for (_, stage, reason) in r["rejections"])
    print("\nmost common rejection reasons")
    for stage in cols:
        top = [(why, n) for (st, why), n in reasons.most_common() if st == stage][:4]
        for why, n in top:
            print(f"  {stage:<15}{n:>7}  {why}")
    stage_s = Counter()
    for r in results:
        stage_s.update(r["stage_seconds"])
    cpu = sum(r["seconds"] for r in results)
    print("\nCPU seconds per stage: " + ", ".join(f"{s} {stage_s[s]:.0f}" for s in cols) + f" (total {cpu:.0f})")
    yields = [SceneYield(r["scene_id"], r["attempts"], r["passed"], dict(Counter(r["validated"])), {},
                         overlap_counts(r["validated"], r.get("also_satisfies", [])))  # fmt: skip
              for r in results]
    print("\n" + "\n".join(overlap_markdown(yields)))
    n_val = sum(per_type.values())
    with_grasp = sum(1 for r in results if r["validated"])
    empty = [r["scene_id"] for r in results if not r["validated"]]
    if empty:
        print(f"scenes without a validated grasp ({len(empty)}): " + ", ".join(empty[:12]) + (" ..." if len(empty) > 12 else ""))
    summary = {
        "scenes": len(results),
        "scenes_with_grasp_fraction": round(with_grasp / max(1, len(results)), 4),
        "types_with_100": sum(1 for t in types if per_type[t] >= 100),
        "validated": n_val,
        "validated_per_s": round(n_val / wall, 3) if wall > 0 else 0.0,
        "per_type": {str(t): per_type[t] for t in types},
    }
    print(f"throughput: {n_val} validated in {wall:.0f} s wall = {summary['validated_per_s']} /s; "
          f"{60 * len(results) / wall:.1f} scenes/min")  # fmt: skip
    print(json.dumps(summary), flush=True)
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
